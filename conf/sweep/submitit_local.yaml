# @package _global_
# The SLURM preset's sweep through submitit's local executor: the same launcher code
# path (job pickling, submitit folders, result gathering) on one machine, e.g. to check
# a sweep before sending it to a cluster:
#   python experiments/train.py -m +sweep=submitit_local
defaults:
  - override /hydra/launcher: submitit_local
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
