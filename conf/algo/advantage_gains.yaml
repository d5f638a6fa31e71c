# The CPG-actor-critic with the likelihood-ratio actor exploring in the gains: each rollout
# runs the gains a + delta, delta ~ N(0, 0.5^2 I_8) held for the episode, in mirrored pairs
# (a + delta, a - delta side by side, one actor step per pair); the NGnet critic learns the
# 40-step return (1.2 s) and serves as the baseline; Adam step 0.4, x 0.1 once the walk test
# first passes. Chosen by the screen in docs/learning.md ("Exploring in the gains"). What it
# is: a parameter-space policy gradient of the PGPE / ARS family (Sehnke et al. 2010; Mania et
# al. 2018: mirrored perturbations of the policy's parameters, one per episode) whose return is
# bootstrapped by the critic, not the paper's actor-critic.
#   python experiments/train.py algo=advantage_gains
defaults:
  - exploration: gains
  - update: advantage
  - _self_
exploration:
  antithetic: true
update:
  lr: 0.4
rollout_batch: 2
episodes_per_update: 2
nstep: 40
step_after_walk: 0.1
