# DDP over CPU processes (gloo): the multi-process code path without GPUs, for tests and quick checks.
# python train.py trainer=ddp_cpu [trainer.devices=2]   (trainer=ddp is the GPU / multi-node preset)
defaults:
  - ddp
strategy: ddp_spawn
accelerator: cpu
devices: 2
