# @package _global_
# The paper's schedule (supplementary section 3): batch 1024, 10 M frames per epoch, 2000 epochs, on GPUs.
#   python train.py experiment=infiller_paper data=amass data.root=...   [trainer=ddp trainer.devices=4]
defaults:
  - override /model: infiller
  - override /trainer: gpu
data:
  batch_size: 1024
  frames_per_epoch: 10000000
  num_workers: 8
  pin_memory: true
  val_windows: 4096
  test_windows: 4096
trainer:
  max_epochs: 2000
  log_every_n_steps: 50
