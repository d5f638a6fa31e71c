"""The robustness battery on one controller: pushes, slopes, steps, loads, the drive u0.

The recipe is ``cpgrl.recipes.robustness`` (installed as ``cpgrl-robustness``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.robustness import main

if __name__ == "__main__":
    main()
