# The learner (cpgrl.algos.cpg_actor_critic.AlgoConfig); defaults chosen in docs/learning.md.
episodes: 3000
