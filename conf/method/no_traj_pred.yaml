# No trajectory predictor: the static-camera trajectory is the prior, then optimization
defaults:
  - method_schema
  - _self_
trajectory: camera
