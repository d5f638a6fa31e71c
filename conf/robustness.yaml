# experiments/robustness.py: the robustness battery (schema: cpgrl.config.RobustnessRunConfig)
#   python experiments/robustness.py actor.preset=taga
#   python experiments/robustness.py from_run=outputs/train/<run> controller=result
defaults:
  - robustness_schema
  - env: virtual
  - cpg: taga
  - actor: taga
  - run_folder: default  # conf/run_folder/default.yaml: what every recipe's Hydra job shares
  - _self_


hydra:
  help:
    app_name: robustness.py
    # only the groups this recipe reads (Hydra lists every group under conf/ otherwise)
    template: |-
      ${hydra.help.header}
      == Configuration groups this recipe uses (group=option) ==
      env (virtual), cpg (taga), actor (random_small, taga, zero)

      == Main keys ==
      from_run=<run folder> controller=result|final|first_walk; battery.*

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: outputs/robustness/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/robustness/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
