# experiments/train_search.py: a black-box search over the eight gains (schema: SearchRunConfig)
#   python experiments/train_search.py search=ars seed=3
#   python experiments/train_search.py -m search=random,cmaes,ars,pgpe,bo seed=0,1
defaults:
  - search_schema
  - env: virtual
  - cpg: taga
  - actor: random_small
  - search: cmaes
  - run_folder: default  # conf/run_folder/default.yaml: what every recipe's Hydra job shares
  - _self_
  - experiment: null  # conf/experiment/*.yaml: the docs' published runs

# env.backend is native by default (SearchRunConfig's own): a generation is one compiled call

hydra:
  help:
    app_name: train_search.py
    template: |-
      ${hydra.help.header}
      == Configuration groups this recipe uses (group=option) ==
      env (virtual), cpg (taga), actor (random_small, taga, zero), search (cmaes, random, ars, pgpe, bo), sweep (local_parallel, seeds5, slurm)

      == Main keys ==
      search.*; loop.*; criterion.*; protocol.*; evaluation.*

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: outputs/search/${search.kind}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/search/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${search.kind}_seed${seed}
