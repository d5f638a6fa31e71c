"""PyBullet simulation of Taga's (1991) five-link planar biped.

One :class:`BipedPhysics` owns one PyBullet client (``bullet_client.BulletClient`` in
``DIRECT`` mode) and knows nothing about tasks, rewards or TorchRL. It applies the model's
forces that PyBullet does not provide itself (model spec ``taga_biped.md`` section 2):

* the ground: an anchored spring-damper at each point foot, acting only below z = 0;
* the hip viscosity ``-b1 |theta_thigh| dtheta_thigh``;
* the knee: the near-rigid stop as a hard joint limit (``knee="limit"``, the spec's advice
  for an engine with joint limits) plus the ``b2`` viscosity, or the explicit stop torque
  of the transcription (``knee="torque"``, needs a physics step of about 0.2 ms);
* the six CPG torques ``(Tr1 .. Tr6)`` with the ankle acting on the stance shank only.

Angle convention used throughout cpgrl: ``theta`` is a segment's angle **from the
vertical**, positive when its distal end is behind its proximal end (the CPG-actor-critic
paper's convention). The spec's reference data use ``th = theta + pi/2``.

The generalized state is ``q = (hip x, hip z, theta_thigh_r, theta_thigh_l,
theta_shank_r, theta_shank_l)`` with rates ``dq``. PyBullet's joints are
``q_hip = theta_thigh`` and ``q_knee = theta_shank - theta_thigh`` (knee flexion >= 0).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import os
import sys
import weakref
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from cpgrl.envs import kernels
from cpgrl.validation import check_choice, check_float, check_int

log = logging.getLogger(__name__)

# Body (spec section 1), SI units.
HIP_MASS = 48.0  # kg
THIGH_MASS = 7.0  # kg
SHANK_MASS = 4.0  # kg
THIGH_LENGTH = 0.5  # m
SHANK_LENGTH = 0.6  # m
TOTAL_MASS = HIP_MASS + 2 * (THIGH_MASS + SHANK_MASS)  # kg
GRAVITY = 9.8  # m/s^2

JOINT_NAMES = ("hip_x", "hip_z", "hip_r", "knee_r", "hip_l", "knee_l")

# Layout of the measurement vector returned by :meth:`BipedPhysics.observe`.
OBS_FIELDS = (
    "hip_x", "hip_z",
    "theta_thigh_r", "theta_thigh_l", "theta_shank_r", "theta_shank_l",
    "d_hip_x", "d_hip_z",
    "d_theta_thigh_r", "d_theta_thigh_l", "d_theta_shank_r", "d_theta_shank_l",
    "foot_x_r", "foot_z_r", "foot_x_l", "foot_z_l",
    "grf_x_r", "grf_z_r", "grf_x_l", "grf_z_l",
    "contact_r", "contact_l",
)  # fmt: skip
OBS = {name: i for i, name in enumerate(OBS_FIELDS)}
OBS_SIZE = len(OBS_FIELDS)
Q = slice(0, 6)  # generalized coordinates in OBS
DQ = slice(6, 12)  # their rates
FOOT = slice(12, 16)  # (x_r, z_r, x_l, z_l)
GRF = slice(16, 20)  # (Fx_r, Fz_r, Fx_l, Fz_l)
CONTACT = slice(20, 22)  # (c_r, c_l), 0.0 or 1.0

_NO_TORQUE = np.zeros(6)
# Live clients, disconnected at interpreter exit before the modules are torn down
# (pybullet_utils' BulletClient.__del__ fails once ``os`` is gone).
_LIVE: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    for phys in list(_LIVE):
        phys.close()


# Reference initial condition (spec section 5), theta convention.
REFERENCE_Q0 = (0.0, 1.09, -0.05 * math.pi, 0.07 * math.pi, -0.05 * math.pi, 0.07 * math.pi)


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level writes to stdout (file descriptor 1) for the duration."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def urdf_path() -> str:
    """Path of ``taga_biped.urdf``: the repository's ``urdf/`` folder (source or editable
    install), else the copy a wheel installs as package data ``cpgrl.urdf``."""
    here = Path(__file__).resolve().parents[2] / "urdf" / "taga_biped.urdf"
    if here.is_file():
        return str(here)
    return str(resources.files("cpgrl.urdf") / "taga_biped.urdf")


@dataclass
class PhysicsConfig:
    """Physical constants and numerical set-up (spec section 2; defaults are the spec's).

    Args:
        dt: physics step in seconds. 1 ms by measurement (see ``docs/physics.md``).
        knee: ``"limit"`` (hard joint limit, no hyper-extension, plus ``b2`` viscosity)
            or ``"torque"`` (the explicit visco-elastic stop torque of the transcription).
        ground_force: ``"joint"`` maps each foot force onto the joints through the leg's
            Jacobian (exactly a force at the foot point, one API call); ``"external"``
            applies it with ``applyExternalForce`` at the foot point.
        kg, bg: ground stiffness (N/m) and damping (N s/m).
        b1: hip viscosity (N m s/rad per rad); b2: knee viscosity (N m s/rad).
        bk, kk: knee-stop damping and stiffness (``knee="torque"`` only).
        solver_iterations: PyBullet constraint-solver iterations (joint limits).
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
    gravity: float = GRAVITY

    def __post_init__(self):
        check_float("env.physics.dt", self.dt, 0.0, 0.05, lo_open=True)
        check_choice("env.physics.knee", self.knee, ("limit", "torque"))
        check_choice("env.physics.ground_force", self.ground_force, ("joint", "external"))
        for name in ("kg", "bg", "b1", "b2", "bk", "kk"):
            check_float(f"env.physics.{name}", getattr(self, name), 0.0)
        check_int("env.physics.solver_iterations", self.solver_iterations, 1)
        check_float("env.physics.gravity", self.gravity)


class BipedPhysics:
    """One PyBullet client simulating the biped; the only place cpgrl calls pybullet.

    Usage per physics step: ``obs = phys.observe()`` (kinematics, ground forces and
    contacts of the current state, cached until the next step), then
    ``phys.step(torques)``. The per-step arithmetic is compiled
    (:mod:`cpgrl.envs.kernels`); a step costs three PyBullet calls and one kernel call.

    Args:
        config: the :class:`PhysicsConfig`.
        out: optional float64 array of shape ``(22,)`` that receives the measurement
            vector (a batched env passes a row of its own matrix, so nothing is copied).
    """

    def __init__(self, config: PhysicsConfig | None = None, out: np.ndarray | None = None):
        self.config = config or PhysicsConfig()
        c = self.config
        with _quiet_stdout():  # pybullet prints "argv[0]=" on every connect
            self._p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        _LIVE.add(self)
        p = self._p
        p.setGravity(0, 0, -c.gravity)
        p.setPhysicsEngineParameter(
            fixedTimeStep=c.dt, numSubSteps=0, numSolverIterations=c.solver_iterations
        )
        self.body = p.loadURDF(
            urdf_path(), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE
        )
        names = {
            p.getJointInfo(self.body, j)[1].decode(): j for j in range(p.getNumJoints(self.body))
        }
        missing = [n for n in JOINT_NAMES if n not in names]
        if missing:
            raise RuntimeError(f"URDF {urdf_path()} lacks joints {missing}")
        self.joints = [names[n] for n in JOINT_NAMES]
        for link in [-1, *range(p.getNumJoints(self.body))]:
            # PyBullet's default link damping (0.04) costs 3 % of walking speed (spec s. 7).
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0)
        if c.knee == "torque":
            for j in (self.joints[3], self.joints[5]):
                p.changeDynamics(self.body, j, jointLowerLimit=-3.0, jointUpperLimit=3.0)
        # Every joint starts with a velocity motor: switch them off.
        p.setJointMotorControlArray(
            self.body, self.joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * 6
        )
        # Hot-path calls, bound once (BulletClient builds a partial on every access).
        self._get_states = p.getJointStates
        self._set_motors = p.setJointMotorControlArray
        self._step = p.stepSimulation
        self._ext_force = p.applyExternalForce
        self._params = np.zeros(kernels.N_PARAMS)
        self._params[[kernels.P_KG, kernels.P_BG, kernels.P_B1, kernels.P_B2]] = (
            c.kg, c.bg, c.b1, c.b2)  # fmt: skip
        self._params[[kernels.P_BK, kernels.P_KK]] = (c.bk, c.kk)
        self._params[kernels.P_KNEE_TORQUE] = float(c.knee == "torque")
        self._params[kernels.P_GROUND_JOINT] = float(c.ground_force == "joint")
        self._params[[kernels.P_L1, kernels.P_L2]] = (THIGH_LENGTH, SHANK_LENGTH)
        self._anchor = np.full(2, math.nan)
        self._obs = np.zeros(OBS_SIZE) if out is None else out
        if self._obs.shape != (OBS_SIZE,) or self._obs.dtype != np.float64:
            raise ValueError(f"out must be a float64 array of shape ({OBS_SIZE},)")
        self.applied = np.zeros(6)  # model torques of the last step (ankles gated)
        self._scratch = np.zeros(6)
        self._gate = True
        self._params[kernels.P_GATE_ANKLE] = 1.0
        self.set_blowup_limits()
        self._external = c.ground_force == "external"
        self._dt = c.dt
        self._fresh = False  # does self._obs describe the current state?
        self.time = 0.0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, q=REFERENCE_Q0, dq=(0.0,) * 6) -> np.ndarray:
        """Put the body in state ``(q, dq)`` (theta convention); clear the ground anchors."""
        q = [float(v) for v in q]
        dq = [float(v) for v in dq]
        if len(q) != 6 or len(dq) != 6:
            raise ValueError(f"q and dq need 6 entries each, got {len(q)} and {len(dq)}")
        joint_q = (q[0], q[1], q[2], q[4] - q[2], q[3], q[5] - q[3])
        joint_dq = (dq[0], dq[1], dq[2], dq[4] - dq[2], dq[3], dq[5] - dq[3])
        for j, qj, dqj in zip(self.joints, joint_q, joint_dq):
            self._p.resetJointState(self.body, j, qj, dqj)
        self._anchor[:] = math.nan
        self.applied[:] = 0.0
        self._fresh = False
        self.time = 0.0
        return self.observe()

    def _kernel(self, tr, hip_force: float, applied: np.ndarray) -> tuple:
        """Read the joint states and run :func:`kernels.body_substep` on them."""
        (x, dx, _, _), (z, dz, _, _), (a, da, _, _), (b, db, _, _), (e, de, _, _), (
            f, df, _, _) = self._get_states(self.body, self.joints)  # fmt: skip
        return kernels.body_substep(
            x, dx, z, dz, a, da, b, db, e, de, f, df, tr, hip_force, self._anchor,
            self._obs, applied, self._params,
        )  # fmt: skip

    def set_blowup_limits(self, v_limit: float = math.inf, z_limit: float = math.inf) -> None:
        """A velocity of magnitude ``v_limit`` (m/s or rad/s) or a hip above ``z_limit`` (m)
        counts as a simulator blow-up, as a non-finite state always does."""
        self._params[kernels.P_V_LIMIT] = v_limit
        self._params[kernels.P_Z_LIMIT] = z_limit

    def refresh(self) -> bool:
        """Recompute the measurement vector of the current state (kinematics, ground
        forces and contacts; the anchors are set where a foot first went below ground).

        Returns False, leaving the last measurement in place, when the state is a
        blow-up (see :meth:`set_blowup_limits`).
        """
        ok = self._kernel(_NO_TORQUE, 0.0, self._scratch)[0]
        self._fresh = ok
        return ok

    def observe(self) -> np.ndarray:
        """Measurement vector of the current state (layout ``OBS_FIELDS``); NaN where the
        state is a blow-up. Cached until the next :meth:`step`, so calling it twice is
        free and anchors are set once."""
        if not self._fresh and not self.refresh():
            self._obs[:] = math.nan
        return self._obs

    # ------------------------------------------------------------------ dynamics
    def step(self, torques, gate_ankle: bool = True, hip_force: float = 0.0) -> bool:
        """Advance one physics step with the six model torques ``(Tr1, ..., Tr6)``.

        Args:
            torques: right hip, left hip, right knee, left knee, right ankle, left ankle
                (N m, spec section 2 table; positive increases the angle it acts on).
            gate_ankle: multiply the ankle torques by the contact flags (the model: the
                ankle acts only in stance). Pass ``False`` to apply them as given.
            hip_force: an external horizontal force on the hip (N, + forward), e.g. a push.

        Returns:
            True; False, with no step taken, when the current state is a blow-up (see
            :meth:`set_blowup_limits`).
        """
        if type(torques) is not np.ndarray or torques.dtype != np.float64:
            torques = np.asarray(torques, dtype=np.float64)
        if gate_ankle != self._gate:
            self._gate = bool(gate_ankle)
            self._params[kernels.P_GATE_ANKLE] = float(self._gate)
        ok, *forces = self._kernel(torques, hip_force, self.applied)
        if not ok:
            self._fresh = False
            return False
        self._set_motors(self.body, self.joints, pybullet.TORQUE_CONTROL, forces=forces)
        if self._external:
            o = self._obs
            for leg, link in ((0, self.joints[3]), (1, self.joints[5])):
                gx, gz = o[16 + 2 * leg], o[17 + 2 * leg]
                if gx != 0.0 or gz != 0.0:
                    self._ext_force(
                        self.body,
                        link,
                        (gx, 0.0, gz),
                        (o[12 + 2 * leg], 0.0, o[13 + 2 * leg]),
                        pybullet.WORLD_FRAME,
                    )
        self._step()
        self._fresh = False
        self.time += self._dt
        return True

    # ------------------------------------------------------------------ accessors
    def hip_position(self) -> np.ndarray:
        """(x, z) of the hip in m."""
        return self.observe()[0:2].copy()

    def joint_angles(self) -> np.ndarray:
        """(theta_thigh_r, theta_thigh_l, theta_shank_r, theta_shank_l) from vertical, rad."""
        return self.observe()[2:6].copy()

    def foot_positions(self) -> np.ndarray:
        """(x_r, z_r, x_l, z_l) of the point feet in m."""
        return self.observe()[FOOT].copy()

    def foot_contacts(self) -> np.ndarray:
        """Contact flags (c_r, c_l): 1.0 where the ground pushes up on the foot."""
        return self.observe()[CONTACT].copy()

    def ground_forces(self) -> np.ndarray:
        """(Fx_r, Fz_r, Fx_l, Fz_l) in N."""
        return self.observe()[GRF].copy()

    def render(self, width: int = 320, height: int = 240, distance: float = 3.0) -> np.ndarray:
        """An RGB image (H, W, 3) from PyBullet's software renderer, camera tracking the hip."""
        p = self._p
        if not hasattr(self, "_ground_visual"):
            shape = p.createVisualShape(
                pybullet.GEOM_BOX, halfExtents=[200, 1, 0.005], rgbaColor=[0.55, 0.7, 0.55, 1]
            )
            self._ground_visual = p.createMultiBody(
                baseMass=0, baseVisualShapeIndex=shape, basePosition=[150, 0, -0.005]
            )
        x = float(self.observe()[0])
        view = p.computeViewMatrix([x, -distance, 0.7], [x, 0, 0.7], [0, 0, 1])
        proj = p.computeProjectionMatrixFOV(50, width / height, 0.1, 20)
        img = p.getCameraImage(width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER)[2]
        return np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3]

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if getattr(self, "_p", None) is not None:
            try:
                self._p.disconnect()
                self._p._client = -1  # BulletClient.__del__ would disconnect it again
            except Exception:  # pybullet.error, or a module already torn down at exit
                pass
            self._p = None

    def __del__(self):
        self.close()
