# Training entry point: python train.py model=infiller|traj_pred data=synthetic|bvh|amass ...
defaults:
  - _self_
  - paths: default
  - body: skeleton
  - data: synthetic
  - model: infiller
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - hydra: default
  - experiment: null
  - debug: null

task_name: train
tags: []
seed: 42
train: true
test: true
# a glamr checkpoint: with train=true the fit resumes from it (its global step); with train=false it is
# the network that is tested. Its model settings must be this config's (else one line says what differs).
ckpt_path: null
# also copy the best checkpoint here when training ends (null: keep it only in the run folder)
export_ckpt: null

hydra:
  # after a multirun: <sweep dir>/summary.md (swept values -> each job's model.sweep_metrics)
  callbacks:
    sweep_summary:
      _target_: glamr.utils.sweep.SweepSummary
