# Full method: infiller, trajectory predictor, Eq. 1 camera, global optimization (the schema's defaults,
# glamr.config.optim.MethodConfig)
defaults:
  - method_schema
  - _self_
