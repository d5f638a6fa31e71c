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


# ---------------------------------------------------------------------- the whole step
# Layout of ``cfg`` for :func:`em_step` (built by ``online_em.step_config``).
(C_SCHEDULE, C_LAM, C_A, C_C, C_LAM_START, C_TAU, C_ALPHA, C_VAR_FLOOR, C_RIDGE_EVERY,
 C_SIGMA2_INIT, C_SIGMA2_FLOOR, C_NEW_WEIGHT, C_PRODUCE_DISTANCE, C_PRODUCE_ERROR,
 C_DELETE_THRESHOLD, C_DELETE_PATIENCE, C_MAX_UNITS, C_RECURSIVE, C_PRODUCTION) = range(19)  # fmt: skip
N_CFG = 19
# what em_step reports besides success
OK, ESTEP_NOT_FINITE, UNEXPLAINED_AT_CAPACITY, NOT_POSITIVE_DEFINITE, TARGET_NOT_FINITE = range(5)


@njit(cache=True)
def schedule_eta(t, eta_prev, cfg):
    """``eta(t)`` of the schedule (``online_em.schedule_lambda`` and ``next_eta``)."""
    kind = cfg[C_SCHEDULE]
    a, c = cfg[C_A], cfg[C_C]
    if t == 1:
        return 1.0 / (a + c) if kind == 1.0 else 1.0
    if kind == 0.0:
        lam = cfg[C_LAM]
    elif kind == 1.0:
        lam = 1.0 - (1.0 - a) / (a * (t - 1) + c)
    else:
        lam = cfg[C_LAM] - (cfg[C_LAM] - cfg[C_LAM_START]) * math.exp(-t / cfg[C_TAU])
    return 1.0 / (1.0 + lam / eta_prev)


@njit(cache=True)
def blank_unit(i, alive, age, low_count, s1, sx, c, l, logdet_c, b, syy, pending, origin, mu,
               prec, logdet_cov, w, sigma2):  # fmt: skip
    """Unit ``i`` as ``NGnet.reset_units`` leaves it: dead, identity moments."""
    n, k = mu.shape[1], mu.shape[1] + 1
    alive[i] = False
    age[i] = low_count[i] = 0
    s1[i] = syy[i] = pending[i] = logdet_c[i] = logdet_cov[i] = 0.0
    sigma2[i] = 1.0
    for a in range(n):
        sx[i, a] = mu[i, a] = origin[i, a] = 0.0
        for bb in range(n):
            prec[i, a, bb] = 1.0 if a == bb else 0.0
    for a in range(k):
        for bb in range(k):
            c[i, a, bb] = l[i, a, bb] = 1.0 if a == bb else 0.0
        for cc in range(b.shape[1]):
            b[i, cc, a] = w[i, cc, a] = 0.0


@njit(cache=True)
def produce(x, y, eta, init_width, cfg, alive, age, low_count, s1, sx, c, l, logdet_c, b, syy,
            pending, origin, w, shape_from, prec, logdet_cov):  # fmt: skip
    """A unit at ``(x, y)`` in the first free slot: origin and mu = x, W~ = (0, y),
    sigma^2 = sigma0^2, statistics of weight ``eta`` about its origin, and Sigma =
    diag(chi^2) (``C = w0 diag(chi^2, 1)``), or, with ``shape_from = j``, unit ``j``'s
    covariance (``C = w0 blockdiag(Sigma_j, 1)``: the new unit takes the shape of the
    unit that would have explained the sample, so widths learned along the inputs that
    carry no signal are not lost at every production). Returns its index."""
    i = 0
    while alive[i]:
        i += 1
    n, k, d = x.shape[0], x.shape[0] + 1, y.shape[0]
    w0 = max(eta * cfg[C_NEW_WEIGHT], 1e-12)
    s1[i] = w0
    for a in range(k):
        for cc in range(d):
            b[i, cc, a] = 0.0
            w[i, cc, a] = 0.0
    if shape_from >= 0:  # C_xx = w0 Sigma_j, L_xx = prec_j / w0
        j = shape_from
        for a in range(n):
            for bb in range(n):
                l[i, a, bb] = prec[j, a, bb] / w0
        for a in range(k):
            l[i, a, n] = l[i, n, a] = 0.0
            c[i, a, n] = c[i, n, a] = 0.0
        l[i, n, n] = 1.0 / w0
        c[i, n, n] = w0
        _invert_block(prec, j, c, i, n, w0)
        logdet = k * math.log(w0) + logdet_cov[j]
    else:
        logdet = 0.0
        for a in range(k):
            ca = w0 * (init_width[a] * init_width[a] if a < n else 1.0)
            for bb in range(k):
                c[i, a, bb] = l[i, a, bb] = 0.0
            c[i, a, a] = ca
            l[i, a, a] = 1.0 / ca
            logdet += math.log(ca)
    yy = 0.0
    for cc in range(d):
        b[i, cc, n] = w0 * y[cc]
        w[i, cc, n] = y[cc]
        yy += y[cc] * y[cc]
    for a in range(n):
        origin[i, a] = x[a]
        sx[i, a] = 0.0
    logdet_c[i] = logdet
    syy[i] = w0 * (yy + d * cfg[C_SIGMA2_INIT])
    pending[i] = 0.0
    alive[i] = True
    age[i] = 0
    low_count[i] = 0
    return i


@njit(cache=True)
def _invert_block(prec, j, c, i, n, scale):
    """``c[i, :n, :n] = scale * prec[j]^-1`` (Gauss-Jordan on a copy; prec is SPD)."""
    a = np.empty((n, 2 * n))
    for r in range(n):
        for q in range(n):
            a[r, q] = prec[j, r, q]
            a[r, n + q] = 1.0 if r == q else 0.0
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if piv != col:
            for q in range(2 * n):
                a[col, q], a[piv, q] = a[piv, q], a[col, q]
        d = a[col, col]
        for q in range(2 * n):
            a[col, q] /= d
        for r in range(n):
            if r != col:
                f = a[r, col]
                for q in range(2 * n):
                    a[r, q] -= f * a[col, q]
    for r in range(n):
        for q in range(n):
            c[i, r, q] = scale * a[r, n + q]


@njit(cache=True)
def refactor(alive, c, l, logdet_c, b, w, pending, chol):
    """``L_i = C_i^-1`` and ``log|C_i|`` by Cholesky for every live unit, and
    ``W~_i = <<y x~^T>>_i L_i`` (``online_em.refactor``); False where a ``C_i`` is not
    positive definite (nothing of that unit changed then)."""
    k = c.shape[1]
    for i in range(alive.shape[0]):
        if not alive[i]:
            continue
        for a in range(k):
            for bb in range(a + 1):
                s = c[i, a, bb]
                for q in range(bb):
                    s -= chol[a, q] * chol[bb, q]
                if a == bb:
                    if not s > 0.0:
                        return False
                    chol[a, a] = math.sqrt(s)
                else:
                    chol[a, bb] = s / chol[bb, bb]
        logdet = 0.0
        for a in range(k):
            logdet += math.log(chol[a, a])
        # L = C^-1 = chol^-T chol^-1, column by column
        for col in range(k):
            for a in range(k):  # forward: chol z = e_col
                s = 1.0 if a == col else 0.0
                for q in range(a):
                    s -= chol[a, q] * l[i, q, col]
                l[i, a, col] = s / chol[a, a]
            for a in range(k - 1, -1, -1):  # back: chol^T x = z
                s = l[i, a, col]
                for q in range(a + 1, k):
                    s -= chol[q, a] * l[i, q, col]
                l[i, a, col] = s / chol[a, a]
        logdet_c[i] = 2.0 * logdet
        for cc in range(b.shape[1]):
            for a in range(k):
                s = 0.0
                for q in range(k):
                    s += b[i, cc, q] * l[i, q, a]
                w[i, cc, a] = s
        pending[i] = 0.0
    return True


@njit(cache=True)
def em_step(x, y, init_width, cfg, t_buf, eta_buf, alive, age, low_count, s1, sx, c, l,
            logdet_c, b, syy, pending, origin, mu, prec, logdet_cov, w, sigma2, p, maha, chol,
            diag):  # fmt: skip
    """One whole on-line EM step on ``(x, y)`` (``online_em.update``): eta, the E-step,
    production or the statistics (and the recursive solver's periodic re-factorisation,
    or the direct solver's), the M-step read-out, deletion, ages. ``t_buf``, ``eta_buf``
    are the net's sample count and eta (arrays of one, advanced). ``diag`` (6,) receives
    ``log P(x, y), max p, |y - y_hat|, produced, deleted, eta``. Returns a status (``OK``
    or the reason it failed); a failed step may have changed the state (the caller's
    transaction restores it)."""
    n = x.shape[0]
    t = t_buf[0] + 1
    eta = schedule_eta(t, eta_buf[0], cfg)
    t_buf[0] = t
    eta_buf[0] = eta
    diag[3] = diag[4] = 0.0
    diag[5] = eta
    recursive = cfg[C_RECURSIVE] != 0.0
    n_alive = 0
    for i in range(alive.shape[0]):
        if alive[i]:
            n_alive += 1
    if n_alive == 0:
        produce(x, y, eta, init_width, cfg, alive, age, low_count, s1, sx, c, l, logdet_c, b,
                syy, pending, origin, w, -1, prec, logdet_cov)  # fmt: skip
        diag[0], diag[1], diag[2], diag[3] = np.nan, 1.0, np.nan, 1.0
    else:
        log_px, p_max, err = estep(x, y, mu, prec, logdet_cov, w, origin, sigma2, alive, p, maha)
        diag[0], diag[1], diag[2] = log_px, p_max, err
        unexplained = log_px == -np.inf
        if not (math.isfinite(err) and (unexplained or math.isfinite(log_px))):
            return ESTEP_NOT_FINITE
        max_units = int(cfg[C_MAX_UNITS])
        if unexplained and n_alive >= max_units:
            return UNEXPLAINED_AT_CAPACITY
        m_min = np.inf
        for i in range(maha.shape[0]):
            m_min = min(m_min, maha[i])
        if unexplained or (math.sqrt(m_min / n) > cfg[C_PRODUCE_DISTANCE]
                           and err > cfg[C_PRODUCE_ERROR] and n_alive < max_units):  # fmt: skip
            shape_from = -1
            if cfg[C_PRODUCTION] != 0.0 and not unexplained:  # the most responsible unit
                best = 0.0
                for i in range(p.shape[0]):
                    if alive[i] and p[i] > best:
                        best, shape_from = p[i], i
            produce(x, y, eta, init_width, cfg, alive, age, low_count, s1, sx, c, l, logdet_c,
                    b, syy, pending, origin, w, shape_from, prec, logdet_cov)  # fmt: skip
            diag[3] = 1.0
        else:
            # eta(1) = 1 only ever meets an empty net; units that exist before that (e.g.
            # loaded) get at most half the weight
            accumulate(x, y, p, min(eta, 0.5), cfg[C_ALPHA], cfg[C_VAR_FLOOR], recursive, alive,
                       mu, origin, s1, sx, c, b, syy, l, w, logdet_c, pending)  # fmt: skip
            if recursive and t % int(cfg[C_RIDGE_EVERY]) == 0:
                if not refactor(alive, c, l, logdet_c, b, w, pending, chol):
                    return NOT_POSITIVE_DEFINITE
    if not recursive and not refactor(alive, c, l, logdet_c, b, w, pending, chol):
        return NOT_POSITIVE_DEFINITE
    floor = cfg[C_SIGMA2_FLOOR]
    derive(alive, s1, sx, l, b, w, syy, logdet_c, origin, mu, prec, logdet_cov, sigma2, floor)
    patience = int(cfg[C_DELETE_PATIENCE])
    kills = deletion_candidates(alive, s1, low_count, age, cfg[C_DELETE_THRESHOLD], patience)
    if kills and n_alive - kills >= 1:
        for i in range(alive.shape[0]):
            if alive[i] and low_count[i] > patience and age[i] > patience:
                blank_unit(i, alive, age, low_count, s1, sx, c, l, logdet_c, b, syy, pending,
                           origin, mu, prec, logdet_cov, w, sigma2)  # fmt: skip
        diag[4] = kills
        derive(alive, s1, sx, l, b, w, syy, logdet_c, origin, mu, prec, logdet_cov, sigma2, floor)
    for i in range(alive.shape[0]):
        if alive[i]:
            age[i] += 1
    return OK


@njit(cache=True)
def td_pass(z, r, z_last, has_last, gamma, nstep, init_width, cfg, t_buf, eta_buf, alive, age,
            low_count, s1, sx, c, l, logdet_c, b, syy, pending, origin, mu, prec, logdet_cov,
            w, sigma2, errors, counts):  # fmt: skip
    """The critic's on-line EM over one episode (``NGnetCritic.update``): for each step
    ``t`` in order, the target ``sum_{k<n} gamma^k r_{t+k} + gamma^n Q(z_{t+n})`` (cut at
    the end, bootstrapped from ``z_last`` where ``has_last``) with Q the net as it is
    just before step ``t``, then :func:`em_step` on ``(z_t, target)``. ``errors`` (T,)
    receives |target - Q(z_t)| before each step (NaN on the first of an empty net);
    ``counts`` (2,) produced and deleted. Returns ``(-1, OK)``, or the step and the
    status where it failed."""
    n_t, n = z.shape
    m_cap = mu.shape[0]
    p = np.empty(m_cap)
    maha = np.empty(m_cap)
    chol = np.empty((n + 1, n + 1))
    diag = np.empty(6)
    q = np.empty((1, 1))
    y = np.empty(1)
    powers = np.empty(nstep)
    for k in range(nstep):
        powers[k] = gamma**k
    for t in range(n_t):
        end = min(t + nstep, n_t)
        target = 0.0
        for k in range(end - t):
            target += powers[k] * r[t + k]
        boot = end < n_t or has_last
        if boot:
            n_alive = 0
            for i in range(m_cap):
                if alive[i]:
                    n_alive += 1
            q[0, 0] = 0.0
            if n_alive > 0:
                predict(z[end : end + 1] if end < n_t else z_last.reshape(1, n), mu, prec,
                        logdet_cov, w, origin, alive, q)  # fmt: skip
            target += gamma ** (end - t) * q[0, 0]
        if not math.isfinite(target):
            return t, TARGET_NOT_FINITE
        y[0] = target
        status = em_step(z[t], y, init_width, cfg, t_buf, eta_buf, alive, age, low_count, s1, sx,
                         c, l, logdet_c, b, syy, pending, origin, mu, prec, logdet_cov, w,
                         sigma2, p, maha, chol, diag)  # fmt: skip
        if status != OK:
            return t, status
        errors[t] = diag[2]
        counts[0] += diag[3]
        counts[1] += diag[4]
    return -1, OK
