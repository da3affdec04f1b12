# Human3.6M: the paper's weights (l2d, traj, reg, cam, pen) = (1, 1e5, 100, 1e4, 0): one person per video,
# no penetration term; no measured camera motion terms (vo, vo_chain); the first stage moves trajectories and cameras.
defaults:
  - default
  - _self_
name: h36m
camera_init: eq1  # Eq. 1 (the drift and consensus starts are not in the paper)
reg_unseen_weight: 1.0  # the paper's L_reg: every frame's steps alike
unseen_turn_trust: 1.0  # the predictor's winding through every unseen stretch
stages:
  warmup:
    solo_vars: null
    weights: {l2d: 1.0, traj: 1.0e5, reg: 100.0, cam: 1.0e4, pen: 0.0, vo: 0.0, vo_chain: 0.0}
  main:
    weights: {l2d: 1.0, traj: 1.0e5, reg: 100.0, cam: 1.0e4, pen: 0.0, vo: 0.0, vo_chain: 0.0}
  common: {iters: 0}  # not in the paper
