"""Compiled inner loops of the simulation (numba), one implementation of each formula.

Everything per physics step that is not a PyBullet call lives here, compiled once with
``numba.njit(cache=True)``, so that a physics step costs the three unavoidable PyBullet
calls (read the joint states, set the joint torques, ``stepSimulation``) plus one call
into this module:

* :func:`body_substep`: the biped's measurement vector from the joint states (foot
  kinematics, the spec's anchored ground spring-dampers, contact flags; layout
  ``biped_physics.OBS_FIELDS``), the blow-up check, and the joint forces of the model's
  torques (hip viscosity, knee viscosity and optional stop torque, the ground forces
  mapped through each leg's Jacobian, ankle torques gated by contact);
* :func:`cpg_interval`: the basic CPG integrated over a whole control interval with the
  action held (the CPG does not see the body inside an interval), writing the model
  torques ``y @ TORQUE_MATRIX`` before each physics step.

The arithmetic is written in the same order as the plain-Python formulas it replaced
(``docs/speed.md``), so trajectories are unchanged to the last bit where the platform's
``sin``/``cos`` agree.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Layout of ``params`` for :func:`body_substep` (built by ``BipedPhysics``): constants of
# the model, then the per-call switches that rarely change (kept here to keep the call
# cheap: every argument costs a conversion).
(P_KG, P_BG, P_B1, P_B2, P_BK, P_KK, P_KNEE_TORQUE, P_GROUND_JOINT, P_L1, P_L2,
 P_GATE_ANKLE, P_V_LIMIT, P_Z_LIMIT) = range(13)  # fmt: skip
N_PARAMS = 13


@njit(cache=True)
def body_substep(x, dx, z, dz, qh_r, dqh_r, qk_r, dqk_r, qh_l, dqh_l, qk_l, dqk_l,
                 tr, hip_force, anchor, obs, applied, params):  # fmt: skip
    """Observe the state given by the six joint positions/velocities and compute the
    joint forces of one physics step.

    Args:
        x .. dqk_l: PyBullet's joint positions and velocities (hip_x, hip_z, hip_r,
            knee_r, hip_l, knee_l; ``q_knee = theta_shank - theta_thigh``).
        tr: the six model torques ``(Tr1 .. Tr6)`` (array of 6).
        hip_force: external horizontal force on the hip (N).
        anchor: (2,) the ground anchors' x, NaN where a foot is above ground; updated.
        obs: (22,) written with the measurement vector, only when the state is valid.
        applied: (6,) written with the model torques as applied (ankles gated when
            ``params[P_GATE_ANKLE]``).
        params: (N_PARAMS,), see the ``P_*`` indices; a velocity of magnitude
            ``params[P_V_LIMIT]``, a hip above ``params[P_Z_LIMIT]``, a non-finite state
            or a non-finite torque or push makes the step invalid (a blow-up).

    Returns:
        ``(valid, f_hip_x, f_hip_z, tau_hip_r, tau_knee_r, tau_hip_l, tau_knee_l)``: the
        joint forces for ``TORQUE_CONTROL``; when not valid, zeros, and ``obs`` and
        ``anchor`` are untouched.
    """
    q = (x, z, qh_r, qh_l, qh_r + qk_r, qh_l + qk_l)
    dq = (dx, dz, dqh_r, dqh_l, dqh_r + dqk_r, dqh_l + dqk_l)
    v_limit = params[P_V_LIMIT]
    total = 0.0
    for i in range(6):
        total += q[i]
        if not abs(dq[i]) < v_limit:  # also catches NaN
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if not (math.isfinite(total) and z < params[P_Z_LIMIT]):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    applied_sum = hip_force
    for i in range(6):
        applied_sum += tr[i]
    if not math.isfinite(applied_sum):  # a torque or the push is not finite
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    gate_ankle = params[P_GATE_ANKLE] != 0.0
    joint = np.empty(4)
    kg, bg, b1, b2 = params[P_KG], params[P_BG], params[P_B1], params[P_B2]
    l1, l2 = params[P_L1], params[P_L2]
    for i in range(6):
        obs[i] = q[i]
        obs[6 + i] = dq[i]
    fx_hip = hip_force
    fz_hip = 0.0
    for leg in range(2):
        th_t, th_s = q[2 + leg], q[4 + leg]
        dth_t, dth_s = dq[2 + leg], dq[4 + leg]
        st, ct = math.sin(th_t), math.cos(th_t)
        ss, cs = math.sin(th_s), math.cos(th_s)
        fx = x - l1 * st - l2 * ss
        fz = z - l1 * ct - l2 * cs
        dfx = dx - l1 * ct * dth_t - l2 * cs * dth_s
        dfz = dz + l1 * st * dth_t + l2 * ss * dth_s
        gx = 0.0
        gz = 0.0
        if fz < 0.0:
            if anchor[leg] != anchor[leg]:  # NaN: first step below ground
                anchor[leg] = fx
            gx = -kg * (fx - anchor[leg]) - bg * dfx
            gz = -kg * fz + bg * max(0.0, -dfz)
        else:
            anchor[leg] = np.nan
        contact = 1.0 if gz > 0.0 else 0.0
        obs[12 + 2 * leg] = fx
        obs[13 + 2 * leg] = fz
        obs[16 + 2 * leg] = gx
        obs[17 + 2 * leg] = gz
        obs[20 + leg] = contact
        # the model torques on this leg
        t_hip = tr[leg]
        t_knee = tr[2 + leg]
        t_ankle = tr[4 + leg] * contact if gate_ankle else tr[4 + leg]
        applied[leg] = t_hip
        applied[2 + leg] = t_knee
        applied[4 + leg] = t_ankle
        q_tt = t_hip + t_knee - b1 * abs(th_t) * dth_t
        q_ts = -t_knee - t_ankle
        # Knee: D = th_thigh - th_shank (> 0 hyper-extension); K acts +K on the shank
        # and -K on the thigh.
        d_hyper = th_t - th_s
        dd = dth_t - dth_s
        k = b2 * dd
        if params[P_KNEE_TORQUE] != 0.0:
            k += params[P_BK] * max(0.0, d_hyper) * dd + (params[P_KK] if d_hyper > 0.0 else 0.0)
        q_tt -= k
        q_ts += k
        if params[P_GROUND_JOINT] != 0.0 and (gx != 0.0 or gz != 0.0):
            # Jacobian transpose of the foot point: exactly a force at the foot.
            fx_hip += gx
            fz_hip += gz
            q_tt += l1 * (-gx * ct + gz * st)
            q_ts += l2 * (-gx * cs + gz * ss)
        joint[2 * leg] = q_tt + q_ts  # hip joint
        joint[2 * leg + 1] = q_ts  # knee joint
    return True, fx_hip, fz_hip, joint[0], joint[1], joint[2], joint[3]


@njit(cache=True)
def _relu_dot(u, b, mat, i):
    """``sum_j relu(u[b, j]) mat[i, j]``, relu written as in ``matsuoka.relu``."""
    s = 0.0
    for j in range(u.shape[1]):
        uj = u[b, j]
        s += (uj + abs(uj)) * 0.5 * mat[i, j]
    return s


@njit(cache=True)
def _derivatives(u, v, drive, w, tau, tau_adapt, beta, u0, du, dv):
    n, m = u.shape
    for b in range(n):
        for i in range(m):
            s = _relu_dot(u, b, w, i)
            ui = u[b, i]
            du[b, i] = (-ui + s - beta * v[b, i] + u0 + drive[b, i]) / tau[i]
            dv[b, i] = (-v[b, i] + (ui + abs(ui)) * 0.5) / tau_adapt[i]


@njit(cache=True)
def cpg_interval(u, v, drive, alive, dt, n_steps, w, tau, tau_adapt, beta, u0,
                 torque_matrix, rk4, torques):  # fmt: skip
    """Integrate the basic CPG over ``n_steps`` physics steps with ``drive`` held.

    Before each step ``k`` writes ``torques[k] = relu(u) @ torque_matrix`` (the model
    torques the body receives during that physics step), then advances ``(u, v)`` in
    place by explicit Euler (``rk4`` False) or classical RK4, for the rows where
    ``alive`` is True (the others keep their state).

    Shapes: ``u, v, drive`` (n, 12); ``alive`` (n,); ``w`` (12, 12); ``tau, tau_adapt``
    (12,); ``torque_matrix`` (12, 6); ``torques`` (n_steps, n, 6).
    """
    n, m = u.shape
    n_out = torque_matrix.shape[1]
    tm_t = torque_matrix.T
    du = np.empty_like(u)
    dv = np.empty_like(v)
    if rk4:
        k2u, k2v = np.empty_like(u), np.empty_like(v)
        k3u, k3v = np.empty_like(u), np.empty_like(v)
        k4u, k4v = np.empty_like(u), np.empty_like(v)
        tu, tv = np.empty_like(u), np.empty_like(v)
    for k in range(n_steps):
        for b in range(n):
            for c in range(n_out):
                torques[k, b, c] = _relu_dot(u, b, tm_t, c)
        _derivatives(u, v, drive, w, tau, tau_adapt, beta, u0, du, dv)
        if not rk4:
            for b in range(n):
                if alive[b]:
                    for i in range(m):
                        u[b, i] = u[b, i] + dt * du[b, i]
                        v[b, i] = v[b, i] + dt * dv[b, i]
            continue
        tu[:] = u + 0.5 * dt * du
        tv[:] = v + 0.5 * dt * dv
        _derivatives(tu, tv, drive, w, tau, tau_adapt, beta, u0, k2u, k2v)
        tu[:] = u + 0.5 * dt * k2u
        tv[:] = v + 0.5 * dt * k2v
        _derivatives(tu, tv, drive, w, tau, tau_adapt, beta, u0, k3u, k3v)
        tu[:] = u + dt * k3u
        tv[:] = v + dt * k3v
        _derivatives(tu, tv, drive, w, tau, tau_adapt, beta, u0, k4u, k4v)
        for b in range(n):
            if alive[b]:
                for i in range(m):
                    u[b, i] = u[b, i] + dt / 6.0 * (
                        du[b, i] + 2 * k2u[b, i] + 2 * k3u[b, i] + k4u[b, i]
                    )
                    v[b, i] = v[b, i] + dt / 6.0 * (
                        dv[b, i] + 2 * k2v[b, i] + 2 * k3v[b, i] + k4v[b, i]
                    )


@njit(cache=True)
def pack_body(obs, cols, time, r_h, r_s, reward, buf):
    """The body env's float outputs into ``buf`` (n, >= len(cols) + 4), float32: the
    measurement columns ``cols`` of ``obs`` (n, 22), then time and the reward terms."""
    n_cols = cols.shape[0]
    for b in range(obs.shape[0]):
        for j in range(n_cols):
            buf[b, j] = obs[b, cols[j]]
        buf[b, n_cols] = time[b]
        buf[b, n_cols + 1] = r_h[b]
        buf[b, n_cols + 2] = r_s[b]
        buf[b, n_cols + 3] = reward[b]


@njit(cache=True)
def pack_virtual(obs, u, v, torques, buf, col):
    """The virtual system's extra outputs into ``buf[:, col:]``: the CPG's ``u``, ``v``,
    ``y = relu(u)`` (12 each), Taga's sensors S (8, ``cpgrl.cpg.matsuoka.sensors``) and
    the applied torques (6)."""
    m = u.shape[1]
    for b in range(obs.shape[0]):
        for i in range(m):
            buf[b, col + i] = u[b, i]
            buf[b, col + m + i] = v[b, i]
            buf[b, col + 2 * m + i] = (u[b, i] + abs(u[b, i])) * 0.5
        c = col + 3 * m
        c_r, c_l = obs[b, 20], obs[b, 21]
        buf[b, c] = obs[b, 2]
        buf[b, c + 1] = obs[b, 3]
        buf[b, c + 2] = obs[b, 4] * c_r
        buf[b, c + 3] = obs[b, 5] * c_l
        buf[b, c + 4] = c_r
        buf[b, c + 5] = c_l
        buf[b, c + 6] = obs[b, 10] * c_r
        buf[b, c + 7] = obs[b, 11] * c_l
        for k in range(torques.shape[1]):
            buf[b, c + 8 + k] = torques[b, k]
