# Where things live. Relative paths are relative to the directory you launch from.
root_dir: ${oc.env:GLAMR_ROOT,.}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/outputs
cache_dir: ${paths.root_dir}/.cache/glamr
# the folder of the current run (Hydra creates it)
output_dir: ${hydra:runtime.output_dir}
