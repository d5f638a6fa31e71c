# The natural-gradient CPG-actor-critic (cpgrl.algos.cpg_actor_critic.AlgoConfig, name=cpg_nac):
# the paper's critic and loop, the actor's step preconditioned by the inverse Fisher
# information of the exploration (Nakamura, Mori, Sato & Ishii 2005, 2007).
#   python experiments/train.py algo=cpg_nac
name: cpg_nac
episodes: 3000
