# The test double's preset (tests/doubles/ascent_flip.py): the one yaml a new update needs.
defaults:
  - exploration: action
  - update: dq_du_flipped
  - _self_
update:
  lr: 1.0
