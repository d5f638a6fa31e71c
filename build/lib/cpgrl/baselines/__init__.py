"""Baselines on the same robot: CMA-ES over the feedback gains."""
