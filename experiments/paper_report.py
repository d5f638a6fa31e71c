"""The course of learning of algo=paper runs (docs/paper.md).

The recipe is ``cpgrl.recipes.paper_report`` (installed as ``cpgrl-paper-report``); this file runs
it from a source checkout with the same arguments. See that module for its options.
"""

from cpgrl.recipes.paper_report import main

if __name__ == "__main__":
    main()
