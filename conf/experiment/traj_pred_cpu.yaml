# @package _global_
# Trajectory predictor trained in about 6.5 minutes on an idle 2-core CPU on the embedded synthetic motion:
#   python train.py experiment=traj_pred_cpu
# This file shrinks the hidden sizes of the paper-sized network (conf/model/traj_pred.yaml; same
# architecture, two BiLSTM layers per block) and, for the short schedule, raises the learning rate from the
# paper's 1e-4 to 1e-3. Paper sizes and schedule: experiment=traj_pred_paper (GPU).
defaults:
  - override /model: traj_pred
model:
  net:
    lstm_hidden: 64
    lstm_layers: 2
    mlp_hidden: [128, 64]
    latent_dim: 32
  optimizer:
    lr: 1.0e-3
data:
  batch_size: 32
  frames_per_epoch: 160000
  val_windows: 128
trainer:
  max_epochs: 16
  log_every_n_steps: 10
