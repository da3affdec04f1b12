# @package _global_
# a tiny slice of every epoch
trainer:
  limit_train_batches: 4
  limit_val_batches: 2
  limit_test_batches: 2
  max_epochs: 2
