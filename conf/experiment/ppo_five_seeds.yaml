# @package _global_
# docs/results.md's PPO rows (train_ppo.py), five seeds, two jobs side by side:
#   python experiments/train_ppo.py -m experiment=ppo_five_seeds                       # PPO-torque, paper reward
#   python experiments/train_ppo.py -m experiment=ppo_five_seeds env.reward.preset=locomotion
#   python experiments/train_ppo.py -m experiment=ppo_five_seeds ppo.env=cpg ppo.episodes=3000
# These runs predate the benchmark protocol; its last mark here (150,000 simulated s)
# lies past ppo.frames' 5M frames at every control interval (25,000 s at 5 ms, 150,000 at
# 30 ms), so each run still ends at ppo.frames / ppo.episodes and its step anneals over
# ppo.frames, as recorded.
defaults:
  - override /hydra/launcher: joblib
protocol:
  budgets_episodes: [250, 500, 1000, 2000, 3000, 30000]
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 0,1,2,3,4
  sweep:
    dir: multirun/ppo/${ppo.env}_${env.reward.preset}
    subdir: seed${seed}
