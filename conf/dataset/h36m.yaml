# Human3.6M (glamr.scenes.h36m), static cameras, test subjects 9 and 11.
# Layout: ${dataset.root}/data_3d_h36m.npz + cameras.json (+ optional smpl/<S>/<action>.npz, images/), see
# the module docstring; download from http://vision.imar.ro/human3.6m (registration).
defaults:
  - h36m_schema
  - /estimator@estimator: realistic
  - _self_
name: h36m
root: ${paths.data_dir}/h36m
subjects: [S9, S11]
actions: null
cameras: null
source_fps: 50.0
fps: 30.0
max_frames: null
estimates: simulated
estimates_dir: null
estimates_format: glamr
seed: 0
min_box_inside: 0.8
window:
  enabled: false
  width: 300
  height: 600
  period: 4.8
  magnitude: 200.0
  min_box_fraction: 0.8
  min_joints: 15
write_images: false
scene_dir: null
cache_dir: ${paths.cache_dir}
eval_joints: eval14
metrics: [camera, global, wham, best_of_n]
