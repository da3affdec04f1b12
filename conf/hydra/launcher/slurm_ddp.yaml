# Slurm through submitit, sized for Lightning DDP: one job per sweep point, one task per GPU (Lightning's
# SLURM environment wants --ntasks-per-node equal to trainer.devices), on trainer.num_nodes nodes.
# python train.py -m hydra/launcher=slurm_ddp hydra.launcher.partition=<partition> trainer=ddp trainer.devices=4 ...
defaults:
  - submitit_slurm
nodes: ${trainer.num_nodes}
gpus_per_node: ${trainer.devices}
tasks_per_node: ${trainer.devices}
cpus_per_task: 8
mem_gb: 64
timeout_min: 720
