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

# The main job (README's first command) is the robust-walk benchmark's run of the learner:
# the native backend, the protocol's whole budget of 15,000 simulated seconds (its last
# mark ends the run; algo.episodes only caps it), the result tracked on the selection set.
# Measured on seeds 0-19 (docs/protocol.md, "The table"): a robust walker at the end on
# 15/20 (9/10 of seeds 0-9), about a minute of wall time per run. PyBullet: env.backend=bullet;
# the earlier stop at a settled result: algo.stop_when_settled=true. These defaults are
# cpgrl.config.TrainRunConfig's own (not restated here: a default is set in one place).

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: seed${seed}_${hydra.job.num}
