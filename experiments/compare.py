"""Compare methods from their run folders: a table and learning curves.

The recipe is ``cpgrl.recipes.compare`` (installed as ``cpgrl-compare``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.compare import main

if __name__ == "__main__":
    main()
