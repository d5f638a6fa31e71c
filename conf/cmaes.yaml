# experiments/train_cmaes.py: CMA-ES over the eight feedback gains (schema: CMAESRunConfig)
defaults:
  - cmaes_schema
  - env: virtual
  - cpg: taga
  - actor: random_small
  - run_folder: default  # conf/run_folder/default.yaml: what every recipe's Hydra job shares
  - _self_
  - experiment: null  # conf/experiment/*.yaml: the docs' published runs


hydra:
  help:
    app_name: train_cmaes.py
    # only the groups this recipe reads (Hydra lists every group under conf/ otherwise)
    template: |-
      ${hydra.help.header}
      == Configuration groups this recipe uses (group=option) ==
      env (virtual), cpg (taga), actor (random_small, taga, zero), sweep (local_parallel, seeds5, slurm)

      == Main keys ==
      cmaes.*; criterion.*; evaluation.*

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: outputs/cmaes/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/cmaes/${now:%Y-%m-%d_%H-%M-%S}
    subdir: seed${seed}_${hydra.job.num}
