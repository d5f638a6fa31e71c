# @package _global_
# docs/learning.md's CMA-ES yardstick (train_cmaes.py) on the same ten seeds:
#   python experiments/train_cmaes.py -m experiment=cmaes_ten_seeds
defaults:
  - override /hydra/launcher: joblib
env:
  backend: native  # the published runs (env.backend=bullet: PyBullet, 2-3x slower; docs/learning.md compares them)
cmaes:
  episodes: 3000
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 0,1,2,3,4,5,6,7,8,9
  sweep:
    dir: multirun/cmaes/ten_seeds_${env.backend}
    subdir: seed${seed}
