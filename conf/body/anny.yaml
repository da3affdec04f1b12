# License-free mesh body: anny's MakeHuman mesh (CC0) skinned on the skeleton body's SMPL-tree joints
# (same joints, same 4-dim shape vector; see glamr.body.anny). Needs the [mesh] extra; the template is built
# once into ${paths.cache_dir}/body/ (1.5-4 min on a CPU), nothing is downloaded.
defaults:
  - anny_schema
  - _self_
name: anny
height: 1.70
source: anny
cache_dir: ${paths.cache_dir}
