"""TorchRL's PPO on Taga's biped: the end-to-end baselines and CPG-PPO.

The recipe is ``cpgrl.recipes.train_ppo`` (installed as ``cpgrl-ppo``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.train_ppo import main

if __name__ == "__main__":
    main()
