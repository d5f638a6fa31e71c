# The natural-gradient CPG-actor-critic (algo/update=natural): the paper's critic and loop,
# the actor's step preconditioned by the inverse Fisher information of the exploration
# (Nakamura, Mori, Sato & Ishii 2005, 2007), a step of 0.1 in that metric (the default of
# algo.update.step: chosen on 5 seeds, docs/learning.md).
#   python experiments/train.py algo=cpg_nac
#   python experiments/train.py algo=cpg_nac algo/update=compatible algo.episodes_per_update=10
defaults:
  - exploration: action
  - update: natural
  - _self_
