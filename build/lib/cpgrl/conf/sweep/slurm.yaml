# @package _global_
# The same five-seed sweep on a SLURM cluster with the submitit launcher
# (pip install -e ".[sweeps]"); edit partition and time for your cluster:
#   python experiments/train.py -m +sweep=slurm hydra.launcher.partition=cpu
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 120
    cpus_per_task: 1
    mem_gb: 4
    nodes: 1
    tasks_per_node: 1
  sweeper:
    params:
      seed: 0,1,2,3,4
