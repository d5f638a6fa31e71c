# experiments/robustness.py: the robustness battery (schema: cpgrl.config.RobustnessRunConfig)
#   python experiments/robustness.py actor.preset=taga
#   python experiments/robustness.py from_run=outputs/train/<run> controller=result
defaults:
  - robustness_schema
  - env: virtual
  - cpg: taga
  - _self_

actor:
  preset: taga

hydra:
  run:
    dir: outputs/robustness/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/robustness/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  output_subdir: null
