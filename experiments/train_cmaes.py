"""CMA-ES over the eight feedback gains, the derivative-free baseline.

The recipe is ``cpgrl.recipes.train_cmaes`` (installed as ``cpgrl-cmaes``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.train_cmaes import main

if __name__ == "__main__":
    main()
