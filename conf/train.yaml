# experiments/train.py: the CPG-actor-critic on Taga's biped (schema: cpgrl.config.TrainRunConfig)
#   python experiments/train.py seed=3 algo.episodes=500
#   python experiments/train.py -m seed=0,1,2,3,4
#   python experiments/train.py resume=true hydra.run.dir=<an earlier run folder>
defaults:
  - train_schema
  - env: virtual
  - cpg: taga
  - actor: random_small
  - critic: ngnet_reduced
  - algo: cpg_actor_critic
  - logger: none
  - run_folder: default  # conf/run_folder/default.yaml: what every recipe's Hydra job shares
  - _self_
  - experiment: null  # conf/experiment/*.yaml: the docs' published runs

seed: 0

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: seed${seed}_${hydra.job.num}
