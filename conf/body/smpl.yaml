# SMPL through smplx with your own model files (register at https://smpl.is.tue.mpg.de).
# Put the files as downloaded (basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl, basicModel_{f,m}_lbs_*.pkl; chumpy is not
# needed) or SMPL_NEUTRAL.pkl (SMPL_MALE.pkl / SMPL_FEMALE.pkl) in ${paths.data_dir}/smpl, or set body.model_path.
defaults:
  - smpl_schema
  - _self_
name: smpl
model_path: ${paths.data_dir}/smpl
gender: neutral
num_betas: 10
