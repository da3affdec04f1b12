# Simulated stage-2 estimator without noise: estimates = ground truth on visible frames.
defaults:
  - clean_schema
  - _self_
name: clean
depth_drift_std: 0.0
depth_noise_std: 0.0
lateral_noise_std: 0.0
root_noise_deg: 0.0
pose_noise_deg: 0.0
betas_noise_std: 0.0
kp_noise_px: 0.0
kp_conf_min: 1.0
kp_drop_prob: 0.0
bbox_noise_px: 0.0
