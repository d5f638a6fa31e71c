# @package _global_
# Five seeds as parallel local jobs with the joblib launcher (pip install -e ".[sweeps]").
# The envs are in-process batched (no ParallelEnv), so joblib's loky workers are safe.
#   python experiments/train.py -m +sweep=local_parallel
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 0,1,2,3,4
