# Human3.6M: the paper's weights (1, 1e5, 100, 1e4, 0) — one person per video, no penetration term.
defaults:
  - default
  - _self_
name: h36m
stages:
  - name: warmup
    vars: [traj, camera]
    lr: 1.0e-2
    iters: 200
    weights: {l2d: 1.0, traj: 1.0e5, reg: 100.0, cam: 1.0e4, pen: 0.0}
  - name: main
    vars: [traj, camera]
    lr: 1.0e-3
    iters: 500
    weights: {l2d: 1.0, traj: 1.0e5, reg: 100.0, cam: 1.0e4, pen: 0.0}
