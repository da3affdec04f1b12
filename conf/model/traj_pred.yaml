# Global trajectory predictor (CVAE, bidirectional LSTMs), sizes at the paper's values (supplementary section 4).
defaults:
  - traj_pred_schema
  - _self_
_target_: glamr.models.traj_pred.TrajPredModule
body: ${body}
default_window: 100
window: ${data.window}
net:
  lstm_hidden: 256
  lstm_layers: 2
  mlp_hidden: [512, 256]
  latent_dim: 128
  # input features (joint offsets from the rest pose, joint velocities) and psi normalisation
  joint_scale: 0.2
  input_velocity: true
  velocity_scale: 0.05
  # the feet's odometry (step and heading change of the standing foot): none | turn (the heading change is the
  # odometry's) | full (besides, input features and the base whose dx, dy the network scales)
  odometry: none
  psi_offset: [0.0, 0.0, 0.9, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
  psi_scale: [0.03, 0.03, 0.1, 0.03, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05]
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4
kl_weight: 1.0e-3
num_samples: 5
monitor: val/pos_err
# training only: each training sequence gets per-frame, per-joint rotation noise of a std drawn in
# [0, pose_noise_deg] degrees (estimator jitter), so the predictor does not read jitter as turning; 0: off
pose_noise_deg: 5.0
# training only: in this fraction of the training sequences the arms' swing is scaled down (a factor in
# [0, 1]) and their posture turned by up to arm_aug_deg per joint (glamr.models.traj_pred.randomize_arms),
# so that speed and turning are read from the legs and pelvis, not from the synthetic arm swing;
# torso_aug_deg does the same to the spine, neck and head posture (degrees per joint; 0: off)
arm_aug_prob: 0.5
arm_aug_deg: 30.0
torso_aug_deg: 0.0
# columns of a multirun's summary table
sweep_metrics: [test/pos_err, test/final_pos_err, test/heading_deg_err, test/straight_pos_err]
