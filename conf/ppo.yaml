# experiments/train_ppo.py: TorchRL's PPO (schema: cpgrl.config.PPORunConfig)
#   python experiments/train_ppo.py ppo.env=torque      # MLP on the six joint torques
#   python experiments/train_ppo.py ppo.env=virtual     # MLP over the virtual system's u
defaults:
  - ppo_schema
  - env: virtual
  - cpg: taga
  - _self_

seed: 0

hydra:
  run:
    dir: outputs/ppo/${now:%Y-%m-%d_%H-%M-%S}_${ppo.env}_seed${seed}
  sweep:
    dir: multirun/ppo/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${ppo.env}_seed${seed}_${hydra.job.num}
  job:
    chdir: false
  # the recipe writes the run's own config.yaml; Hydra's .hydra/ copy would be rewritten
  # by every resume with the resuming command line's values
  output_subdir: null
