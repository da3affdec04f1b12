# @package _global_
# Motion infiller trained in about 7 minutes on an idle 2-core CPU on the embedded synthetic motion:
#   python train.py experiment=infiller_cpu
# This file shrinks the paper-sized network (conf/model/infiller.yaml; same architecture) and sets a
# schedule of ~1,000 steps. The paper's sizes and schedule: experiment=infiller_paper (GPU).
defaults:
  - override /model: infiller
model:
  net:
    d_model: 64
    nhead: 4
    num_layers: 2
    ff_dim: 128
    dropout: 0.1
    mlp_hidden: [128, 64]
    latent_dim: 32
data:
  batch_size: 32
  frames_per_epoch: 80000
  val_windows: 128
trainer:
  max_epochs: 20
  log_every_n_steps: 10
