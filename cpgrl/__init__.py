"""cpgrl: CPG-based reinforcement learning (CPG-actor-critic on Taga's biped)."""

__version__ = "0.1.0"
