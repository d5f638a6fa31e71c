# @package _global_
# CPG-PPO with a step sized to its parameters (docs/ppo.md, issue 37): PPO on the
# CPG-actor-critic's own policy (the eight feedback gains as the mean, a learned log-std
# on u, the flexors' noise mirrored on the extensors) and its own MDP (the paper's reward,
# 5 s episodes, 30 ms, from small random gains), the gains stepped at the
# CPG-actor-critic's scale (ppo.actor_lr; the value network at 3e-4), a constant step (the
# protocol's marks end the run), one gradient clip per network, a 2 s horizon, GAE from
# 0.5 s, the rewards scaled by the discounted return's running std, under the benchmark
# protocol at its marks. ppo.actor_lr was screened on tuning seeds
# (experiment=screen_cpg_ppo, docs/ppo.md); the other settings were set by reasoning.
#   python experiments/train_ppo.py experiment=cpg_ppo seed=100
env:
  backend: native
ppo:
  env: cpg
  frames: 100000000  # a cap only: the last budget mark ends the run
  actor_lr: 0.03
  anneal_lr: false
  horizon_s: 2.0
  gae_horizon_s: 0.5
  normalize_reward: true
  separate_clip: true
video:
  enabled: false
