# Generative motion infiller (CVAE, transformers), sizes at the paper's values (supplementary section 3).
defaults:
  - infiller_schema
  - _self_
_target_: glamr.models.infiller.InfillerModule
body: ${body}
# the window the data module uses unless data.window is set (a sweep changes data.window only)
default_window: 50
window: ${data.window}
# sliding-window context hc and look-ahead hl as fractions of the window (10 and 10 of 50)
context_frac: 0.2
lookahead_frac: 0.2
net:
  d_model: 256
  nhead: 8
  num_layers: 2
  ff_dim: 512
  dropout: 0.1
  mlp_hidden: [512, 256]
  latent_dim: 128
  # decode a correction on top of the slerp of the visible frames (false: the pose itself, the paper's)
  residual: true
  # what the posterior reads: gap (the true pose minus the visible frames' slerp on the hidden frames, and the
  # visibility flag) | pose (the true pose of every frame, the paper's)
  posterior_input: gap
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-3
kl_weight: 1.0e-3
# KL nats per latent dimension left unpenalised, and steps of linear KL-weight
# warm-up from 0 (0: none)
kl_free_bits: 0.1
kl_anneal_steps: 100
# weight of the squared joint-position error (m^2) added to the 6D pose MSE in the loss
joint_loss_weight: 1.0
# best-of-N sample error in validation / test
num_samples: 5
monitor: val/sample_pa_mpjpe
# columns of a multirun's summary table (python train.py -m ... data.window=30,50,80)
sweep_metrics: [test/sample_pa_mpjpe, test/recon_pa_mpjpe, test/slerp_pa_mpjpe]
