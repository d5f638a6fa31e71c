# The CPG-actor-critic as the 2002 paper writes it (issue 36): the critic on z = (nu, x, u)
# (critic=ngnet_paper, 41 inputs, u itself), the one-step Sarsa target r + gamma Q(z') of
# eq. 8 (nstep 1), the actor's step of eq. 9 as plain gradient ascent on sum_t dQ/du du/dpsi
# with a fixed step (SGD, no momentum), Gaussian noise on u. The paper leaves the step, the
# noise, gamma and the NGnet's settings open: here they are the default learner's
# (docs/learning.md); the step, 0.1, is the screen's choice on the tuning seeds 100-102
# (docs/paper.md: 0.1, 0.3 and 1.0 all tied at no walk; the first listed).
#   python experiments/train.py algo=paper seed=100      # the protocol's budget (train.yaml's default)
defaults:
  - exploration: action
  - update: dq_du
  - override /critic@_global_.critic: ngnet_paper
  - _self_
nstep: 1
update:
  optimizer: sgd
  lr: 0.1
