# @package _global_
# PPO-torque on an MDP whose optimum is a walk (docs/ppo.md, issue 37): the walker reward
# (Walker2d's form, the rewarded speed clipped at 1.5 m/s), the posture fall rule (the hip
# below 0.9 m or a thigh past 90 degrees; the walk tests judge by the protocol's own rule),
# a 2 s discount horizon and GAE lambda from a 0.5 s horizon (its window
# dt / (1 - gamma lambda) is 0.4 s), the rewards scaled by the discounted return's running
# std (not centred), reset noise on angles and rates, one gradient clip per network,
# orthogonal initialisation with a small policy head, 64 sub-envs on the native backend,
# a constant step (the protocol's marks end the run: an annealed step would depend on
# where), under the benchmark protocol: the result picked on the selection set and
# recorded at the benchmark's marks and on to 10,000 episodes' worth (50,000 simulated s:
# 10M frames at 5 ms), read at the benchmark's marks by experiments/benchmark.py.
# The control interval (ppo.n_substeps) was screened on tuning seeds (experiment=screen_ppo,
# docs/ppo.md); the other settings were set by the reasoning in docs/ppo.md, not screened.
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
  frames: 200000000  # a cap only: the last budget mark ends the run
  minibatch_size: 4096
  anneal_lr: false
  horizon_s: 2.0
  gae_horizon_s: 0.5
  normalize_reward: true
  separate_clip: true
  orthogonal_init: true
  init_sigma: 0.2
protocol:
  budgets_episodes: [250, 500, 1000, 2000, 3000, 6000, 10000]
video:
  enabled: false
