# @package _global_
# The 2002 paper's learner as written (algo=paper) at the paper's budget (issue 36,
# docs/paper.md): 10,000 episodes, the whole budget (no early stop), the native backend,
# seeds 0-9, two jobs side by side. The budget marks go on past the benchmark's last
# (15,000 s) so that the run reaches its 10,000th episode: experiments/benchmark.py reads it
# at the benchmark's marks, or at these with --marks 250 500 1000 2000 3000 6000 12000.
#   python experiments/train.py -m experiment=paper_ten_seeds   # (the preset's step: the screen's 0.1)
defaults:
  - override /algo: paper
  - override /hydra/launcher: joblib
env:
  backend: native
algo:
  episodes: 10000
  stop_when_settled: false
protocol:
  budgets_episodes: [250, 500, 1000, 2000, 3000, 6000, 12000]
video:
  enabled: false
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: range(0,10)
  job:
    config:
      override_dirname:
        exclude_keys: [seed, experiment, resume]
  sweep:
    dir: multirun/paper/ten_seeds
    subdir: seed${seed}
