# AMASS (register at https://amass.is.tue.mpg.de): data.root=<folder>/<Subset>/<subject>/<seq>_poses.npz
# Prepare once: python -m glamr.data.prepare data=amass data.root=...
defaults:
  - amass_schema
  - _self_
_target_: glamr.data.datamodule.MotionDataModule
source: amass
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
root: ${paths.data_dir}/amass
test_subsets: [Transitions, SSM, HumanEva]
val_subsets: []
val_fraction: 0.05
up_axis: z
