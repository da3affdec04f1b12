# Global optimization schedule (SPEC section 5). Stages and w_psi are the paper's; the loss weights
# (l2d, traj, reg, cam, pen) are set from the residuals of each term at the ground truth on a validation
# split of the synthetic scenes (weight ~ number of residuals / mean residual, relative to l2d; see
# docs/ARCHITECTURE.md "Loss weights"), and reg was then raised from 0.1 to 1 on a 30-scene validation
# sweep (at 0.1 the trajectory's per-frame velocity offsets follow camera and depth errors). With our term
# definitions the paper's 3DPW weights (1, 1e5, 100, 1e4, 1e5) overfit the camera-frame depth (L_traj at
# its optimum falls ~10x below its value at the truth). optim=paper: the paper's 3DPW weights; optim=h36m:
# its Human3.6M weights (no penetration).
defaults:
  - optim_schema
  - _self_
name: default
psi_weights: [3.0, 10.0, 10000.0, 5.0, 10000.0]
psi_step_scale: [0.05, 0.05, 1.0, 0.02, 1.0]
# the step scale of each track's first (dx, dy, dphi), the person's position and heading in the world: not
# summed, so not scaled down (was 0.05 / 0.02 like the velocities: 30 val scenes G-MPJPE 1294 -> 1192 mm,
# Rel. trans. (vis) 0.70 -> 0.63 m; multi-person test scenes 1705 -> 1621 mm, 1.20 -> 1.13 m)
place_step_scale: 1.0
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
# Gaussian smoothing (frames) of the estimated body pose over visible frames before infilling and trajectory
# prediction: per-frame estimator jitter otherwise reads as heading change to the trajectory predictor
pose_smooth_sigma: 1.0
# the same for the estimated camera-frame root orientation R~ (Eq. 1's cameras and L_traj's rotation)
root_smooth_sigma: 2.0
# after the optimization, visible frames take their world root orientation from the optimized camera and the
# (smoothed) R~ -- the trajectory's own orientation is held to the predictor by w_psi's eta weight and misses
# the per-frame pelvis orientation the estimator sees. People seen together are placed better (Rel. trans.
# (vis), 30 test / 30 val scenes: 1.03 -> 0.86 / 0.81 -> 0.70 m; no_opt 2.29 / 2.32 m); G-MPJPE moves by
# -0.5% (6-scene demo split) to +5% / +9% (test / val), as the body can face a few degrees away from its
# direction of travel (docs/ARCHITECTURE.md).
# The correction fades over observed_root_fade frames into the gaps (null: off), smoothed over
# observed_root_sigma frames.
observed_root_fade: 15.0
observed_root_sigma: 0.0
# between two sightings of a person: fade each side's correction (fade), or turn from one to the other
# (interpolate). Multi-person test scenes: Rel. trans. 8.00 -> 7.71 m (unseen-frames part), G-MPJPE
# 1621 -> 1644 mm; not the default
observed_root_gaps: fade
# vo: the cameras' frame-to-frame motion against a measured one, where the scene record has it (python demo.py
# measures it on the video's static ground, glamr.video.camera_motion; synthetic scenes and the datasets have
# none, so there it does nothing). With it the trajectories start from where the measured cameras see the
# people (glamr.optim.pipeline.observed_psi). Its weight is set far above cam's: camera smoothness alone
# would slow a measured camera down by cam / (cam + vo) (17% at vo = 1e3).
stages:
  # a short first stage at a higher rate, then the paper's 500 iterations at lr 1e-3. Where no two people are
  # visible in the same frame the first stage moves only the cameras (solo_vars): there every data term is
  # unchanged by moving a trajectory and the cameras together, and at lr 1e-2 Adam moved the trajectories off
  # the predictor's and the main stage's regulariser did not bring them back (docs/ARCHITECTURE.md).
  - name: warmup
    vars: [traj, camera]
    solo_vars: [camera]
    lr: 1.0e-2
    iters: 200
    weights: {l2d: 1.0, traj: 5.0, reg: 1.0, cam: 200.0, pen: 1.0e3, vo: 1.0e5}
  - name: main
    vars: [traj, camera]
    lr: 1.0e-3
    iters: 500
    weights: {l2d: 1.0, traj: 5.0, reg: 1.0, cam: 200.0, pen: 1.0e3, vo: 1.0e5}
