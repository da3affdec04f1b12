# No motion infiller: slerp between visible frames, then the full method
defaults:
  - method_schema
  - _self_
infill: slerp
