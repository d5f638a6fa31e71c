"""The PyBullet backend of the physics seam: one PyBullet client per sub-env.

:class:`BipedClient` owns one PyBullet client (``bullet_client.BulletClient`` in
``DIRECT`` mode) and is the only place cpgrl calls pybullet. It applies the model's
forces that PyBullet does not provide itself (model spec ``docs/spec/taga_biped.md`` section 2):

* the ground: an anchored spring-damper at each point foot, acting only below the
  terrain's height (z = 0 on flat ground, the spec's model to the bit);
* the hip viscosity ``-b1 |theta_thigh| dtheta_thigh``;
* the knee: the near-rigid stop as a hard joint limit (``knee="limit"``, the spec's advice
  for an engine with joint limits) plus the ``b2`` viscosity, or the explicit stop torque
  of the transcription (``knee="torque"``, needs a physics step of about 0.2 ms);
* the six CPG torques ``(Tr1 .. Tr6)`` with the ankle acting on the stance shank only.

:class:`BulletPhysics` is the batched protocol of :mod:`cpgrl.envs.physics.base` over N
clients (stepped one after the other: PyBullet holds the GIL, ``docs/speed.md``). The
per-step arithmetic is compiled (:func:`body_substep`); a physics step costs three
PyBullet calls (read the joint states, set the joint torques, ``stepSimulation``) and one
kernel call. PyBullet's joints are ``q_hip = theta_thigh`` and
``q_knee = theta_shank - theta_thigh`` (knee flexion >= 0).

On terrain the ground's horizontal and vertical springs keep the spec's form, with the
vertical one measured from the terrain's height under the foot:
``Fz = -kg (z_foot - h(x_foot)) + bg max(0, -dz_foot)`` while ``z_foot < h(x_foot)``.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import os
import sys
import weakref
from importlib import resources
from pathlib import Path

import numpy as np
import pybullet
from numba import njit
from pybullet_utils import bullet_client

from cpgrl.envs import body
from cpgrl.envs.physics.base import PhysicsBase, PhysicsConfig, PushSchedule
from cpgrl.envs.physics.model import (
    P_V_LIMIT,
    P_Z_LIMIT,
    make_params,
    model_forces,
)
from cpgrl.envs.terrain import Terrain

log = logging.getLogger(__name__)

_NO_TORQUE = np.zeros(6)
HIP_LINK = 1  # the URDF's hip link (child of the hip_z joint): the point mass
# Live clients, disconnected at interpreter exit before the modules are torn down
# (pybullet_utils' BulletClient.__del__ fails once ``os`` is gone).
_LIVE: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    for client in list(_LIVE):
        client.close()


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
    here = Path(__file__).resolve().parents[3] / "urdf" / "taga_biped.urdf"
    if here.is_file():
        return str(here)
    return str(resources.files("cpgrl.urdf") / "taga_biped.urdf")


@njit(cache=True)
def body_substep(x, dx, z, dz, qh_r, dqh_r, qk_r, dqk_r, qh_l, dqh_l, qk_l, dqk_l,
                 tr, hip_force, anchor, obs, applied, params, ground_xs, ground_hs):  # fmt: skip
    """:func:`~cpgrl.envs.physics.model.model_forces` on PyBullet's joint states, mapped
    onto its joints.

    Args:
        x .. dqk_l: PyBullet's joint positions and velocities (hip_x, hip_z, hip_r,
            knee_r, hip_l, knee_l; ``q_knee = theta_shank - theta_thigh``).
        tr .. ground_hs: as for ``model_forces``.

    Returns:
        ``(valid, f_hip_x, f_hip_z, tau_hip_r, tau_knee_r, tau_hip_l, tau_knee_l)``: the
        joint forces for ``TORQUE_CONTROL`` (the hip joint takes ``Q_thigh + Q_shank``,
        the knee ``Q_shank``); when not valid, zeros.
    """
    q = np.array((x, z, qh_r, qh_l, qh_r + qk_r, qh_l + qk_l))
    dq = np.array((dx, dz, dqh_r, dqh_l, dqh_r + dqk_r, dqh_l + dqk_l))
    f = np.empty(6)
    trig = np.empty(8)
    if not model_forces(q, dq, tr, hip_force, anchor, obs, applied, params, ground_xs,
                        ground_hs, f, trig):  # fmt: skip
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return True, f[0], f[1], f[2] + f[4], f[4], f[3] + f[5], f[5]


class BipedClient:
    """One PyBullet client simulating the biped.

    Usage per physics step: :meth:`step` with the model torques; :meth:`refresh` after
    the last step of an interval measures the state reached. The measurement vector
    (layout :data:`cpgrl.envs.body.MEASUREMENTS`) is written into ``out``, and the
    model torques of the last step into ``applied``.

    Args:
        config: the :class:`PhysicsConfig`; terrain: the ground (flat by default).
        out: optional float64 array ``(22,)`` for the measurements (a batch passes a row
            of its own matrix, so nothing is copied); applied: the same for ``(6,)``.
        gate_ankle: multiply the ankle torques by the contact flags (the model: the ankle
            acts only in stance); ``False`` applies them as given (the open-loop replay).
    """

    def __init__(self, config: PhysicsConfig | None = None, terrain: Terrain | None = None,
                 out: np.ndarray | None = None, applied: np.ndarray | None = None,
                 gate_ankle: bool = True):  # fmt: skip
        self.config = config or PhysicsConfig()
        self.terrain = terrain or Terrain()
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
        missing = [n for n in body.JOINT_NAMES if n not in names]
        if missing:
            raise RuntimeError(f"URDF {urdf_path()} lacks joints {missing}")
        self.joints = [names[n] for n in body.JOINT_NAMES]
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
        self._params = make_params(c, gate_ankle)
        self._xs, self._hs = self.terrain.xs, self.terrain.hs
        self._anchor = np.full(2, math.nan)
        self._obs = np.zeros(body.N_MEASUREMENTS) if out is None else out
        if self._obs.shape != (body.N_MEASUREMENTS,) or self._obs.dtype != np.float64:
            raise ValueError(f"out must be a float64 array of shape ({body.N_MEASUREMENTS},)")
        self.applied = np.zeros(6) if applied is None else applied  # ankles gated
        self._scratch = np.zeros(6)
        self.set_blowup_limits()
        self._external = c.ground_force == "external"
        self._dt = c.dt
        self.time = 0.0
        self.reset()

    def reset(self, q=body.REFERENCE_Q0, dq=(0.0,) * 6) -> np.ndarray:
        """Put the body in state ``(q, dq)`` (theta convention); clear the ground anchors.
        Returns the measurements, NaN where the state is a blow-up."""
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
        self.time = 0.0
        if not self.refresh():
            self._obs[:] = math.nan
        return self._obs

    @property
    def measurements(self) -> np.ndarray:
        """The measurement vector ``(22,)`` of the last reset, step's refresh (a view)."""
        return self._obs

    def _kernel(self, tr, hip_force: float, applied: np.ndarray) -> tuple:
        """Read the joint states and run :func:`body_substep` on them."""
        (x, dx, _, _), (z, dz, _, _), (a, da, _, _), (b, db, _, _), (e, de, _, _), (
            f, df, _, _) = self._get_states(self.body, self.joints)  # fmt: skip
        return body_substep(
            x, dx, z, dz, a, da, b, db, e, de, f, df, tr, hip_force, self._anchor,
            self._obs, applied, self._params, self._xs, self._hs,
        )  # fmt: skip

    def set_blowup_limits(self, v_limit: float = math.inf, z_limit: float = math.inf) -> None:
        """A velocity of magnitude ``v_limit`` (m/s or rad/s) or a hip above ``z_limit`` (m)
        counts as a simulator blow-up, as a non-finite state always does."""
        self._params[P_V_LIMIT] = v_limit
        self._params[P_Z_LIMIT] = z_limit

    def set_hip_mass(self, mass: float) -> None:
        """The hip's point mass (kg): a load carried on the hip."""
        self._p.changeDynamics(self.body, HIP_LINK, mass=float(mass))

    def refresh(self) -> bool:
        """Measure the current state (kinematics, ground forces and contacts; the anchors
        are set where a foot first went below ground). Returns False, leaving the last
        measurement in place, when the state is a blow-up."""
        return self._kernel(_NO_TORQUE, 0.0, self._scratch)[0]

    def step(self, torques: np.ndarray, hip_force: float = 0.0) -> bool:
        """Advance one physics step with the six model torques ``(Tr1, ..., Tr6)`` (N m,
        spec section 2 table; positive increases the angle it acts on) and an external
        horizontal force on the hip (N, + forward). Returns False, with no step taken,
        when the current state is a blow-up (or a torque or the force is not finite)."""
        if type(torques) is not np.ndarray or torques.dtype != np.float64:
            torques = np.asarray(torques, dtype=np.float64)
        ok, *forces = self._kernel(torques, hip_force, self.applied)
        if not ok:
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
        self.time += self._dt
        return True

    def render(self, width: int = 320, height: int = 240, distance: float = 3.0) -> np.ndarray:
        """An RGB image (H, W, 3) from PyBullet's software renderer, camera tracking the hip."""
        p = self._p
        if not hasattr(self, "_ground_visual"):
            self._ground_visual = self._draw_ground()
        x = float(self._obs[0])
        view = p.computeViewMatrix([x, -distance, 0.7], [x, 0, 0.7], [0, 0, 1])
        proj = p.computeProjectionMatrixFOV(50, width / height, 0.1, 20)
        img = p.getCameraImage(width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER)[2]
        return np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3]

    def _draw_ground(self) -> list:
        """Visual boxes along the terrain's profile (flat: one long slab at z = 0)."""
        p = self._p
        color = [0.55, 0.7, 0.55, 1]
        if self.terrain.flat:
            shape = p.createVisualShape(
                pybullet.GEOM_BOX, halfExtents=[200, 1, 0.005], rgbaColor=color
            )
            return [p.createMultiBody(baseMass=0, baseVisualShapeIndex=shape,
                                      basePosition=[150, 0, -0.005])]  # fmt: skip
        xs, hs = self.terrain.profile(-50.0, float(self.terrain.xs[-1]) + 50.0, n=600)
        made = []
        for x0, x1, h0, h1 in zip(xs[:-1], xs[1:], hs[:-1], hs[1:]):
            if x1 - x0 < 1e-9:
                continue
            length = math.hypot(x1 - x0, h1 - h0)
            pitch = -math.atan2(h1 - h0, x1 - x0)
            shape = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=[length / 2, 1, 0.005],
                                        rgbaColor=color)  # fmt: skip
            orn = p.getQuaternionFromEuler([0, pitch, 0])
            made.append(p.createMultiBody(baseMass=0, baseVisualShapeIndex=shape,
                                          basePosition=[(x0 + x1) / 2, 0, (h0 + h1) / 2 - 0.005],
                                          baseOrientation=orn))  # fmt: skip
        return made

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


class BulletPhysics(PhysicsBase):
    """The seam's protocol over ``n`` PyBullet clients (:mod:`cpgrl.envs.physics.base`).

    Args:
        n: sub-envs; config: :class:`PhysicsConfig`; terrain: the ground;
        gate_ankle: ankles act only in stance (the model); False for the open-loop replay.
    """

    name = "bullet"

    def __init__(self, n: int, config: PhysicsConfig | None = None,
                 terrain: Terrain | None = None, gate_ankle: bool = True):  # fmt: skip
        self.config = config or PhysicsConfig()
        self.terrain = terrain or Terrain()
        self.n, self.dt = int(n), self.config.dt
        self.measurements = np.zeros((self.n, body.N_MEASUREMENTS))
        self.applied = np.zeros((self.n, 6))
        self.clients = [
            BipedClient(self.config, self.terrain, out=m, applied=a, gate_ankle=gate_ankle)
            for m, a in zip(self.measurements, self.applied)
        ]  # each writes straight into its rows of the batch's matrices

    @property
    def time(self) -> np.ndarray:
        return np.array([c.time for c in self.clients])

    def set_blowup_limits(self, v_limit: float = math.inf, z_limit: float = math.inf) -> None:
        for c in self.clients:
            c.set_blowup_limits(v_limit, z_limit)

    def set_hip_mass(self, idx, mass) -> None:
        for i, m in zip(np.atleast_1d(idx), np.broadcast_to(mass, np.shape(np.atleast_1d(idx)))):
            self.clients[int(i)].set_hip_mass(float(m))

    def reset(self, idx, q, dq) -> np.ndarray:
        idx = np.atleast_1d(idx)
        q, dq = np.asarray(q, dtype=np.float64), np.asarray(dq, dtype=np.float64)
        valid = np.empty(len(idx), dtype=bool)
        for j, i in enumerate(idx):
            valid[j] = bool(np.isfinite(self.clients[int(i)].reset(q[j], dq[j])).all())
        return valid

    def advance(self, torques: np.ndarray, active: np.ndarray,
                push: PushSchedule | None = None) -> np.ndarray:  # fmt: skip
        valid = np.ones(self.n, dtype=bool)
        live = [(i, self.clients[i]) for i in np.flatnonzero(active)]
        # a push window overlapping this interval: tested per physics step, else not
        pushing = push is not None and push.overlaps(self.time, len(torques) * self.dt)
        for tau in torques:
            lost = False
            for i, client in live:
                hf = push.force_at(i, client.time) if pushing else 0.0
                if not client.step(tau[i], hf):
                    valid[i] = False
                    lost = True
            if lost:
                live = [(i, c) for i, c in live if valid[i]]
        for i, client in live:
            if not client.refresh():
                valid[i] = False
        return valid

    def step(self, torques: np.ndarray, hip_force: np.ndarray, active: np.ndarray) -> np.ndarray:
        valid = np.ones(self.n, dtype=bool)
        for i in np.flatnonzero(active):
            client = self.clients[i]
            valid[i] = client.step(torques[i], float(hip_force[i])) and client.refresh()
        return valid

    def render(self, i: int = 0, **kwargs) -> np.ndarray:
        return self.clients[i].render(**kwargs)

    def close(self) -> None:
        for c in self.clients:
            c.close()
