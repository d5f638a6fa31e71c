"""Reward terms of the CPG-actor-critic paper (Sato, Nakamura & Ishii 2002, section 4).

    r~(x) = 0.5 r_height(x) + 0.02 r_speed(x)
    r_height = h_hip - 0.8 - min(h_foot_r, h_foot_l)     (keep the hip high)
    r_speed  = max(-1, min(dx_hip/dt, 1))                (move forward)

Pure functions on numpy arrays (batched over leading dimensions); each returns the
*weighted* term, so the reward is exactly the sum of the terms.
"""

from __future__ import annotations

import numpy as np


def height_term(hip_z, foot_z_r, foot_z_l, weight: float = 0.5, offset: float = 0.8):
    """``weight * (h_hip - offset - min(h_foot_r, h_foot_l))`` (m, weighted)."""
    return weight * (hip_z - offset - np.minimum(foot_z_r, foot_z_l))


def speed_term(hip_dx, weight: float = 0.02, limit: float = 1.0):
    """``weight * clip(dx_hip/dt, -limit, limit)`` (m/s, weighted)."""
    return weight * np.clip(hip_dx, -limit, limit)
