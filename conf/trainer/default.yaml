_target_: lightning.pytorch.trainer.Trainer
default_root_dir: ${paths.output_dir}
min_epochs: 1
max_epochs: 10
accelerator: cpu
devices: 1
# the paper clips gradients at norm 5
gradient_clip_val: 5.0
gradient_clip_algorithm: norm
check_val_every_n_epoch: 1
log_every_n_steps: 10
deterministic: false
enable_progress_bar: true
