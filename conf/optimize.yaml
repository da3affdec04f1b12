# Global optimization entry point: python optimize.py [dataset=synthetic|3dpw|dynamic_h36m] [run=[glamr]]
# For every sequence of the dataset and every method in `run`: infill, predict trajectories, initialise the
# camera (Eq. 1), optimize, write <results_dir>/<method>/<sequence>.npz; then evaluate when there is GT.
defaults:
  - _self_
  - paths: default
  - body: skeleton
  - dataset: synthetic
  - data: null
  - optim: default
  - method@methods.glamr: glamr
  - method@methods.no_opt: no_opt
  - method@methods.cam_only: cam_only
  - method@methods.no_infiller: no_infiller
  - method@methods.no_traj_pred: no_traj_pred
  - hydra: default

task_name: optimize
seed: 0
# methods to run, by name in `methods` (the full method is `glamr`)
run: [glamr, no_opt, cam_only, no_infiller, no_traj_pred]
# trained networks (train them with: python train.py model=infiller export_ckpt=checkpoints/infiller.ckpt)
infiller_ckpt: ${paths.root_dir}/checkpoints/infiller.ckpt
traj_pred_ckpt: ${paths.root_dir}/checkpoints/traj_pred.ckpt
# stable across reruns, so that finished sequences are skipped
results_dir: ${paths.log_dir}/optimize/${dataset.name}/results
overwrite: false
# concurrent runs on one results_dir claim each sequence-method pair (<method>/.<sequence>.claim) before
# computing it; a claim whose run died is free at once on the same host, after this many seconds from another
claim_stale_s: 21600
# people visible in fewer frames are reported and left out
min_visible_frames: 5
# infill samples per person kept for the best-of-N occluded-frame metric (0: none)
num_samples: 0
# run the metrics of the evaluation when the dataset has ground truth
evaluate: true
progress: true
# split the dataset over jobs: this job takes the sequences with index % count == index
shard:
  index: 0
  count: 1
eval:
  g_window: 250
  w_chunk: 100
  contact_thresh: 0.01
  methods: null
