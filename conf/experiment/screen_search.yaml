# @package _global_
# The tuning screen of a black-box search (docs/search.md): each configuration on the tuning
# seeds 100-102 (never the report seeds 0-19), the benchmark's whole budget, two jobs side by
# side; the configurations are the command line's sweep, three per method, e.g.
#   python experiments/train_search.py -m experiment=screen_search search=ars search.step=0.1,0.3,1.0
# then: python experiments/benchmark.py --method ars_0.1 multirun/screen/search_ars/search.step=0.1 ...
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
      seed: 100,101,102
  job:
    config:
      override_dirname:
        exclude_keys: [seed, experiment, search, resume]
  sweep:
    dir: multirun/screen/search_${search.kind}
    subdir: ${hydra:job.override_dirname}/seed${seed}
