# 3DPW (glamr.scenes.pw3d): ${dataset.root}/sequenceFiles/{train,validation,test}/*.pkl from
# https://virtualhumans.mpi-inf.mpg.de/3DPW/ ; official test split. Stage-2 estimates: simulated from GT
# (ablations) or estimates=file (estimates_dir, format glamr | hybrik; see glamr.scenes.estimates).
# Global GT is IMU-based: the report uses camera-frame and relative-person metrics.
defaults:
  - 3dpw_schema
  - /estimator@estimator: realistic
  - _self_
name: 3dpw
root: ${paths.data_dir}/3dpw
split: test
sequences: null
image_size: null
estimates: simulated
estimates_dir: null
estimates_format: glamr
seed: 0
min_box_inside: 0.8
scene_dir: null
cache_dir: ${paths.cache_dir}
eval_joints: eval14
metrics: [camera, relative]
