# experiments/walk.py: run a controller on the virtual system (schema: cpgrl.config.WalkRunConfig)
#   python experiments/walk.py actor.preset=taga duration_s=20
#   python experiments/walk.py actor.gains='[1.5,1.0,1.5,1.5,-3.0,1.5,3.0,1.5]' cpg.u0=6.0
defaults:
  - walk_schema
  - env: virtual
  - cpg: taga
  - actor: taga
  - run_folder: default  # conf/run_folder/default.yaml: what every recipe's Hydra job shares
  - _self_
  - experiment: null  # conf/experiment/*.yaml: the docs' published runs


hydra:
  help:
    app_name: walk.py
    # only the groups this recipe reads (Hydra lists every group under conf/ otherwise)
    template: |-
      ${hydra.help.header}
      == Configuration groups this recipe uses (group=option) ==
      env (virtual), cpg (taga), actor (random_small, taga, zero)

      == Main keys ==
      from_run=<run folder> controller=result|final|first_walk; duration_s; video.*

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: outputs/walk/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/walk/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
