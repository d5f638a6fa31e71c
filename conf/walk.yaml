# experiments/walk.py: run a controller on the virtual system (schema: cpgrl.config.WalkRunConfig)
#   python experiments/walk.py actor.preset=taga duration_s=20
#   python experiments/walk.py actor.gains='[1.5,1.0,1.5,1.5,-3.0,1.5,3.0,1.5]' cpg.u0=6.0
defaults:
  - walk_schema
  - _self_

actor:
  preset: taga

hydra:
  run:
    dir: outputs/walk/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/walk/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  # the recipe writes the run's own config.yaml; Hydra's .hydra/ copy would be rewritten
  # by every resume with the resuming command line's values
  output_subdir: null
