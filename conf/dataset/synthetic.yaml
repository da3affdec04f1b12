# Synthetic dynamic-camera scenes, ground truth for everything (glamr.scenes.synthetic). The fixed split is
# generated once and cached under ${paths.cache_dir}/scenes/ (keyed by this config, the body and the motion
# source). Motions: the synthetic generator, or the `data` source when one is given (data=bvh|amass).
# Smaller split: dataset.num_sequences=4; estimator noise: estimator@dataset.estimator=clean|realistic|hard;
# Dynamic-H36M-style occlusion window: dataset.window.enabled=true.
# People are steered to stay within dataset.camera.person_range of the camera and group_radius of each other
# (null: they walk freely); visible means min_height_px tall and inside the image by border_margin_px
# (defaults: glamr/config/dataset.py). Print a split's distances and sizes: python -m glamr.scenes.summary DIR.
defaults:
  - synthetic_schema
  - /estimator@estimator: realistic
  - _self_
name: synthetic
split: test
num_sequences: 20
seconds: [10.0, 40.0]
people: [1, 3]
seed: 1234
fps: 30.0
image_size: [1280, 720]
fov_deg: 60.0
min_distance: 1.0
spread: 3.0
min_box_inside: 0.8
min_visible_fraction: 0.1
# a track spans a person's first to last visible frame, as a tracker sees it (occluded frames in between are
# the infiller's); `scene` keeps the whole motion, unseen head and tail included
track_span: visible
camera:
  modes: [pan, dolly, orbit]
  distance: [3.0, 6.0]
  height: [1.0, 2.0]
  follow: switch
  switch_seconds: [4.0, 10.0]
  lag_seconds: [0.3, 1.5]
  orbit_deg_per_s: [5.0, 20.0]
  jitter_prob: 0.5
  jitter_deg: 0.5
  jitter_m: 0.01
window:
  enabled: false
  width: 300
  height: 600
  period: 4.8
  magnitude: 200.0
  min_box_fraction: 0.8
  min_joints: 15
scene_dir: null
cache_dir: ${paths.cache_dir}
eval_joints: all
metrics: [camera, global, wham, relative, camera_traj, best_of_n]
