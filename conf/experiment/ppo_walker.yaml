# @package _global_
# PPO-torque on an MDP whose optimum is a walk (docs/ppo.md, issue 37): the walker reward
# (Walker2d's form, the rewarded speed clipped at 1.5 m/s), the posture fall rule (the hip
# below 0.9 m or a thigh past 90 degrees; the walk tests judge by the protocol's own rule),
# a 2 s discount horizon and GAE lambda 0.99 (its window dt / (1 - gamma lambda) is 0.4 s),
# reset noise on angles and rates,
# one gradient clip per network, orthogonal initialisation with a small policy head,
# 64 sub-envs on the native backend. These settings were set by the reasoning in
# docs/ppo.md, not screened (0 configurations on tuning seeds so far).
#   python experiments/train_ppo.py experiment=ppo_walker seed=100
env:
  backend: native
  reward:
    preset: walker
  fall_height: 0.9
  thigh_limit: 1.5708
  init_noise: 0.05
  init_noise_rate: 0.5
ppo:
  env: torque
  num_envs: 64
  frames: 10000000
  minibatch_size: 4096
  horizon_s: 2.0
  gae_horizon_s: 0.5
  separate_clip: true
  orthogonal_init: true
  init_sigma: 0.2
