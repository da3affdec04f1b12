# BVH motion capture (e.g. the CMU database, free): data.root=<folder of .bvh files>
# Frame rate from each header unless data.fps_override (a number, or {file glob: fps}, e.g. '{salsa_*: 60}').
defaults:
  - bvh_schema
  - _self_
_target_: glamr.data.datamodule.MotionDataModule
source: bvh
body: ${body}
window: ${oc.select:model.default_window,50}
seed: ${seed}
batch_size: 64
num_workers: 0
frames_per_epoch: 20000
val_windows: 256
test_windows: 256
short_sequences: pad
min_frames: 10
occlusion:
  enabled: true
  context: null
  min_len: null
  max_len: null
cache_dir: ${paths.cache_dir}/motion
root: ${paths.data_dir}/bvh
fps_override: null
joint_map: auto
unit_scale: auto
up_axis: y
val_fraction: 0.1
test_fraction: 0.1
