# Simulated stage-2 estimator, noise of a good monocular estimator (see glamr.scenes.estimator).
defaults:
  - realistic_schema
  - _self_
name: realistic
depth_drift_std: 0.08     # slow log-depth drift (8% scale error), correlation time below
depth_drift_time: 3.0     # seconds
depth_noise_std: 0.02     # per-frame log-depth noise
lateral_noise_std: 0.01   # m, camera x/y
root_noise_deg: 4.0
pose_noise_deg: 5.0
betas_noise_std: 0.3
kp_noise_px: 3.0
kp_conf_min: 0.5
kp_drop_prob: 0.05
bbox_noise_px: 2.0
