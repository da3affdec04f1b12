# @package _global_
# The paper's schedule (supplementary section 4): batch 256, 100-frame sequences, 2 M frames per epoch,
# 2000 epochs, on GPUs.
#   python train.py experiment=traj_pred_paper data=amass data.root=...   [trainer=ddp trainer.devices=4]
defaults:
  - override /model: traj_pred
  - override /trainer: gpu
data:
  batch_size: 256
  frames_per_epoch: 2000000
  num_workers: 8
  pin_memory: true
  val_windows: 2048
  test_windows: 2048
trainer:
  max_epochs: 2000
  log_every_n_steps: 50
