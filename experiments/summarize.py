"""Summarise training run folders (train.py or train_cmaes.py) as a Markdown table.

The recipe is ``cpgrl.recipes.summarize`` (installed as ``cpgrl-summarize``); this file runs it from a
source checkout with the same arguments. See that module for its options and run folder.
"""

from cpgrl.recipes.summarize import main

if __name__ == "__main__":
    main()
