# @package _global_
# overfit a few batches: the loss should go to ~0
trainer:
  overfit_batches: 4
  max_epochs: 50
