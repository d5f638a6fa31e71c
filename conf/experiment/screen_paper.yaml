# @package _global_
# The step screen of algo=paper (docs/paper.md, the rule written before the screen ran):
# three SGD steps on the tuning seeds 100-102 at the paper's budget (experiment=paper_ten_seeds'
# run), judged on the selection set:
#   python experiments/train.py -m experiment=screen_paper algo.update.lr=0.1,0.3,1.0
defaults:
  - paper_ten_seeds
  - _self_
hydra:
  sweeper:
    params:
      seed: 100,101,102
  sweep:
    dir: multirun/screen/paper
    subdir: ${hydra:job.override_dirname}/seed${seed}
