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

import contextlib
import logging
import math
import os
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils import bullet_client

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
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"physics dt must be a positive number of seconds, got {self.dt!r}")
        if self.knee not in ("limit", "torque"):
            raise ValueError(f"knee must be 'limit' or 'torque', got {self.knee!r}")
        if self.ground_force not in ("joint", "external"):
            raise ValueError(
                f"ground_force must be 'joint' or 'external', got {self.ground_force!r}"
            )


class BipedPhysics:
    """One PyBullet client simulating the biped; the only place cpgrl calls pybullet.

    Usage per physics step: ``obs = phys.observe()`` (kinematics, ground forces and
    contacts of the current state, cached until the next step), then
    ``phys.step(torques)``.

    Args:
        config: the :class:`PhysicsConfig`.
    """

    def __init__(self, config: PhysicsConfig | None = None):
        self.config = config or PhysicsConfig()
        c = self.config
        with _quiet_stdout():  # pybullet prints "argv[0]=" on every connect
            self._p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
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
        self._anchor = [math.nan, math.nan]
        self._obs: np.ndarray | None = None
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
        self._anchor = [math.nan, math.nan]
        self._obs = None
        self.time = 0.0
        return self.observe()

    def observe(self) -> np.ndarray:
        """Measurement vector of the current state (layout ``OBS_FIELDS``).

        Computes the foot kinematics and the spec's ground forces and updates the
        anchors (a foot is anchored where it first went below ground). Cached until the
        next :meth:`step`, so calling it twice is free and anchors are set once.
        """
        if self._obs is not None:
            return self._obs
        c = self.config
        js = self._get_states(self.body, self.joints)
        x, z, qh_r, qk_r, qh_l, qk_l = (s[0] for s in js)
        dx, dz, dqh_r, dqk_r, dqh_l, dqk_l = (s[1] for s in js)
        tt = (qh_r, qh_l)
        ts = (qh_r + qk_r, qh_l + qk_l)
        dtt = (dqh_r, dqh_l)
        dts = (dqh_r + dqk_r, dqh_l + dqk_l)
        out = [x, z, tt[0], tt[1], ts[0], ts[1], dx, dz, dtt[0], dtt[1], dts[0], dts[1]]
        feet, grf, contact = [], [], []
        for leg in (0, 1):
            st, ct = math.sin(tt[leg]), math.cos(tt[leg])
            ss, cs = math.sin(ts[leg]), math.cos(ts[leg])
            fx = x - THIGH_LENGTH * st - SHANK_LENGTH * ss
            fz = z - THIGH_LENGTH * ct - SHANK_LENGTH * cs
            dfx = dx - THIGH_LENGTH * ct * dtt[leg] - SHANK_LENGTH * cs * dts[leg]
            dfz = dz + THIGH_LENGTH * st * dtt[leg] + SHANK_LENGTH * ss * dts[leg]
            if fz < 0.0:
                if self._anchor[leg] != self._anchor[leg]:  # nan: first step below ground
                    self._anchor[leg] = fx
                gx = -c.kg * (fx - self._anchor[leg]) - c.bg * dfx
                gz = -c.kg * fz + c.bg * max(0.0, -dfz)
            else:
                self._anchor[leg] = math.nan
                gx = gz = 0.0
            feet += (fx, fz)
            grf += (gx, gz)
            contact.append(1.0 if gz > 0.0 else 0.0)
        self._obs = np.array(out + feet + grf + contact)
        return self._obs

    # ------------------------------------------------------------------ dynamics
    def step(self, torques, gate_ankle: bool = True, hip_force: float = 0.0) -> None:
        """Advance one physics step with the six model torques ``(Tr1, ..., Tr6)``.

        Args:
            torques: right hip, left hip, right knee, left knee, right ankle, left ankle
                (N m, spec section 2 table; positive increases the angle it acts on).
            gate_ankle: multiply the ankle torques by the contact flags (the model: the
                ankle acts only in stance). Pass ``False`` to apply them as given.
            hip_force: an external horizontal force on the hip (N, + forward), e.g. a push.
        """
        c = self.config
        o = self.observe()
        tr = [float(t) for t in torques]
        if gate_ankle:
            tr[4] *= o[20]
            tr[5] *= o[21]
        forces = [float(hip_force), 0.0]
        joint_tau = []
        for leg in (0, 1):
            th_t, th_s = o[2 + leg], o[4 + leg]
            dth_t, dth_s = o[8 + leg], o[10 + leg]
            q_tt = tr[leg] + tr[2 + leg] - c.b1 * abs(th_t) * dth_t
            q_ts = -tr[2 + leg] - tr[4 + leg]
            # Knee: D = th_thigh - th_shank (> 0 hyper-extension); K acts +K on the
            # shank and -K on the thigh.
            d_hyper = th_t - th_s
            dd = dth_t - dth_s
            k = c.b2 * dd
            if c.knee == "torque":
                k += c.bk * max(0.0, d_hyper) * dd + (c.kk if d_hyper > 0.0 else 0.0)
            q_tt -= k
            q_ts += k
            if c.ground_force == "joint":
                gx, gz = o[16 + 2 * leg], o[17 + 2 * leg]
                if gx != 0.0 or gz != 0.0:
                    # Jacobian transpose of the foot point: exactly a force at the foot.
                    forces[0] += gx
                    forces[1] += gz
                    q_tt += THIGH_LENGTH * (-gx * math.cos(th_t) + gz * math.sin(th_t))
                    q_ts += SHANK_LENGTH * (-gx * math.cos(th_s) + gz * math.sin(th_s))
            joint_tau += (q_tt + q_ts, q_ts)  # hip joint, knee joint
        self._set_motors(
            self.body,
            self.joints,
            pybullet.TORQUE_CONTROL,
            forces=[forces[0], forces[1], joint_tau[0], joint_tau[1], joint_tau[2], joint_tau[3]],
        )
        if c.ground_force == "external":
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
        self._obs = None
        self.time += c.dt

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
            except pybullet.error:
                pass
            self._p = None

    def __del__(self):
        self.close()
