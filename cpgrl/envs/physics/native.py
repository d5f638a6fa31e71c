"""The native backend of the physics seam: the spec's planar five-link model in reduced
coordinates, compiled with numba and batched across the CPU's cores.

The state of each sub-env is the spec's generalized coordinates
``q = (hip x, hip z, theta_thigh_r, theta_thigh_l, theta_shank_r, theta_shank_l)``
(theta from vertical) and their rates. One physics step, as PyBullet's (semi-implicit
Euler at the same 1 ms step):

1. the generalized forces of :func:`~cpgrl.envs.physics.model.model_forces` (the one
   force model both backends share: ground, hip and knee viscosity, CPG torques, push);
2. the mass matrix ``M(q)`` and the bias forces ``b(q, dq)`` (centripetal and gravity)
   of the chain, from the masses, lengths and inertias of the URDF (the hip a point
   mass on x and z; the 1 g slider link between the two prismatic joints moves in x);
3. ``v* = dq + dt M^-1 (Q - b)``;
4. (the solve of ``M a = Q - b`` uses the chain's structure: ``solve``) the knee stop
   as a hard limit, like PyBullet's joint limit: each knee's flexion
   ``c = theta_shank - theta_thigh`` may not cross 0 in the step; where ``v*`` would
   take it there, impulses ``M^-1 J^T lambda`` (``lambda >= 0``, the two knees' 2x2
   linear complementarity problem solved exactly) make ``c + dt dc >= 0`` (and push a
   knee already past the limit back out with error reduction ``erp``); with
   ``knee="torque"`` the transcription's stop torque acts instead and there is no limit;
5. ``q' = q + dt v``.

A whole control interval of every sub-env is one compiled call (``advance_serial`` or,
from ``PARALLEL_FROM`` sub-envs on, ``advance_parallel`` over the CPU's cores).
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from cpgrl.envs import body
from cpgrl.envs.physics.base import PhysicsBase, PhysicsConfig, PushSchedule
from cpgrl.envs.physics.model import (
    P_GROUND_JOINT,
    P_V_LIMIT,
    P_Z_LIMIT,
    make_params,
    model_forces,
)
from cpgrl.envs.terrain import Terrain

# Layout of ``inertial`` for the kernel: masses, lengths, inertias, gravity, erp.
I_M1, I_M2, I_L1, I_L2, I_J1, I_J2, I_G, I_SLIDER, I_LIMIT, I_ERP = range(10)
N_INERTIAL = 10
ERP = 0.2  # error reduction of a knee already past its limit (PyBullet's default erp)


def make_inertial(config: PhysicsConfig) -> np.ndarray:
    a = np.zeros(N_INERTIAL)
    a[[I_M1, I_M2, I_L1, I_L2]] = (body.THIGH_MASS, body.SHANK_MASS, body.THIGH_LENGTH,
                                   body.SHANK_LENGTH)  # fmt: skip
    a[[I_J1, I_J2]] = (body.THIGH_INERTIA, body.SHANK_INERTIA)
    a[I_G] = config.gravity
    a[I_SLIDER] = body.SLIDER_MASS
    a[I_LIMIT] = float(config.knee == "limit")
    a[I_ERP] = ERP
    return a


@njit(cache=True)
def dynamics(q, dq, trig, hip_mass, inertial, m, b):
    """The mass matrix ``M(q)`` ``(6, 6)`` into ``m`` and the bias forces ``b(q, dq)``
    (centripetal terms and gravity: ``M ddq + b = Q``) into ``b``; ``trig`` holds sin
    and cos of each leg's thigh and shank angle (as ``model_forces`` writes them)."""
    m1, m2, l1, l2, g = (
        inertial[I_M1],
        inertial[I_M2],
        inertial[I_L1],
        inertial[I_L2],
        inertial[I_G],
    )
    legs = 2.0 * (m1 + m2)
    for i in range(6):
        for j in range(6):
            m[i, j] = 0.0
    m[0, 0] = hip_mass + inertial[I_SLIDER] + legs
    m[1, 1] = hip_mass + legs
    a = (0.5 * m1 + m2) * l1
    e = 0.5 * m2 * l2
    j_t = 0.25 * m1 * l1 * l1 + inertial[I_J1] + m2 * l1 * l1
    j_s = 0.25 * m2 * l2 * l2 + inertial[I_J2]
    b[0] = 0.0
    b[1] = (hip_mass + legs) * g
    for leg in range(2):
        it, is_ = 2 + leg, 4 + leg
        s1, c1, s2, c2 = trig[4 * leg], trig[4 * leg + 1], trig[4 * leg + 2], trig[4 * leg + 3]
        m[0, it] = m[it, 0] = -a * c1
        m[1, it] = m[it, 1] = a * s1
        m[0, is_] = m[is_, 0] = -e * c2
        m[1, is_] = m[is_, 1] = e * s2
        m[it, it] = j_t
        m[is_, is_] = j_s
        m[it, is_] = m[is_, it] = m2 * l1 * 0.5 * l2 * (c1 * c2 + s1 * s2)
        w1, w2 = dq[it], dq[is_]
        # the links' centres' accelerations at zero angular acceleration
        ax_t, az_t = 0.5 * l1 * s1 * w1 * w1, 0.5 * l1 * c1 * w1 * w1
        ax_s = l1 * s1 * w1 * w1 + 0.5 * l2 * s2 * w2 * w2
        az_s = l1 * c1 * w1 * w1 + 0.5 * l2 * c2 * w2 * w2
        b[0] += m1 * ax_t + m2 * ax_s
        b[1] += m1 * az_t + m2 * az_s
        sd = s1 * c2 - c1 * s2  # sin(theta_thigh - theta_shank)
        b[it] = 0.5 * m2 * l1 * l2 * w2 * w2 * sd + (0.5 * m1 + m2) * g * l1 * s1
        b[is_] = -0.5 * m2 * l1 * l2 * w1 * w1 * sd + 0.5 * m2 * g * l2 * s2


@njit(cache=True)
def _trig(q, trig):
    for leg in range(2):
        trig[4 * leg], trig[4 * leg + 1] = math.sin(q[2 + leg]), math.cos(q[2 + leg])
        trig[4 * leg + 2], trig[4 * leg + 3] = math.sin(q[4 + leg]), math.cos(q[4 + leg])


@njit(cache=True)
def solve(m, rhs, out):
    """``out = m^-1 rhs`` for the chain's mass matrix, by its structure: the hip's x-z
    block is diagonal, each leg couples only its thigh and shank, and the legs meet only
    through the hip. Each leg's 2x2 block is eliminated into the hip's (a Schur
    complement), the 2x2 hip system solved, and the legs back-substituted: about 60
    flops, against some 150 and six square roots for a dense Cholesky solve."""
    s00, s01, s11 = m[0, 0], 0.0, m[1, 1]
    r0, r1 = rhs[0], rhs[1]
    for leg in range(2):
        t, sh = 2 + leg, 4 + leg
        jt, js, k = m[t, t], m[sh, sh], m[t, sh]
        inv = 1.0 / (jt * js - k * k)
        pt, qt, ps, qs = m[0, t], m[1, t], m[0, sh], m[1, sh]
        # V = D^-1 P with P = [[pt, qt], [ps, qs]]; u = D^-1 (f_t, f_s)
        v00 = inv * (js * pt - k * ps)
        v01 = inv * (js * qt - k * qs)
        v10 = inv * (jt * ps - k * pt)
        v11 = inv * (jt * qs - k * qt)
        u0 = inv * (js * rhs[t] - k * rhs[sh])
        u1 = inv * (jt * rhs[sh] - k * rhs[t])
        s00 -= pt * v00 + ps * v10
        s01 -= pt * v01 + ps * v11
        s11 -= qt * v01 + qs * v11
        r0 -= pt * u0 + ps * u1
        r1 -= qt * u0 + qs * u1
        out[t], out[sh] = u0, u1  # the legs' accelerations without the hip's, for now
        out[6 + 4 * leg], out[7 + 4 * leg], out[8 + 4 * leg], out[9 + 4 * leg] = v00, v01, v10, v11
    det = s00 * s11 - s01 * s01
    ax = (s11 * r0 - s01 * r1) / det
    az = (s00 * r1 - s01 * r0) / det
    out[0], out[1] = ax, az
    for leg in range(2):
        t, sh = 2 + leg, 4 + leg
        v00, v01, v10, v11 = out[6 + 4 * leg], out[7 + 4 * leg], out[8 + 4 * leg], out[9 + 4 * leg]
        out[t] -= v00 * ax + v01 * az
        out[sh] -= v10 * ax + v11 * az


@njit(cache=True)
def _knee_limits(q, v, dt, erp, m, w0, w1, tmp):
    """Apply the knees' limit impulses to ``v`` (in place): ``c = th_s - th_t >= 0``.

    Knee ``k``'s target is ``J_k v >= -c_k / dt`` (the flexion may reach 0 in this step,
    not cross it) or, for a knee already past its limit, ``>= erp |c_k| / dt``. With
    ``w_k = M^-1 J_k^T``, ``A = J M^-1 J^T`` and ``r = target - J v*``, the impulses solve
    ``A lam >= r, lam >= 0, lam . (A lam - r) = 0``; ``A`` is positive definite, so
    exactly one of the four cases (no knee, one, the other, both) holds."""
    t0 = q[4] - q[2]
    t1 = q[5] - q[3]
    r0 = (-t0 / dt if t0 >= 0.0 else -erp * t0 / dt) - (v[4] - v[2])
    r1 = (-t1 / dt if t1 >= 0.0 else -erp * t1 / dt) - (v[5] - v[3])
    if r0 <= 0.0 and r1 <= 0.0:
        return
    for k in range(6):
        tmp[k] = 0.0
    tmp[4], tmp[2] = 1.0, -1.0
    solve(m, tmp, w0)
    tmp[4], tmp[2] = 0.0, 0.0
    tmp[5], tmp[3] = 1.0, -1.0
    solve(m, tmp, w1)
    a00 = w0[4] - w0[2]
    a01 = w1[4] - w1[2]
    a11 = w1[5] - w1[3]
    lam0 = lam1 = 0.0
    if r0 > 0.0 and a01 * (r0 / a00) - r1 >= 0.0:  # the first knee alone
        lam0 = r0 / a00
    elif r1 > 0.0 and a01 * (r1 / a11) - r0 >= 0.0:  # the second alone
        lam1 = r1 / a11
    else:  # both
        det = a00 * a11 - a01 * a01
        lam0 = max((r0 * a11 - r1 * a01) / det, 0.0)
        lam1 = max((r1 * a00 - r0 * a01) / det, 0.0)
    for k in range(6):
        v[k] += lam0 * w0[k] + lam1 * w1[k]


@njit(cache=True)
def _step(q, dq, tr, hf, anchor, obs, applied, hip_mass, params, inertial, xs, hs, dt,
          f, m, b, acc, w0, w1, tmp, trig):  # fmt: skip
    """One physics step of one sub-env in place; False (nothing changed) on a blow-up.
    ``acc``, ``w0``, ``w1``: scratch of 14 (the solver keeps its eliminations there)."""
    if not model_forces(q, dq, tr, hf, anchor, obs, applied, params, xs, hs, f, trig):
        return False
    dynamics(q, dq, trig, hip_mass, inertial, m, b)
    for k in range(6):
        tmp[k] = f[k] - b[k]
    solve(m, tmp, acc)
    for k in range(6):
        dq[k] += dt * acc[k]
    if inertial[I_LIMIT] != 0.0:
        _knee_limits(q, dq, dt, inertial[I_ERP], m, w0, w1, tmp)
    for k in range(6):
        q[k] += dt * dq[k]
    return True


def _advance(q, dq, anchor, meas, applied, hip_mass, time, active, valid, torques,
             push_start, push_duration, push_force, pushing, params, inertial, xs, hs, dt):  # fmt: skip
    """``len(torques)`` physics steps of every active sub-env, then its measurements.

    Shapes: ``q, dq`` (n, 6); ``anchor`` (n, 2); ``meas`` (n, 22); ``applied`` (n, 6);
    ``hip_mass``, ``time`` (n,); ``active``, ``valid`` (n,) bool (``valid`` written);
    ``torques`` (k, n, 6); ``push_*`` (n, P) (``pushing``: test them per step).

    Each sub-env works on its own copies of its rows (a row view inside the loop would
    touch the whole array's reference count at every step, from every thread).
    """
    n = q.shape[0]
    n_steps = torques.shape[0]
    for i in prange(n):
        valid[i] = True
        if not active[i]:
            continue
        qi, dqi, tr = np.empty(6), np.empty(6), np.empty(6)
        ai, obs, app = np.empty(2), np.empty(meas.shape[1]), np.empty(6)
        for c in range(6):
            qi[c], dqi[c], app[c] = q[i, c], dq[i, c], applied[i, c]
        ai[0], ai[1] = anchor[i, 0], anchor[i, 1]
        for c in range(meas.shape[1]):
            obs[c] = meas[i, c]
        f, b, tmp = np.empty(6), np.empty(6), np.empty(6)
        acc, w0, w1 = np.empty(14), np.empty(14), np.empty(14)  # the solver's scratch too
        m, trig = np.empty((6, 6)), np.empty(8)
        t = time[i]
        ok = True
        for k in range(n_steps):
            hf = 0.0
            if pushing:
                for j in range(push_start.shape[1]):
                    if 0.0 <= t - push_start[i, j] < push_duration[i, j] - 1e-12:
                        hf += push_force[i, j]
            for c in range(6):
                tr[c] = torques[k, i, c]
            if not _step(qi, dqi, tr, hf, ai, obs, app, hip_mass[i], params, inertial, xs, hs,
                         dt, f, m, b, acc, w0, w1, tmp, trig):  # fmt: skip
                ok = False
                break
            t += dt
        if ok:  # measure the state reached (as PyBullet's refresh)
            for c in range(6):
                tr[c] = 0.0
            ok = model_forces(qi, dqi, tr, 0.0, ai, obs, tmp, params, xs, hs, f, trig)
        for c in range(6):
            q[i, c], dq[i, c], applied[i, c] = qi[c], dqi[c], app[c]
        anchor[i, 0], anchor[i, 1] = ai[0], ai[1]
        for c in range(meas.shape[1]):
            meas[i, c] = obs[c]
        time[i] = t
        valid[i] = ok


def _renamed(fn, name: str):
    """``fn`` under another name: numba's disk cache keys on the function's name, so the
    serial and the parallel compilation of one source need two names."""
    code = fn.__code__.replace(co_name=name, co_qualname=name)
    return types.FunctionType(code, fn.__globals__, name, fn.__defaults__, fn.__closure__)


# one source, compiled twice: threads pay off from a few sub-envs on (docs/speed.md)
advance_serial = njit(cache=True)(_renamed(_advance, "_advance_serial"))
advance_parallel = njit(cache=True, parallel=True)(_renamed(_advance, "_advance_parallel"))
PARALLEL_FROM = 4
_threads = {"parallel": True}


def use_threads(n: int) -> None:
    """``n`` threads for the parallel kernel; ``n = 1``: the serial kernel at every batch
    size, so numba's OpenMP pool never starts. Its threads spin after each parallel call,
    and beside another busy process on two cores that made every later torch op of the
    process 200x slower (a 1024 x 6 ``tanh``: 5.8 ms against 0.026 ms; PPO-torque trained
    at 410 frames/s against 5,014 alone)."""
    _threads["parallel"] = n > 1
    if n > 1:
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


@njit(cache=True)
def measure(q, dq, anchor, meas, params, xs, hs):
    """The measurements of the current states (at a reset); returns valid (n,)."""
    n = q.shape[0]
    valid = np.empty(n, dtype=np.bool_)
    f = np.empty(6)
    scratch = np.empty(6)
    zero = np.zeros(6)
    trig = np.empty(8)
    for i in range(n):
        valid[i] = model_forces(q[i], dq[i], zero, 0.0, anchor[i], meas[i], scratch, params,
                                xs, hs, f, trig)  # fmt: skip
    return valid


class NativePhysics(PhysicsBase):
    """The seam's protocol (:mod:`cpgrl.envs.physics.base`) over ``n`` sub-envs of the
    compiled model (see the module docstring).

    Args:
        n: sub-envs; config: :class:`PhysicsConfig` (``ground_force`` and
            ``solver_iterations`` are PyBullet's and have no meaning here); terrain;
        gate_ankle: ankles act only in stance (the model); False for the open-loop replay.
    """

    name = "native"

    def __init__(self, n: int, config: PhysicsConfig | None = None,
                 terrain: Terrain | None = None, gate_ankle: bool = True):  # fmt: skip
        self.config = config or PhysicsConfig()
        self.terrain = terrain or Terrain()
        self.n, self.dt = int(n), self.config.dt
        self._params = make_params(self.config, gate_ankle)
        self._params[P_GROUND_JOINT] = 1.0  # the ground's forces are generalized forces here
        self._inertial = make_inertial(self.config)
        self._q = np.tile(np.array(body.REFERENCE_Q0), (self.n, 1))  # the state
        self._dq = np.zeros((self.n, 6))
        self._anchor = np.full((self.n, 2), math.nan)
        self.measurements = np.zeros((self.n, body.N_MEASUREMENTS))
        self.applied = np.zeros((self.n, 6))
        self.time = np.zeros(self.n)
        self.hip_mass = np.full(self.n, body.HIP_MASS)
        self._valid = np.ones(self.n, dtype=bool)
        self._no_push = (np.zeros((self.n, 1)), np.ones((self.n, 1)), np.zeros((self.n, 1)))
        self.reset(np.arange(self.n), self._q.copy(), self._dq.copy())

    def set_blowup_limits(self, v_limit: float = math.inf, z_limit: float = math.inf) -> None:
        self._params[P_V_LIMIT] = v_limit
        self._params[P_Z_LIMIT] = z_limit

    def set_hip_mass(self, idx, mass) -> None:
        self.hip_mass[np.atleast_1d(idx)] = mass

    def reset(self, idx, q, dq) -> np.ndarray:
        idx = np.atleast_1d(idx)
        self._q[idx] = np.asarray(q, dtype=np.float64).reshape(len(idx), 6)
        self._dq[idx] = np.asarray(dq, dtype=np.float64).reshape(len(idx), 6)
        self._anchor[idx] = math.nan
        self.applied[idx] = 0.0
        self.time[idx] = 0.0
        meas = self.measurements[idx].copy()
        anchor = self._anchor[idx].copy()
        valid = measure(self._q[idx], self._dq[idx], anchor, meas, self._params,
                        self.terrain.xs, self.terrain.hs)  # fmt: skip
        meas[~valid] = math.nan
        self.measurements[idx] = meas
        self._anchor[idx] = anchor
        return valid

    def advance(self, torques: np.ndarray, active: np.ndarray,
                push: PushSchedule | None = None) -> np.ndarray:  # fmt: skip
        torques = np.ascontiguousarray(torques, dtype=np.float64)
        pushing = push is not None and push.overlaps(self.time, len(torques) * self.dt)
        start, duration, force = ((push.start, push.duration, push.force) if push is not None
                                  else self._no_push)  # fmt: skip
        parallel = _threads["parallel"] and self.n >= PARALLEL_FROM
        kernel = advance_parallel if parallel else advance_serial
        kernel(self._q, self._dq, self._anchor, self.measurements, self.applied,
                       self.hip_mass, self.time, np.asarray(active, dtype=np.bool_),
                       self._valid, torques, start, duration, force, pushing, self._params,
                       self._inertial, self.terrain.xs, self.terrain.hs, self.dt)  # fmt: skip
        return self._valid.copy()

    def render(self, i: int = 0, width: int = 320, height: int = 240, distance: float = 3.0):
        from cpgrl.viz.raster import draw_biped

        return draw_biped(self.measurements[i], self.terrain, width, height, distance)

    def close(self) -> None:
        pass


def dynamics_of(q, dq, hip_mass: float = body.HIP_MASS, config: PhysicsConfig | None = None):
    """``(M(q), b(q, dq))`` for one state (for tests and comparisons)."""
    q = np.asarray(q, dtype=np.float64)
    trig = np.empty(8)
    _trig(q, trig)
    m, b = np.empty((6, 6)), np.empty(6)
    dynamics(q, np.asarray(dq, dtype=np.float64), trig, hip_mass,
             make_inertial(config or PhysicsConfig()), m, b)  # fmt: skip
    return m, b


__all__ = ["NativePhysics", "dynamics_of"]
