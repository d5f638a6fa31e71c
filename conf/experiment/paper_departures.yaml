# @package _global_
# The departures table of docs/paper.md (issue 36): the default learner with one of its
# departures from the paper undone per row, on the tuning seeds 100-104, the benchmark's
# whole budget (experiment=benchmark's run), one job; name each row's folder:
#   python experiments/train.py -m experiment=paper_departures algo.nstep=1 \
#     hydra.sweep.dir=multirun/paper/departures/nstep1
# (benchmarks/paper_departures.sh runs every row)
defaults:
  - benchmark
  - override /hydra/launcher: joblib
  - _self_
hydra:
  launcher:
    n_jobs: 1
  sweeper:
    params:
      seed: 100,101,102,103,104
  sweep:
    dir: multirun/paper/departures/default
    subdir: seed${seed}
