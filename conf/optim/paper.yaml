# The paper's 3DPW loss weights (l2d, traj, reg, cam, pen) = (1, 1e5, 100, 1e4, 1e5) on the same schedule,
# for comparison with the default (weights set from ground-truth residuals, see default.yaml).
defaults:
  - default
  - _self_
name: paper
stages:
  - name: warmup
    vars: [traj, camera]
    lr: 1.0e-2
    iters: 200
    weights: {l2d: 1.0, traj: 1.0e5, reg: 100.0, cam: 1.0e4, pen: 1.0e5}
  - name: main
    vars: [traj, camera]
    lr: 1.0e-3
    iters: 500
    weights: {l2d: 1.0, traj: 1.0e5, reg: 100.0, cam: 1.0e4, pen: 1.0e5}
