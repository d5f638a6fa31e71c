# @package _global_
# docs/learning.md's ten-seed table (train.py): the default recipe, full 3000-episode
# budget, seeds 0-9, two jobs side by side; then summarize.py / compare.py over the folder:
#   python experiments/train.py -m experiment=learning_ten_seeds
#   python experiments/train.py -m experiment=learning_ten_seeds algo=cpg_nac
defaults:
  - override /hydra/launcher: joblib
env:
  backend: native  # the published runs (env.backend=bullet: PyBullet, 2-3x slower; docs/learning.md compares them)
algo:
  episodes: 3000  # its budget (train.yaml's main job defaults to the protocol's whole budget)
  stop_when_settled: false
video:
  enabled: false
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 0,1,2,3,4,5,6,7,8,9
  sweep:
    dir: multirun/learning/${hydra:runtime.choices.algo}_${env.backend}
    subdir: seed${seed}
