# Procedural, licence-free motion (walk, run, turns, side steps, jumps, gestures): no files needed.
defaults:
  - synthetic_schema
  - _self_
_target_: glamr.data.datamodule.MotionDataModule
source: synthetic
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
num_sequences: 256
num_frames: 300
val_fraction: 0.1
test_fraction: 0.1
