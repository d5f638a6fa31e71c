"""A black-box search over the eight feedback gains (search=cmaes|random|ars|pgpe|bo).

The recipe is ``cpgrl.recipes.train_search`` (installed as ``cpgrl-search``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.train_search import main

if __name__ == "__main__":
    main()
