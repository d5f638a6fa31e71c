# algo=advantage_gains with the pair's mean return as the baseline (algo/update=pair): each
# mirrored pair (a + delta, a - delta) steps the gains by mean_t (G_t^+ - G_t^-) delta /
# sigma^2, G_t the 40-step return the critic bootstraps; the pair's mean is even in delta, a
# zero-mean baseline, which the critic's V(S_t) is not. Measured in docs/learning.md ("A
# zero-mean baseline"). What it is: PGPE / ARS's symmetric-sampling gradient (the pair's
# return difference times its perturbation) with the critic bootstrapping the returns.
#   python experiments/train.py algo=advantage_pair
defaults:
  - exploration: gains
  - update: pair
  - _self_
exploration:
  antithetic: true
update:
  lr: 0.4
rollout_batch: 2
episodes_per_update: 2
nstep: 40
step_after_walk: 0.1
