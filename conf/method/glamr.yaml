# Full method: infiller, trajectory predictor, Eq. 1 camera, global optimization
defaults:
  - method_schema
  - _self_
infill: model
trajectory: predictor
camera: eq1
optimize: true
