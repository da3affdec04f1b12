# @package _global_
# one batch of train/val/test, no checkpoints or loggers written by Lightning
trainer:
  fast_dev_run: true
logger: null
callbacks:
  lr_monitor: null  # needs a logger
