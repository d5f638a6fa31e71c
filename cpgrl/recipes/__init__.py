"""The recipes (Hydra entry points) as package modules, so an installed cpgrl runs them:
``cpgrl-train`` (``train``), ``cpgrl-walk``, ``cpgrl-cmaes``, ``cpgrl-ppo``,
``cpgrl-robustness``, ``cpgrl-summarize``, ``cpgrl-compare``; ``experiments/*.py`` call
the same ``main`` from a source checkout. The configs are packaged as ``cpgrl.conf``."""
