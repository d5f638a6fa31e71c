# @package _global_
# What every recipe's Hydra job shares (each recipe's yaml sets its own run and sweep dir):
# the job runs in the caller's directory, and the recipe writes the run's own config.yaml
# (Hydra's .hydra/ copy would be rewritten by every resume with the resuming command
# line's values).
hydra:
  job:
    chdir: false
  output_subdir: null
