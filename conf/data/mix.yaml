# Several motion sources with sampling weights, each resampled to 30 fps with its own held-out clips:
#   data=mix 'data.sources=[{source: synthetic, weight: 1}, {name: bandai, source: bvh, root: ..., weight: 2}]'
defaults:
  - mix_schema
  - _self_
_target_: glamr.data.mix.MixDataModule
source: mix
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
sources:
  - {name: procedural, source: synthetic, weight: 1.0}
test_source: null
