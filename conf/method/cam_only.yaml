# Camera-frame only: a static level camera, occluded frames interpolated, no optimization
defaults:
  - method_schema
  - _self_
infill: slerp
trajectory: camera
camera: static
optimize: false
