# SMPL through smplx with your own model files (register at https://smpl.is.tue.mpg.de).
# Put SMPL_NEUTRAL.pkl (and SMPL_MALE.pkl / SMPL_FEMALE.pkl) in ${paths.data_dir}/smpl or set body.model_path.
defaults:
  - smpl_schema
  - _self_
name: smpl
model_path: ${paths.data_dir}/smpl
gender: neutral
num_betas: 10
