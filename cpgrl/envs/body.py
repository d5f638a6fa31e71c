"""Taga's (1991) five-link planar biped: its constants and its state layouts, named once.

Everything here is the model spec's (``docs/spec/taga_biped.md`` sections 1 and 5) in SI units, in
cpgrl's angle convention: ``theta`` is a segment's angle **from the vertical**, positive
when its distal end is behind its proximal end (the CPG-actor-critic paper's theta; the
spec's reference data use ``th = theta + pi/2``).

The generalized state is ``q = (hip x, hip z, theta_thigh_r, theta_thigh_l,
theta_shank_r, theta_shank_l)`` with rates ``dq``.

Two layouts are tables here, and everything else reads them:

* :data:`MEASUREMENTS`: the measurement vector every physics backend fills per sub-env
  (the physics seam, :mod:`cpgrl.envs.physics`), with named slices;
* :data:`BODY_OUTPUTS`: the body observations of the env (key, size, what), from which
  the env builds its specs and its output tensordict.
"""

from __future__ import annotations

import math

# ---------------------------------------------------------------- constants (spec s. 1)
HIP_MASS = 48.0  # kg, head-arms-trunk as a point mass (never rotates)
THIGH_MASS = 7.0  # kg
SHANK_MASS = 4.0  # kg
THIGH_LENGTH = 0.5  # m, uniform rod, CoM at mid-length
SHANK_LENGTH = 0.6  # m, uniform rod; its distal end is the point foot
THIGH_INERTIA = THIGH_MASS * THIGH_LENGTH**2 / 12  # kg m^2 about the CoM
SHANK_INERTIA = SHANK_MASS * SHANK_LENGTH**2 / 12  # kg m^2 about the CoM
TOTAL_MASS = HIP_MASS + 2 * (THIGH_MASS + SHANK_MASS)  # kg
GRAVITY = 9.8  # m/s^2
SLIDER_MASS = 0.001  # kg, the URDF's link between the two prismatic hip joints (x only)

# PyBullet's joints, in the order of the generalized coordinates' drivers
JOINT_NAMES = ("hip_x", "hip_z", "hip_r", "knee_r", "hip_l", "knee_l")

# Reference initial condition (spec section 5): right leg straight in front, left behind.
REFERENCE_Q0 = (0.0, 1.09, -0.05 * math.pi, 0.07 * math.pi, -0.05 * math.pi, 0.07 * math.pi)
START_HIP_HEIGHT = REFERENCE_Q0[1]  # m


def foot_heights(q) -> tuple[float, float]:
    """The two feet's heights (m) above z = 0 at the generalized state ``q`` (flat
    ground; angles from the vertical)."""
    hz = q[1]
    return tuple(hz - THIGH_LENGTH * math.cos(q[2 + leg]) - SHANK_LENGTH * math.cos(q[4 + leg])
                 for leg in (0, 1))  # fmt: skip


def perturbed_start(d_theta, d_rate) -> tuple[list[float], list[float]]:
    """The reference initial condition with its four angles moved by ``d_theta`` (rad)
    and the four angular rates set to ``d_rate`` (rad/s), the hip at rest; the hip is
    raised or lowered so the lower foot keeps the reference's clearance (the right
    foot's 3.5 mm), so no foot starts in the ground. Returns ``(q, dq)``."""
    q = list(REFERENCE_Q0)
    clearance = min(foot_heights(q))
    for k in range(4):
        q[2 + k] += float(d_theta[k])
    q[1] += clearance - min(foot_heights(q))
    return q, [0.0, 0.0, *(float(w) for w in d_rate)]

# ---------------------------------------------------------------- measurement vector
MEASUREMENTS = (
    "hip_x", "hip_z",
    "theta_thigh_r", "theta_thigh_l", "theta_shank_r", "theta_shank_l",
    "d_hip_x", "d_hip_z",
    "d_theta_thigh_r", "d_theta_thigh_l", "d_theta_shank_r", "d_theta_shank_l",
    "foot_x_r", "foot_z_r", "foot_x_l", "foot_z_l",
    "grf_x_r", "grf_z_r", "grf_x_l", "grf_z_l",
    "contact_r", "contact_l",
)  # fmt: skip
M = {name: i for i, name in enumerate(MEASUREMENTS)}
N_MEASUREMENTS = len(MEASUREMENTS)
Q = slice(0, 6)  # the generalized coordinates
DQ = slice(6, 12)  # their rates
HIP_POS = slice(0, 2)
THETA = slice(2, 6)
HIP_VEL = slice(6, 8)
DTHETA = slice(8, 12)
FOOT = slice(12, 16)  # (x_r, z_r, x_l, z_l), world frame
FOOT_X = [12, 14]
FOOT_Z = [13, 15]
GRF = slice(16, 20)  # (Fx_r, Fz_r, Fx_l, Fz_l), N, on the feet
CONTACT = slice(20, 22)  # (c_r, c_l), 1.0 where the ground pushes up on the foot

# ---------------------------------------------------------------- env observations
# (key, size, content). ``hip_height`` and ``foot_height`` are heights above the ground
# under the point (the terrain's height there); on flat ground they are the world z.
BODY_OUTPUTS = (
    ("hip_pos", 2, "hip (x, z), m, world frame"),
    ("hip_vel", 2, "hip (dx, dz), m/s"),
    ("hip_height", 1, "hip above the ground under it, m"),
    ("theta", 4, "thigh_r, thigh_l, shank_r, shank_l from vertical, rad"),
    ("dtheta", 4, "their rates, rad/s"),
    ("foot_height", 2, "right and left foot above the ground under it, m"),
    ("contact", 2, "contact flags (c_r, c_l), 0 or 1"),
    ("grf", 4, "ground forces on the feet (Fx_r, Fz_r, Fx_l, Fz_l), N"),
    ("time", 1, "simulated time since reset, s"),
)
# where each comes from in the measurement vector (None: computed by the env)
BODY_SOURCES = {
    "hip_pos": [0, 1], "hip_vel": [6, 7], "hip_height": None, "theta": [2, 3, 4, 5],
    "dtheta": [8, 9, 10, 11], "foot_height": None, "contact": [20, 21],
    "grf": [16, 17, 18, 19], "time": None,
}  # fmt: skip
# on flat ground the heights above ground are world z: measurement columns too
FLAT_SOURCES = {"hip_height": [1], "foot_height": [13, 15]}
FLAGS = ("fall", "nonfinite")
