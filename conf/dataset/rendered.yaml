# Rendered moving-camera scenes through the real video front end (glamr.scenes.rendered): the synthetic
# scenes' people (the anny mesh, one colour per body part) and camera paths, a textured ground, sky, boxes and
# pillars, rendered headless with pyrender to one mp4 per sequence, ground truth beside it (.gt.npz); then
# detection + tracking + MediaPipe + the initial pose fit + the camera motion on the decoded frames give the
# scene records. Videos are cached under ${paths.cache_dir}/rendered/ (keyed by the settings that change the
# pixels), scene records under ${paths.cache_dir}/scenes/. Motions: data=bvh|amass when given.
# front_end=simulated: the synthetic estimator on the same scenes (the controlled ablation).
# Defaults (sizes, front-end settings): glamr/config/dataset.py RenderedDatasetConfig.
defaults:
  - rendered_schema
  - /estimator@estimator: realistic
  - _self_
name: rendered
split: test
scene_dir: null
cache_dir: ${paths.cache_dir}
eval_joints: all
metrics: [camera, global, wham, relative, camera_traj, best_of_n]
