# Needs `pip install 'glamr[wandb]'`. Offline by default: works with no account and no network; sync later
# with `wandb sync <run dir>/wandb/offline-*`.
wandb:
  _target_: glamr.utils.logs.WandbLogger
  save_dir: ${paths.output_dir}
  offline: true
  project: glamr
  name: ${task_name}
  log_model: false
  tags: ${tags}
