"""Train the CPG-actor-critic on Taga's biped (Sato, Nakamura & Ishii 2002).

The recipe is ``cpgrl.recipes.train`` (installed as ``cpgrl-train``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.train import main

if __name__ == "__main__":
    main()
