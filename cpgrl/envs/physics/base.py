"""The batched physics seam: what the biped env needs of a simulator of the body.

A backend simulates ``n`` independent copies of Taga's biped (one per sub-env) on a
:class:`~cpgrl.envs.terrain.Terrain` and exposes:

* ``reset(idx, q, dq) -> valid``: put sub-envs ``idx`` in state ``(q, dq)`` (theta
  convention, ``(len(idx), 6)`` each), clear their ground anchors and clocks;
* ``advance(torques, active, push) -> valid``: ``len(torques)`` physics steps with the
  model torques ``torques[k]`` ``(n, 6)`` (``Tr1 .. Tr6``, ankles gated by contact
  inside) and the hip pushes of ``push`` (a :class:`PushSchedule`, or None), for the
  sub-envs where ``active``; ``valid[i]`` is False where sub-env ``i``'s state became a
  blow-up (non-finite, or beyond the limits of :meth:`set_blowup_limits`), and then its
  measurements are those of its last valid state. ``step(torques, hip_force, active)``
  is one physics step with a given horizontal hip force ``(n,)``;
* the measurement matrix ``measurements`` ``(n, 22)`` (layout
  :data:`cpgrl.envs.body.MEASUREMENTS`) of the current states, the model torques of the
  last step ``applied`` ``(n, 6)``, the clocks ``time`` ``(n,)``, and the named
  accessors of :class:`PhysicsBase` built on them;
* ``set_hip_mass(idx, mass)``, ``set_blowup_limits(v, z)``, ``render(i)``, ``close()``.

The env (:mod:`cpgrl.envs.biped_env`) keeps only the MDP; a second backend is added by
implementing this class, without touching the env.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from cpgrl.envs import body
from cpgrl.envs.terrain import Terrain
from cpgrl.validation import check_choice, check_float, check_int


@dataclass
class PhysicsConfig:
    """Physical constants and numerical set-up (spec section 2; defaults are the spec's).

    Args:
        dt: physics step in seconds. 1 ms by measurement (see ``docs/physics.md``).
        knee: ``"limit"`` (hard joint limit, no hyper-extension, plus ``b2`` viscosity)
            or ``"torque"`` (the explicit visco-elastic stop torque of the transcription).
        ground_force: ``"joint"`` maps each foot force onto the joints through the leg's
            Jacobian (exactly a force at the foot point, one API call); ``"external"``
            applies it with ``applyExternalForce`` at the foot point (PyBullet only).
        kg, bg: ground stiffness (N/m) and damping (N s/m).
        b1: hip viscosity (N m s/rad per rad); b2: knee viscosity (N m s/rad).
        bk, kk: knee-stop damping and stiffness (``knee="torque"`` only).
        solver_iterations: PyBullet constraint-solver iterations (joint limits).
        gravity: m/s^2.
    """

    dt: float = 1e-3
    knee: str = "limit"
    ground_force: str = "joint"
    kg: float = 10000.0
    bg: float = 1000.0
    b1: float = 10.0
    b2: float = 10.0
    bk: float = 1000.0
    kk: float = 10000.0
    solver_iterations: int = 50
    gravity: float = body.GRAVITY

    def __post_init__(self):
        check_float("env.physics.dt", self.dt, 0.0, 0.05, lo_open=True)
        check_choice("env.physics.knee", self.knee, ("limit", "torque"))
        check_choice("env.physics.ground_force", self.ground_force, ("joint", "external"))
        for name in ("kg", "bg", "b1", "b2", "bk", "kk"):
            check_float(f"env.physics.{name}", getattr(self, name), 0.0)
        check_int("env.physics.solver_iterations", self.solver_iterations, 1)
        # the magnitude, pointing down (bullet.py sets -gravity): a negative one lifts
        # the body off and every episode blows up
        check_float("env.physics.gravity", self.gravity, 0.0, lo_open=True)


@dataclass
class PushSchedule:
    """Horizontal hip pushes, per sub-env: push ``j`` of sub-env ``i`` applies the force
    ``force[i, j]`` (N, + forward) while ``0 <= time_i - start[i, j] < duration[i, j]``
    (the physics clock of that sub-env). Arrays of shape ``(n, P)``."""

    start: np.ndarray
    duration: np.ndarray
    force: np.ndarray

    def overlaps(self, time: np.ndarray, span: float) -> bool:
        """Does a push window meet ``[time_i, time_i + span)`` of any sub-env?"""
        return bool(((self.start < time[:, None] + span) &
                     (time[:, None] < self.start + self.duration)).any())  # fmt: skip

    def force_at(self, i: int, t: float) -> float:
        """The summed push force on sub-env ``i`` at its clock ``t`` (the window test
        written as the env always did: ``0 <= t - start < duration - 1e-12``)."""
        total = 0.0
        for s, d, f in zip(self.start[i], self.duration[i], self.force[i]):
            if 0.0 <= t - s < d - 1e-12:
                total += f
        return total


class PhysicsBase(ABC):
    """The physics protocol, and the named batched accessors on the measurement matrix
    shared by every backend.

    A subclass sets ``n``, ``dt``, ``terrain``, ``measurements`` ``(n, 22)``, ``applied``
    ``(n, 6)`` and ``time`` ``(n,)`` and implements the abstract methods (a backend that
    lacks one cannot be built: the error names it). Accessors return views where they
    can (read, do not write).
    """

    n: int
    dt: float
    terrain: Terrain
    measurements: np.ndarray
    applied: np.ndarray
    time: np.ndarray

    @abstractmethod
    def reset(self, idx, q, dq) -> np.ndarray:
        """Put sub-envs ``idx`` in state ``(q, dq)`` ``(len(idx), 6)`` (theta convention),
        clear their ground anchors and clocks. Returns their ``valid`` flags."""

    @abstractmethod
    def advance(self, torques: np.ndarray, active: np.ndarray,
                push: PushSchedule | None = None) -> np.ndarray:  # fmt: skip
        """``len(torques)`` physics steps with the model torques ``torques[k]`` ``(n, 6)``
        and the hip pushes of ``push``, for the sub-envs where ``active``. Returns
        ``valid`` ``(n,)`` (False: a blow-up; its measurements stay its last valid state's)."""

    def step(self, torques: np.ndarray, hip_force: np.ndarray, active: np.ndarray) -> np.ndarray:
        """One physics step with the horizontal hip force ``hip_force`` ``(n,)``: by
        default :meth:`advance` with a push window that opens before and never closes."""
        hf = np.asarray(hip_force, dtype=np.float64).reshape(self.n, 1)
        push = PushSchedule(np.full((self.n, 1), -1.0), np.full((self.n, 1), np.inf), hf)
        return self.advance(np.asarray(torques)[None], active, push)

    @abstractmethod
    def set_hip_mass(self, idx, mass) -> None:
        """The hip mass of sub-envs ``idx`` (kg): a load carried at the hip."""

    @abstractmethod
    def set_blowup_limits(self, v_limit: float, z_limit: float) -> None:
        """A state with a speed above ``v_limit`` or the hip above ``z_limit`` is a
        blow-up (``valid`` False)."""

    @abstractmethod
    def render(self, i: int = 0, **kwargs) -> np.ndarray:
        """An RGB frame ``(H, W, 3)`` of sub-env ``i``."""

    @abstractmethod
    def close(self) -> None:
        """Release the backend's resources."""

    # --- the state
    @property
    def q(self) -> np.ndarray:
        """``(n, 6)`` generalized coordinates (hip x, z, four angles from vertical)."""
        return self.measurements[:, body.Q]

    @property
    def dq(self) -> np.ndarray:
        return self.measurements[:, body.DQ]

    @property
    def hip_pos(self) -> np.ndarray:
        """``(n, 2)`` hip (x, z), m."""
        return self.measurements[:, body.HIP_POS]

    @property
    def hip_vel(self) -> np.ndarray:
        return self.measurements[:, body.HIP_VEL]

    @property
    def theta(self) -> np.ndarray:
        """``(n, 4)`` thigh_r, thigh_l, shank_r, shank_l from vertical, rad."""
        return self.measurements[:, body.THETA]

    @property
    def dtheta(self) -> np.ndarray:
        return self.measurements[:, body.DTHETA]

    @property
    def foot_pos(self) -> np.ndarray:
        """``(n, 4)`` (x_r, z_r, x_l, z_l) of the point feet, m, world frame."""
        return self.measurements[:, body.FOOT]

    @property
    def contact(self) -> np.ndarray:
        """``(n, 2)`` contact flags, 1.0 where the ground pushes up on the foot."""
        return self.measurements[:, body.CONTACT]

    @property
    def grf(self) -> np.ndarray:
        """``(n, 4)`` ground forces on the feet (Fx_r, Fz_r, Fx_l, Fz_l), N."""
        return self.measurements[:, body.GRF]

    # --- heights above the terrain
    @property
    def hip_height(self) -> np.ndarray:
        """``(n,)`` the hip above the ground under it, m."""
        m = self.measurements
        if self.terrain.flat:
            return m[:, 1]
        return m[:, 1] - self.terrain.height(m[:, 0])

    @property
    def foot_height(self) -> np.ndarray:
        """``(n, 2)`` each foot above the ground under it, m."""
        m = self.measurements
        if self.terrain.flat:
            return m[:, body.FOOT_Z]
        return m[:, body.FOOT_Z] - self.terrain.height(m[:, body.FOOT_X])
