"""Compiled hot path of the on-line EM step (numba), on numpy views of the NGnet's buffers.

One on-line EM step touches every unit's ``(K, K)`` statistics a few times; as torch ops
on ``(M, K, K)`` tensors that is some 250 small ops per sample, and their dispatch, not
the arithmetic, was the cost (about 1.5 ms per sample at 100 units, ``docs/speed.md``).
These loops do the same arithmetic in one pass per unit, skipping dead units (whose
statistics an update leaves unchanged anyway). The formulas are those of
:mod:`cpgrl.ngnet.functional` and :mod:`cpgrl.ngnet.online_em`, which stay the reference
(and serve batched prediction and the rare steps: production, deletion, the ridge's
Woodbury step, the direct solver); the tests check the two against each other.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_LOG_2PI = math.log(2.0 * math.pi)
# a unit output beyond this (whose square would overflow) makes the unit unusable at x
Q_LIMIT = 1e150


@njit(cache=True)
def _unit(x, i, mu, prec, logdet_cov, w, origin, diff, q):
    """Unit ``i`` at input ``x``: writes its output ``q = W~_i (x - o_i, 1)`` (D,) and
    returns ``(maha, log G_i(x))``, the squared Mahalanobis distance (clamped at 0: a
    negative value is rounding in a near-singular precision) and the log density (-inf
    where ``|q|`` reaches ``Q_LIMIT``, so that the unit takes no part in the mixture at
    ``x``: its output would overflow the squared errors)."""
    n = x.shape[0]
    for a in range(n):
        diff[a] = x[a] - mu[i, a]
    s = 0.0
    for a in range(n):
        r = 0.0
        for b in range(n):
            r += prec[i, a, b] * diff[b]
        s += diff[a] * r
    s = max(s, 0.0)
    finite = True
    for c in range(q.shape[0]):
        acc = w[i, c, n]
        for a in range(n):
            acc += w[i, c, a] * (x[a] - origin[i, a])
        q[c] = acc
        finite = finite and abs(acc) < Q_LIMIT
    if not finite:  # the unit's linear model overflows at x: it takes no part here
        return s, -np.inf
    return s, -0.5 * (n * _LOG_2PI + logdet_cov[i] + s)


@njit(cache=True)
def estep(x, y, mu, prec, logdet_cov, w, origin, sigma2, alive, p, maha):
    """E-step of one sample with the current parameters.

    Writes the responsibilities ``p`` (M,) (0 for dead units) and the squared
    Mahalanobis distances ``maha`` (M,) (inf for dead units).

    Returns:
        ``(log P(x, y), max p, |y - y_hat(x)|)``, ``y_hat`` the NGnet's prediction.
    """
    m_cap, n = mu.shape
    d_out = y.shape[0]
    lg = np.full(m_cap, -np.inf)
    lj = np.full(m_cap, -np.inf)
    q = np.zeros((m_cap, d_out))
    n_alive = 0
    for i in range(m_cap):
        if alive[i]:
            n_alive += 1
    log_m = math.log(max(n_alive, 1))
    diff = np.empty(n)
    for i in range(m_cap):
        if not alive[i]:
            maha[i] = np.inf
            continue
        maha[i], lg[i] = _unit(x, i, mu, prec, logdet_cov, w, origin, diff, q[i])
        err2 = 0.0
        for c in range(d_out):
            e = y[c] - q[i, c]
            err2 += e * e
        log_y = -0.5 * (d_out * math.log(2.0 * math.pi * sigma2[i]) + err2 / sigma2[i])
        lj[i] = lg[i] + log_y - log_m
    log_px = _logsumexp(lj, alive)
    p_max = 0.0
    for i in range(m_cap):
        # no unit with a finite joint density (x or y out of reach of all): all zero
        p[i] = math.exp(lj[i] - log_px) if alive[i] and log_px > -np.inf else 0.0
        p_max = max(p_max, p[i])
    y_hat = np.zeros(d_out)
    _mix(lg, q, alive, y_hat)
    err = 0.0
    for c in range(d_out):
        err += (y[c] - y_hat[c]) ** 2
    return log_px, p_max, math.sqrt(err)


@njit(cache=True)
def _logsumexp(v, alive):
    top = -np.inf
    for i in range(v.shape[0]):
        if alive[i]:
            top = max(top, v[i])
    if top == -np.inf:
        return -np.inf
    total = 0.0
    for i in range(v.shape[0]):
        if alive[i]:
            total += math.exp(v[i] - top)
    return top + math.log(total)


@njit(cache=True)
def _mix(lg, q, alive, out):
    """``out = sum_i N_i q_i``, ``N_i = softmax(lg)_i`` over the live units (equal
    weights where every density underflows to 0, far from every unit)."""
    norm = _logsumexp(lg, alive)
    n_alive = 0
    for i in range(lg.shape[0]):
        if alive[i]:
            n_alive += 1
    for i in range(lg.shape[0]):
        if alive[i]:
            act = math.exp(lg[i] - norm) if norm > -np.inf else 1.0 / n_alive
            for c in range(out.shape[0]):
                out[c] += act * q[i, c]


@njit(cache=True)
def predict(xs, mu, prec, logdet_cov, w, origin, alive, out):
    """The NGnet output ``y(x)`` for each row of ``xs`` (B, N) into ``out`` (B, D)."""
    m_cap, n = mu.shape
    d_out = out.shape[1]
    lg = np.full(m_cap, -np.inf)
    q = np.zeros((m_cap, d_out))
    diff = np.empty(n)
    for r in range(xs.shape[0]):
        for i in range(m_cap):
            if alive[i]:
                lg[i] = _unit(xs[r], i, mu, prec, logdet_cov, w, origin, diff, q[i])[1]
        out[r, :] = 0.0
        _mix(lg, q, alive, out[r])


@njit(cache=True)
def accumulate(x, y, p, eta, alpha, var_floor, recursive, alive, mu, origin, s1, sx, c, b,
               syy, l, w, logdet_c, pending):  # fmt: skip
    """Discount every live unit's statistics by ``1 - eta`` and add the sample with
    weight ``eta p_i`` (plus the ridge ``alpha max(|x - mu_i|^2 / N, var_floor)`` on the
    input block of ``C``); for the recursive solver also the Sherman-Morrison step of
    ``L = C^-1``, the recursive least-squares step of ``W~``, ``log|C|`` and the pending
    ridge. Each unit's statistics are about its origin ``o_i``: ``x~ = (x - o_i, 1)``.
    All arrays are updated in place."""
    m_cap, n = mu.shape
    d_out = y.shape[0]
    k = n + 1
    xt = np.empty(k)
    xt[n] = 1.0
    yy = 0.0
    for cc in range(d_out):
        yy += y[cc] * y[cc]
    keep = 1.0 - eta
    lu = np.empty(k)
    lnx = np.empty(k)
    resid = np.empty(d_out)
    for i in range(m_cap):
        if not alive[i]:
            continue
        wi = eta * p[i]
        if wi == 0.0:
            # no responsibility (a unit far from x): its statistics only decay, and x,
            # which may be far enough to overflow this unit's products, is not touched
            s1[i] *= keep
            syy[i] *= keep
            pending[i] *= keep
            for a in range(n):
                sx[i, a] *= keep
            for a in range(k):
                for bb in range(k):
                    c[i, a, bb] *= keep
                    if recursive:
                        l[i, a, bb] /= keep
                for cc in range(d_out):
                    b[i, cc, a] *= keep
            if recursive:
                logdet_c[i] += k * math.log(keep)
            continue
        dev = 0.0
        for a in range(n):
            e = x[a] - mu[i, a]
            dev += e * e
            xt[a] = x[a] - origin[i, a]
        ridge = alpha * max(dev / n, var_floor) * wi
        s1[i] = s1[i] * keep + wi
        for a in range(n):
            sx[i, a] = sx[i, a] * keep + wi * xt[a]
        for a in range(k):
            wa = wi * xt[a]
            for bb in range(k):
                c[i, a, bb] = c[i, a, bb] * keep + wa * xt[bb]
        for a in range(n):
            c[i, a, a] += ridge
        for cc in range(d_out):
            for a in range(k):
                b[i, cc, a] = b[i, cc, a] * keep + y[cc] * (wi * xt[a])
        syy[i] = syy[i] * keep + wi * yy
        if not recursive:
            continue
        # residual with the old regressors
        for cc in range(d_out):
            acc = 0.0
            for a in range(k):
                acc += w[i, cc, a] * xt[a]
            resid[cc] = y[cc] - acc
        # Sherman-Morrison: L <- (L - s/(1 + s x~^T L x~) L x~ x~^T L) / keep, s = w/keep
        s = wi / keep
        quad = 0.0
        for a in range(k):
            acc = 0.0
            for bb in range(k):
                acc += l[i, a, bb] * xt[bb]
            lu[a] = acc
            quad += acc * xt[a]
        denom = 1.0 + s * quad
        coef = s / denom
        for a in range(k):
            ca = coef * lu[a]
            for bb in range(k):
                l[i, a, bb] = (l[i, a, bb] - ca * lu[bb]) / keep
        # W~ += w (y - W~ x~) (L_new x~)^T
        for a in range(k):
            acc = 0.0
            for bb in range(k):
                acc += l[i, a, bb] * xt[bb]
            lnx[a] = acc
        for cc in range(d_out):
            g = wi * resid[cc]
            for a in range(k):
                w[i, cc, a] += g * lnx[a]
        logdet_c[i] += k * math.log(keep) + math.log(denom)
        pending[i] = pending[i] * keep + ridge


@njit(cache=True)
def derive(alive, s1, sx, l, b, w, syy, logdet_c, origin, mu, prec, logdet_cov, sigma2, floor):
    """M-step read-out for every unit: ``mu = o + <<x - o>> / <<1>>``, ``Sigma^-1 = <<1>> L[:N, :N]``,
    ``log|Sigma|``, ``sigma^2`` (``L``, ``log|C|`` and ``W~`` as the solver left them);
    dead units get the blank values (identity precision, zero log-determinant, unit
    variance)."""
    m_cap, n = mu.shape
    d_out = b.shape[1]
    k = n + 1
    for i in range(m_cap):
        if not alive[i]:
            for a in range(n):
                for bb in range(n):
                    prec[i, a, bb] = 1.0 if a == bb else 0.0
            logdet_cov[i] = 0.0
            sigma2[i] = 1.0
            continue
        si = max(s1[i], 1e-300)
        for a in range(n):
            mu[i, a] = origin[i, a] + sx[i, a] / si
            for bb in range(n):
                prec[i, a, bb] = si * l[i, a, bb]
        logdet_cov[i] = logdet_c[i] - k * math.log(si)
        fit = 0.0
        for cc in range(d_out):
            for a in range(k):
                fit += w[i, cc, a] * b[i, cc, a]
        sig = (syy[i] - fit) / (d_out * si)
        sigma2[i] = max(sig, floor)


@njit(cache=True)
def deletion_candidates(alive, s1, low_count, age, threshold, patience):
    """Count the samples each live unit has spent with ``<<1>>`` below
    ``threshold / units`` (reset when above); returns the number of units past
    ``patience`` on both that count and their age (to be deleted)."""
    n_alive = 0
    for i in range(alive.shape[0]):
        if alive[i]:
            n_alive += 1
    thr = threshold / max(n_alive, 1)
    kills = 0
    for i in range(alive.shape[0]):
        if alive[i] and s1[i] < thr:
            low_count[i] += 1
            if low_count[i] > patience and age[i] > patience:
                kills += 1
        else:
            low_count[i] = 0
    return kills


@njit(cache=True)
def state_ok(alive, s1, sx, l, b, w, syy, logdet_c, mu, prec, logdet_cov, sigma2):
    """Every live unit's statistics and parameters finite, ``<<1>>`` and the diagonal of
    its precision positive (what an update must leave behind)."""
    m_cap, n = mu.shape
    k = n + 1
    for i in range(m_cap):
        if not alive[i]:
            continue
        if not (s1[i] > 0.0 and math.isfinite(s1[i]) and math.isfinite(syy[i])
                and math.isfinite(logdet_c[i]) and math.isfinite(logdet_cov[i])
                and sigma2[i] > 0.0 and math.isfinite(sigma2[i])):  # fmt: skip
            return False
        for a in range(n):
            if not (math.isfinite(sx[i, a]) and math.isfinite(mu[i, a]) and prec[i, a, a] > 0.0):
                return False
            for bb in range(n):
                if not math.isfinite(prec[i, a, bb]):
                    return False
        for a in range(k):
            for bb in range(k):
                if not math.isfinite(l[i, a, bb]):
                    return False
            for cc in range(b.shape[1]):
                if not (math.isfinite(b[i, cc, a]) and math.isfinite(w[i, cc, a])):
                    return False
    return True
