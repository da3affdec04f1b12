# Global optimization schedule (SPEC section 5). Loss weights (l2d, traj, reg, cam, pen) are the paper's
# 3DPW values; optim=h36m switches the penetration term off (one person per video).
defaults:
  - optim_schema
  - _self_
name: default
psi_weights: [3.0, 10.0, 10000.0, 5.0, 10000.0]
psi_step_scale: [0.05, 0.05, 1.0, 0.02, 1.0]
robust_sigma: 100.0
cam_smooth_order: 1
traj_rot_weight: 1.0
# the depth (optical-axis) part of L_traj's translation error; monocular depth is the least reliable
traj_depth_weight: 1.0
# L_traj's translation error divided by the estimated depth (scale-free), off as in the paper
traj_relative: false
# starting cameras of the optimization on frames where nobody is visible: interpolate between the
# neighbouring cameras (the first-order smoothness minimiser), or copy the last one (the seed's Eq. 1 rule,
# always used by the no-optimization baseline)
camera_gaps: interpolate
stages:
  # a short first stage at a higher rate, then the paper's 500 iterations at lr 1e-3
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
