# No global optimization: predicted trajectories and the Eq. 1 camera only
defaults:
  - method_schema
  - _self_
optimize: false
