# Simulated stage-2 estimator, strong noise (large depth drift, noisy pose, many missing keypoints).
defaults:
  - hard_schema
  - _self_
name: hard
depth_drift_std: 0.2
depth_drift_time: 5.0
depth_noise_std: 0.05
lateral_noise_std: 0.03
root_noise_deg: 10.0
pose_noise_deg: 10.0
# the hip, knee and ankle swing lost facing along the optical axis: swing x (1 - 0.45 cos^2(facing, axis)),
# the video front end's loss (glamr.scenes.estimator.damp_depth_swing)
leg_swing_depth_damp: 0.45
betas_noise_std: 0.8
kp_noise_px: 8.0
kp_conf_min: 0.3
kp_drop_prob: 0.15
bbox_noise_px: 6.0
