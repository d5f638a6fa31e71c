# The natural-gradient CPG-actor-critic (cpgrl.algos.cpg_actor_critic.AlgoConfig, name=cpg_nac):
# the paper's critic and loop, the actor's step preconditioned by the inverse Fisher
# information of the exploration (Nakamura, Mori, Sato & Ishii 2005, 2007), a step of
# natural_step in that metric (0.1: chosen on 5 seeds, docs/learning.md).
#   python experiments/train.py algo=cpg_nac
#   python experiments/train.py algo=cpg_nac algo.nac_critic=compatible algo.episodes_per_update=10
name: cpg_nac
episodes: 3000
natural_step: 0.1
