# A short schedule for smoke tests and quick looks: the default with 10% of the iterations.
defaults:
  - default
  - _self_
name: fast
stages:
  warmup: {iters: 20}
  main: {iters: 50}
  common: {iters: 30}
