# Global optimization schedule (SPEC section 5): the values are the defaults of glamr.config.optim.OptimConfig
# (print them with `python optimize.py --cfg job --package optim`). Stages are a mapping by name, run in
# order; a variant overrides only what it changes. Measurements behind the values: docs/RESULTS.md.
defaults:
  - optim_schema
  - _self_
name: default
