# Cache a motion source's splits with body-model joints:
#   python -m glamr.data.prepare data=synthetic|amass|bvh [data.root=...] [data.rebuild=true]
defaults:
  - _self_
  - paths: default
  - body: skeleton
  - data: synthetic
  - hydra: default

task_name: prepare
seed: 42
