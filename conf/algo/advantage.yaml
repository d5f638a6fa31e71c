# The CPG-actor-critic with the likelihood-ratio actor (algo/update=advantage): the paper's
# critic and loop; the actor follows the critic's n-step advantage times the exploration's
# score instead of the critic's dQ/du, at a larger Adam step (0.1: the largest of 0.03 / 0.05 /
# 0.1 / 0.2 / 0.4 at which every seed walked; docs/learning.md), and 0.3 x that once the walk
# test first passes (0.03, the default learner's step, at which its late phase holds; at a
# constant 0.1 the gains kept moving and the final controllers fell).
#   python experiments/train.py algo=advantage
defaults:
  - exploration: action
  - update: advantage
  - _self_
update:
  lr: 0.1
step_after_walk: 0.3
