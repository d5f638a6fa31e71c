# @package _global_
# The tuning screen of the CPG-actor-critic (docs/search.md), the same size as each search's:
# three configurations on the tuning seeds 100-102, the benchmark's whole budget, two jobs:
#   python experiments/train.py -m experiment=screen_learner algo.update.lr=0.01,0.03,0.1
defaults:
  - override /hydra/launcher: joblib
env:
  backend: native
algo:
  episodes: 100000  # the budget's last mark ends the run (as experiment=benchmark)
  stop_when_settled: false
video:
  enabled: false
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 100,101,102
  job:
    config:
      override_dirname:
        exclude_keys: [seed, experiment, resume]
  sweep:
    dir: multirun/screen/cpg_actor_critic
    subdir: ${hydra:job.override_dirname}/seed${seed}
