# A short schedule for smoke tests and quick looks (same weights, 10% of the iterations).
defaults:
  - default
  - _self_
name: fast
stages:
  - name: warmup
    vars: [traj, camera]
    solo_vars: [camera]
    lr: 1.0e-2
    iters: 20
    weights: {l2d: 1.0, traj: 5.0, reg: 1.0, cam: 200.0, pen: 1.0e3, vo: 1.0e5}
  - name: main
    vars: [traj, camera]
    lr: 1.0e-3
    iters: 50
    weights: {l2d: 1.0, traj: 5.0, reg: 1.0, cam: 200.0, pen: 1.0e3, vo: 1.0e5}
