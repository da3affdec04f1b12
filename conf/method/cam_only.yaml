# Camera-frame only: a static level camera, occluded frames interpolated
defaults:
  - method_schema
  - _self_
infill: slerp
trajectory: camera
camera: static
optimize: false
