"""The robust-walk benchmark's table and figure from run folders (docs/protocol.md).

The recipe is ``cpgrl.recipes.benchmark`` (installed as ``cpgrl-benchmark``); this file runs
it from a source checkout with the same arguments. See that module for its options.
"""

from cpgrl.recipes.benchmark import main

if __name__ == "__main__":
    main()
