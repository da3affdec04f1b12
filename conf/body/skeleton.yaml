# License-free body model: SMPL's 24-joint tree, rest joints from body proportions. No files.
defaults:
  - skeleton_schema
  - _self_
name: skeleton
height: 1.70
