# Real videos: python demo.py video=<file> [key=value ...]   (see glamr.video.demo)
# Stage 1 tracks people (HOG + MediaPipe + SORT), stage 2 fits the initial pose on the SMPL tree, then the
# motion infiller, trajectory predictor and global optimization, then the exports. Each stage saves its
# output in out_dir and is reused on a rerun while its inputs and settings are unchanged (redo=<stage>).
# Stage settings (track.*, pose.*, export.*, viser.*) and their defaults: glamr/video/config.py.
defaults:
  - video_schema
  - _self_
  - paths: default
  - body: skeleton
  - optim: default
  - method@methods.glamr: glamr

task_name: video
# <out_dir>/{tracks.npz, scene.npz, result.npz, bvh/, overlay.mp4, world_view.{png,mp4}, scene.viser, summary.json}
# null: ${paths.log_dir}/video/<the video's file name without extension>, the name taken literally
out_dir: null
# intrinsics from the image size: field of view along the longer side, or a focal length in pixels
fov_deg: 60.0
focal: null
# frame rate the clip was filmed at, when it differs from the rate it plays at (slow motion: a 60-fps clip
# conformed to 24 fps plays 2.5x slower, so people walk 2.5x slower). null: the stream's rate. The people's and
# the camera's motion is recovered in capture time; the overlay video keeps the stream's rate.
capture_fps: null
# trained networks; missing ones are trained first (CPU minutes) unless train_missing=false
infiller_ckpt: ${paths.root_dir}/checkpoints/infiller.ckpt
traj_pred_ckpt: ${paths.root_dir}/checkpoints/traj_pred.ckpt
train_missing: true
# the shortest clip: one window of the motion infiller (the checkpoint's window once loaded)
window: 50
# a scene record of your own (same video; e.g. from a GPU estimator): stages 1-2 are skipped
scene: null
# rerun from this stage even if its saved output is current: track | pose | optimize | export
redo: null
# people visible in fewer frames are left out of the optimization
min_visible_frames: 5
viser:
  serve: false  # true: keep a viewer on 127.0.0.1:<port> after the run (Ctrl-C to stop)
  port: 8080
