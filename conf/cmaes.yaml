# experiments/train_cmaes.py: CMA-ES over the eight feedback gains (schema: CMAESRunConfig)
defaults:
  - cmaes_schema
  - env: virtual
  - cpg: taga
  - actor: random_small
  - _self_

seed: 0

hydra:
  run:
    dir: outputs/cmaes/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/cmaes/${now:%Y-%m-%d_%H-%M-%S}
    subdir: seed${seed}_${hydra.job.num}
  job:
    chdir: false
  # the recipe writes the run's own config.yaml; Hydra's .hydra/ copy would be rewritten
  # by every resume with the resuming command line's values
  output_subdir: null
