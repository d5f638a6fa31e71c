# @package _global_
# The robust-walk benchmark's runs of a black-box search (docs/protocol.md, docs/search.md):
# the learner's budget, world and result rule, seeds 0-19, two jobs side by side; the
# method's settings are the screen's choice (docs/search.md), given on the command line:
#   python experiments/train_search.py -m experiment=benchmark_search search=ars search.step=0.3 search.noise=0.3
# A killed sweep resumes: add resume=auto (finished seeds print their summary, the others go on).
defaults:
  - override /hydra/launcher: joblib
env:
  backend: native
loop:
  stop_when_settled: false
video:
  enabled: false
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: range(0,20)
  sweep:
    dir: multirun/benchmark/search_${search.kind}
    subdir: seed${seed}
