"""Run a CPG controller on Taga's biped and measure its gait.

The recipe is ``cpgrl.recipes.walk`` (installed as ``cpgrl-walk``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.walk import main

if __name__ == "__main__":
    main()
