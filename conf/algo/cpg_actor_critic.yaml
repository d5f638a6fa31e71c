# The learner (cpgrl.algos.cpg_ac): the paper's actor update (dq_du) and exploration (noise
# on u); every default is the dataclass's (cpgrl.algos.cpg_ac.AlgoConfig and each part's
# config), chosen in docs/learning.md. Swap a part: algo/update=advantage, algo/exploration=gains.
defaults:
  - exploration: action
  - update: dq_du
  - _self_
