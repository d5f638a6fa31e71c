# experiments/train_ppo.py: TorchRL's PPO (schema: cpgrl.config.PPORunConfig)
#   python experiments/train_ppo.py                                # PPO-torque at 5 ms, 5M frames
#   python experiments/train_ppo.py env.reward.preset=locomotion   # the gymnasium walkers' reward
#   python experiments/train_ppo.py ppo.env=virtual                # an MLP over the CPG's input u
#   python experiments/train_ppo.py ppo.env=cpg ppo.episodes=3000  # CPG-PPO: the feedback gains
# PPO runs on the native backend by default (env.backend=native: millions of frames);
# env.backend=bullet for PyBullet.
defaults:
  - ppo_schema
  - env: virtual
  - cpg: taga
  - actor: random_small
  - logger: none
  - run_folder: default  # conf/run_folder/default.yaml: what every recipe's Hydra job shares
  - _self_
  - experiment: null  # conf/experiment/*.yaml: the docs' published runs

# env.backend is native by default (PPORunConfig's own)

hydra:
  help:
    app_name: train_ppo.py
    # only the groups this recipe reads (Hydra lists every group under conf/ otherwise)
    template: |-
      ${hydra.help.header}
      == Configuration groups this recipe uses (group=option) ==
      env (virtual), cpg (taga), actor (random_small, taga, zero), logger (none, csv, tensorboard, wandb, mlflow), sweep (local_parallel, seeds5, slurm)

      == Main keys ==
      ppo.env=torque|virtual|cpg; ppo.frames; env.reward.preset=paper|locomotion|walker; env.thigh_limit; resume=true

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: outputs/ppo/${now:%Y-%m-%d_%H-%M-%S}_${ppo.env}_seed${seed}
  sweep:
    dir: multirun/ppo/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${ppo.env}_seed${seed}_${hydra.job.num}
