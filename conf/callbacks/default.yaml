model_checkpoint:
  # save_last: last.ckpt is the state after the latest epoch, improving or not (glamr.utils.checkpoint)
  _target_: glamr.utils.checkpoint.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-{epoch:03d}"
  monitor: ${model.monitor}
  mode: min
  save_last: true
  save_top_k: 1
  auto_insert_metric_name: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
