"""Compiled inner loops of the envs (numba), one implementation of each formula.

* :func:`cpg_interval`: the basic CPG integrated over a whole control interval with the
  action held (the CPG does not see the body inside an interval), writing the model
  torques ``y @ TORQUE_MATRIX`` before each physics step;
* :func:`pack_outputs`, :func:`pack_virtual`: an env's float outputs into one float32
  buffer (one call, not one conversion per key).

The body's own per-physics-step arithmetic lives with its backend
(:mod:`cpgrl.envs.physics.bullet`). The arithmetic is written in the same order as the
plain-Python formulas it replaced (``docs/speed.md``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _nonzeros(mat):
    """The nonzero entries of each row of ``mat``, in column order, as ``(ptr, col,
    val)`` (row ``i``'s are ``ptr[i]:ptr[i + 1]``). A sum over a row that skips its zero
    entries is the full sum to the bit: a sum that starts at +0 is never -0, and adding
    a product with a zero weight (+-0) leaves any other value as it is. (A non-finite
    input makes its own neuron non-finite either way: the interval is lost.)"""
    rows, cols = mat.shape
    ptr = np.zeros(rows + 1, dtype=np.int64)
    for i in range(rows):
        ptr[i + 1] = ptr[i]
        for j in range(cols):
            if mat[i, j] != 0.0:
                ptr[i + 1] += 1
    col = np.empty(ptr[rows], dtype=np.int64)
    val = np.empty(ptr[rows])
    k = 0
    for i in range(rows):
        for j in range(cols):
            if mat[i, j] != 0.0:
                col[k] = j
                val[k] = mat[i, j]
                k += 1
    return ptr, col, val


@njit(cache=True)
def _relu_row(u, b, y):
    """``y = relu(u[b])``, relu written as in ``matsuoka.relu``."""
    for j in range(u.shape[1]):
        uj = u[b, j]
        y[j] = (uj + abs(uj)) * 0.5


@njit(cache=True)
def _dot(y, ptr, col, val, i):
    """``sum_j y[j] mat[i, j]`` over row ``i``'s nonzero entries, in column order."""
    s = 0.0
    for k in range(ptr[i], ptr[i + 1]):
        s += y[col[k]] * val[k]
    return s


@njit(cache=True)
def _derivatives(u, v, drive, w_nz, tau, tau_adapt, beta, u0, du, dv, y, alive):
    n, m = u.shape
    ptr, col, val = w_nz
    for b in range(n):
        if not alive[b]:
            continue
        _relu_row(u, b, y)
        for i in range(m):
            s = _dot(y, ptr, col, val, i)
            ui = u[b, i]
            du[b, i] = (-ui + s - beta * v[b, i] + u0[b] + drive[b, i]) / tau[i]
            dv[b, i] = (-v[b, i] + (ui + abs(ui)) * 0.5) / tau_adapt[i]


@njit(cache=True)
def cpg_interval(u, v, drive, alive, dt, n_steps, w, tau, tau_adapt, beta, u0,
                 torque_matrix, rk4, torques):  # fmt: skip
    """Integrate the basic CPG over ``n_steps`` physics steps with ``drive`` held.

    Before each step ``k`` writes ``torques[k] = relu(u) @ torque_matrix`` (the model
    torques the body receives during that physics step), then advances ``(u, v)`` in
    place by explicit Euler (``rk4`` False) or classical RK4, for the rows where
    ``alive`` is True (the others keep their state, and their ``torques`` are not
    written). The sums run over the nonzero weights only (:func:`_nonzeros`: the same
    numbers).

    Shapes: ``u, v, drive`` (n, 12); ``alive`` (n,); ``w`` (12, 12); ``tau, tau_adapt``
    (12,); ``u0`` (n,), the tonic drive of each sub-env; ``torque_matrix`` (12, 6);
    ``torques`` (n_steps, n, 6).
    """
    n, m = u.shape
    n_out = torque_matrix.shape[1]
    w_nz = _nonzeros(w)
    t_ptr, t_col, t_val = _nonzeros(np.ascontiguousarray(torque_matrix.T))
    y = np.empty(m)
    du = np.zeros_like(u)
    dv = np.zeros_like(v)
    if rk4:
        k2u, k2v = np.zeros_like(u), np.zeros_like(v)
        k3u, k3v = np.zeros_like(u), np.zeros_like(v)
        k4u, k4v = np.zeros_like(u), np.zeros_like(v)
        tu, tv = np.empty_like(u), np.empty_like(v)
    for k in range(n_steps):
        for b in range(n):
            if not alive[b]:  # (its torques and derivatives are not used)
                continue
            _relu_row(u, b, y)
            for c in range(n_out):
                torques[k, b, c] = _dot(y, t_ptr, t_col, t_val, c)
        _derivatives(u, v, drive, w_nz, tau, tau_adapt, beta, u0, du, dv, y, alive)
        if not rk4:
            for b in range(n):
                if alive[b]:
                    for i in range(m):
                        u[b, i] = u[b, i] + dt * du[b, i]
                        v[b, i] = v[b, i] + dt * dv[b, i]
            continue
        tu[:] = u + 0.5 * dt * du
        tv[:] = v + 0.5 * dt * dv
        _derivatives(tu, tv, drive, w_nz, tau, tau_adapt, beta, u0, k2u, k2v, y, alive)
        tu[:] = u + 0.5 * dt * k2u
        tv[:] = v + 0.5 * dt * k2v
        _derivatives(tu, tv, drive, w_nz, tau, tau_adapt, beta, u0, k3u, k3v, y, alive)
        tu[:] = u + dt * k3u
        tv[:] = v + dt * k3v
        _derivatives(tu, tv, drive, w_nz, tau, tau_adapt, beta, u0, k4u, k4v, y, alive)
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
def pack_outputs(meas, cols, extra, buf):
    """The body outputs into ``buf`` (n, >= len(cols) + extra columns), float32: the
    measurement columns ``cols`` of ``meas`` (n, 22), then the columns of ``extra``
    (n, e: what the env computes, e.g. time and the reward terms)."""
    n_cols = cols.shape[0]
    for b in range(meas.shape[0]):
        for j in range(n_cols):
            buf[b, j] = meas[b, cols[j]]
        for j in range(extra.shape[1]):
            buf[b, n_cols + j] = extra[b, j]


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
