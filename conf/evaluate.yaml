# Evaluation entry point: python evaluate.py dataset=<synthetic|3dpw|h36m|dynamic_h36m> results=<folder>
# Reads <results>/<method>/<sequence>.npz (glamr.eval.results), compares them with the dataset's scene
# records and writes metrics.md and metrics.json (default: into the results folder).
defaults:
  - _self_
  - paths: default
  - body: skeleton
  - dataset: synthetic
  - data: null
  - hydra: default

task_name: evaluate
# seeds the motion source when a `data` config is given (the scenes have their own dataset.seed)
seed: 42
results: ???
# where metrics.md / metrics.json go (null: the results folder)
output: null
eval:
  g_window: 250        # GLAMR G-MPJPE: frames per heading re-anchoring
  w_chunk: 100         # WHAM W-/WA-MPJPE chunk length
  contact_thresh: 0.01 # m per frame: GT foot contact for foot sliding
  methods: null        # subset of method folders (null: every folder with result files)
