"""The spec's force model of Taga's biped, compiled: one implementation shared by every
physics backend (model spec ``docs/spec/taga_biped.md`` section 2).

:func:`model_forces` takes the state in the generalized coordinates
``q = (hip x, hip z, theta_thigh_r, theta_thigh_l, theta_shank_r, theta_shank_l)`` (theta
from vertical) with rates ``dq``, and returns the generalized forces of one physics step
on those coordinates: the ground's anchored spring-dampers at the point feet (on the
terrain's height), the hip viscosity, the knee viscosity and optional stop torque, the
six CPG torques with the ankle acting in stance only, and a horizontal push on the hip;
it also writes the measurement vector (``cpgrl.envs.body.MEASUREMENTS``) and checks the
state for a blow-up. The PyBullet backend maps these forces onto its joints; the native
backend integrates them itself.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cpgrl.envs.terrain import ground_height

# Layout of ``params``: constants of the model, then the per-call switches that rarely
# change (kept in one array to keep the call cheap: every argument costs a conversion).
(P_KG, P_BG, P_B1, P_B2, P_BK, P_KK, P_KNEE_TORQUE, P_GROUND_JOINT, P_L1, P_L2,
 P_GATE_ANKLE, P_V_LIMIT, P_Z_LIMIT) = range(13)  # fmt: skip
N_PARAMS = 13


def make_params(config, gate_ankle: bool = True) -> np.ndarray:
    """``params`` of a :class:`~cpgrl.envs.physics.base.PhysicsConfig`."""
    from cpgrl.envs import body

    p = np.zeros(N_PARAMS)
    p[[P_KG, P_BG, P_B1, P_B2]] = (config.kg, config.bg, config.b1, config.b2)
    p[[P_BK, P_KK]] = (config.bk, config.kk)
    p[P_KNEE_TORQUE] = float(config.knee == "torque")
    p[P_GROUND_JOINT] = float(config.ground_force == "joint")
    p[[P_L1, P_L2]] = (body.THIGH_LENGTH, body.SHANK_LENGTH)
    p[P_GATE_ANKLE] = float(gate_ankle)
    p[P_V_LIMIT] = p[P_Z_LIMIT] = math.inf
    return p


@njit(cache=True)
def model_forces(q, dq, tr, hip_force, anchor, obs, applied, params, ground_xs, ground_hs, out,
                 trig):  # fmt: skip
    """Observe the state ``(q, dq)`` and compute the generalized forces of one step.

    Args:
        q, dq: the generalized coordinates and rates (6 each, theta convention).
        tr: the six model torques ``(Tr1 .. Tr6)`` (array of 6).
        hip_force: external horizontal force on the hip (N).
        anchor: (2,) the ground anchors' x, NaN where a foot is above ground; updated.
        obs: (22,) written with the measurement vector, only when the state is valid.
        applied: (6,) written with the model torques as applied (ankles gated when
            ``params[P_GATE_ANKLE]``).
        params: (N_PARAMS,), see the ``P_*`` indices; a velocity of magnitude
            ``params[P_V_LIMIT]``, a hip above ``params[P_Z_LIMIT]``, a non-finite state
            or a non-finite torque or push makes the step invalid (a blow-up).
        ground_xs, ground_hs: the terrain's knots (:mod:`cpgrl.envs.terrain`; empty: the
            flat ground z = 0, with the spec's arithmetic unchanged).
        out: (6,) written with the generalized forces ``(F_x, F_z, Q_thigh_r, Q_thigh_l,
            Q_shank_r, Q_shank_l)``; with ``params[P_GROUND_JOINT] == 0`` they leave out
            the ground forces (the PyBullet backend then applies them at the feet).
        trig: (8,) written with ``sin, cos`` of each leg's thigh and shank angle (right
            leg first), for the caller's own dynamics.

    Returns:
        whether the state is valid; when not, ``out`` is zero and ``obs`` and ``anchor``
        are untouched.
    """
    x, z, dx, dz = q[0], q[1], dq[0], dq[1]
    v_limit = params[P_V_LIMIT]
    total = 0.0
    for i in range(6):
        out[i] = 0.0
    for i in range(6):
        total += q[i]
        if not abs(dq[i]) < v_limit:  # also catches NaN
            return False
    if not (math.isfinite(total) and z < params[P_Z_LIMIT]):
        return False
    applied_sum = hip_force
    for i in range(6):
        applied_sum += tr[i]
    if not math.isfinite(applied_sum):  # a torque or the push is not finite
        return False
    gate_ankle = params[P_GATE_ANKLE] != 0.0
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
        trig[4 * leg], trig[4 * leg + 1], trig[4 * leg + 2], trig[4 * leg + 3] = st, ct, ss, cs
        fx = x - l1 * st - l2 * ss
        fz = z - l1 * ct - l2 * cs
        dfx = dx - l1 * ct * dth_t - l2 * cs * dth_s
        dfz = dz + l1 * st * dth_t + l2 * ss * dth_s
        gx = 0.0
        gz = 0.0
        g = ground_height(fx, ground_xs, ground_hs)  # 0.0 on flat ground: z - 0.0 == z
        if fz < g:
            if anchor[leg] != anchor[leg]:  # NaN: first step below ground
                anchor[leg] = fx
            gx = -kg * (fx - anchor[leg]) - bg * dfx
            gz = -kg * (fz - g) + bg * max(0.0, -dfz)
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
        out[2 + leg] = q_tt
        out[4 + leg] = q_ts
    out[0] = fx_hip
    out[1] = fz_hip
    return True
