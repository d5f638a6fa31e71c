# Eight episodes rolled out side by side per actor update (algo.rollout_batch), with the step
# size raised to match the 8x fewer updates:
#   python experiments/train.py algo=batched8
# Measured against the default loop in docs/speed.md ("the batched learner").
defaults:
  - exploration: action
  - update: dq_du
  - _self_
update:
  lr: 0.05
rollout_batch: 8
episodes_per_update: 8
