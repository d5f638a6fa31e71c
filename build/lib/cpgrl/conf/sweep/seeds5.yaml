# @package _global_
# Five seeds: python experiments/train.py -m +sweep=seeds5 (or train_cmaes.py / train_ppo.py)
hydra:
  sweeper:
    params:
      seed: 0,1,2,3,4
