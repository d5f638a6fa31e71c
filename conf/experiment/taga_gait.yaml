# @package _global_
# docs/physics.md's gait of Taga's gains (walk.py):
#   python experiments/walk.py experiment=taga_gait
actor:
  preset: taga
duration_s: 20.0
