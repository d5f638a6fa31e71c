"""Matsuoka's neural oscillator with adaptation, as pure functions.

Taga, Yamaguchi & Shimizu (1991) eqs. (1)-(3); model spec ``docs/spec/taga_biped.md`` section 3:

    tau_i  du_i/dt = -u_i + sum_j w_ij y_j - beta v_i + u0 + Feed_i
    tau'_i dv_i/dt = -v_i + y_i,        y_i = max(0, u_i)

Every function here works on numpy arrays and on torch tensors alike (only arithmetic,
``abs`` and ``@``), batched over leading dimensions, so the same code integrates the CPG
inside the PyBullet env (numpy) and in the differentiable module (torch).
"""

from __future__ import annotations

import numpy as np

N_NEURONS = 12
# Neuron pairs (flexor, extensor), zero-based: right hip, left hip, right knee, left knee,
# right ankle, left ankle.
PAIRS = ((0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11))


def relu(u):
    """``max(0, u)`` written so it works on numpy arrays and torch tensors."""
    return (u + abs(u)) * 0.5


def taga_weights(mutual: float = -2.0, hip_cross: float = -1.0, hip_to_distal: float = -1.0):
    """Taga's 12x12 connection matrix ``W[i, j]`` (from neuron j to neuron i), spec s. 3.

    Args:
        mutual: flexor <-> extensor inhibition inside each oscillator.
        hip_cross: right hip <-> left hip (1<->3, 2<->4).
        hip_to_distal: hip neurons -> knee and ankle extensors of the same leg (one way).

    Returns:
        ``np.ndarray`` of shape (12, 12).
    """
    w = np.zeros((N_NEURONS, N_NEURONS))
    for f, e in PAIRS:
        w[f, e] = w[e, f] = mutual
    for a, b in ((0, 2), (1, 3)):
        w[a, b] = w[b, a] = hip_cross
    # 6<-1, 6<-2, 8<-3, 8<-4, 10<-1, 10<-2, 12<-3, 12<-4 (one-based in the spec).
    for target, sources in ((5, (0, 1)), (7, (2, 3)), (9, (0, 1)), (11, (2, 3))):
        for s in sources:
            w[target, s] = hip_to_distal
    return w


def taga_time_constants(tau_hip=0.05, tau_adapt_hip=0.6, tau_distal=0.025, tau_adapt_distal=0.3):
    """``(tau, tau')`` per neuron (s): hip neurons 1-4, knee and ankle neurons 5-12."""
    tau = np.array([tau_hip] * 4 + [tau_distal] * 8)
    tau_adapt = np.array([tau_adapt_hip] * 4 + [tau_adapt_distal] * 8)
    return tau, tau_adapt


def derivatives(u, v, drive, w, tau, tau_adapt, beta, u0):
    """``(du/dt, dv/dt)`` of the network (Taga 1991 eqs. 1-2).

    Args:
        u, v: inner and adaptation states, ``(..., 12)``.
        drive: external input per neuron (sensory feedback / the actor's ``u``), ``(..., 12)``.
        w: ``(12, 12)`` weights, ``w[i, j]`` from j to i.
        tau, tau_adapt: ``(12,)`` time constants (s).
        beta: adaptation gain; u0: tonic drive (``I^bias``).
    """
    y = relu(u)
    du = (-u + y @ w.T - beta * v + u0 + drive) / tau
    dv = (-v + y) / tau_adapt
    return du, dv


def euler_step(u, v, drive, dt, *params):
    """One explicit Euler step of :func:`derivatives` (drive held over the step)."""
    du, dv = derivatives(u, v, drive, *params)
    return u + dt * du, v + dt * dv


def rk4_step(u, v, drive, dt, *params):
    """One classical RK4 step of :func:`derivatives` (drive held over the step)."""
    k1u, k1v = derivatives(u, v, drive, *params)
    k2u, k2v = derivatives(u + 0.5 * dt * k1u, v + 0.5 * dt * k1v, drive, *params)
    k3u, k3v = derivatives(u + 0.5 * dt * k2u, v + 0.5 * dt * k2v, drive, *params)
    k4u, k4v = derivatives(u + dt * k3u, v + dt * k3v, drive, *params)
    return (
        u + dt / 6.0 * (k1u + 2 * k2u + 2 * k3u + k4u),
        v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v),
    )


def pair_oscillates(tau: float, tau_adapt: float, beta: float, w: float) -> bool:
    """Matsuoka's (1985) condition for a mutually inhibiting pair to oscillate under a
    constant tonic drive: ``1 + tau/tau' < |w| < 1 + beta``."""
    return 1.0 + tau / tau_adapt < abs(w) < 1.0 + beta


def sensors(theta, dtheta, contact):
    """Taga's sensor vector S (spec section 4), ``(..., 8)``.

    Args:
        theta: ``(..., 4)`` thigh_r, thigh_l, shank_r, shank_l from vertical (rad).
        dtheta: ``(..., 4)`` their rates (rad/s).
        contact: ``(..., 2)`` contact flags (c_r, c_l) in {0, 1}.

    Returns:
        ``(theta_thigh_r, theta_thigh_l, theta_shank_r c_r, theta_shank_l c_l, c_r, c_l,
        dtheta_shank_r c_r, dtheta_shank_l c_l)``
    """
    parts = [theta[..., 0:2], theta[..., 2:4] * contact, contact, dtheta[..., 2:4] * contact]
    if isinstance(theta, np.ndarray):
        return np.concatenate(parts, axis=-1)
    import torch

    return torch.cat(parts, dim=-1)


def _feedback_basis() -> np.ndarray:
    """Coefficients ``G[g, i, k]`` with ``Feed_i = sum_{g,k} a_g G[g, i, k] S_k`` (spec s. 4,
    the CPG-actor-critic paper's eq. 10); zero-based gains, neurons and sensors."""
    g = np.zeros((8, N_NEURONS, 8))
    flexor_terms = {
        0: [(0, 0, 1), (1, 1, -1), (2, 2, 1), (3, 5, 1)],  # Feed_1
        2: [(0, 1, 1), (1, 0, -1), (2, 3, 1), (3, 4, 1)],  # Feed_3
        4: [(4, 3, 1)],  # Feed_5
        6: [(4, 2, 1)],  # Feed_7
        8: [(5, 2, -1), (6, 3, -1), (7, 6, -1)],  # Feed_9
        10: [(5, 3, -1), (6, 2, -1), (7, 7, -1)],  # Feed_11
    }
    for neuron, terms in flexor_terms.items():
        for gain, sensor, sign in terms:
            g[gain, neuron, sensor] = sign
            g[gain, neuron + 1, sensor] = -sign  # the extensor gets the negative
    return g


FEEDBACK_BASIS = _feedback_basis()
TAGA_GAINS = (1.5, 1.0, 1.5, 1.5, -3.0, 1.5, 3.0, 1.5)


def feedback_matrix(gains, basis):
    """The 12x8 feedback matrix ``A(a)`` (linear in the gains), ``Feed = S @ A.T``.

    ``basis`` is :data:`FEEDBACK_BASIS` as an array of the same kind as ``gains``."""
    return (gains @ basis.reshape(8, -1)).reshape(N_NEURONS, 8)


def structured_feedback(s, gains, basis=FEEDBACK_BASIS):
    """Taga's structured feedback ``Feed(S; a)``, ``(..., 12)``, from sensors ``(..., 8)``.

    Written as a product and a sum over the last axis, not ``s @ A.T``: a matrix product
    rounds differently with the batch size (BLAS picks its kernel by shape), so a
    controller would act differently in a batch of rollouts than alone; this form gives
    every row the same float32 arithmetic at any batch size."""
    return batch_invariant_matvec(feedback_matrix(gains, basis), s)


def feedback_matrices(gains, basis):
    """:func:`feedback_matrix` of each row of ``gains (..., 8)``: ``(..., 12, 8)``."""
    return (gains @ basis.reshape(8, -1)).reshape(*gains.shape[:-1], N_NEURONS, 8)


def feedback_per_row(s, gains, basis):
    """``Feed(S_i; a_i)`` with one set of gains per row: ``gains (..., 8)`` matching the
    leading dimensions of ``s (..., 8)`` (or ``(8,)`` for all); torch tensors."""
    return (s[..., None, :] * feedback_matrices(gains, basis)).sum(-1)


def batch_invariant_matvec(a, x):
    """``x @ a.T`` over the leading dimensions of ``x``, with the same rounding for every
    row whatever the batch size (see :func:`structured_feedback`)."""
    return (x[..., None, :] * a).sum(-1)
