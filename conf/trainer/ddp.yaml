# Several GPUs (and nodes): python train.py trainer=ddp trainer.devices=4 [trainer.num_nodes=2]
defaults:
  - default
strategy: ddp
accelerator: gpu
devices: 4
num_nodes: 1
sync_batchnorm: false
use_distributed_sampler: false  # MotionDataModule shards its own epoch sampler per rank
