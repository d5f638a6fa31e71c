"""Pure math of the normalized Gaussian network (Sato & Ishii 2000, section 2).

Shapes: B samples, M units, N input dims, D output dims; ``x~ = (x, 1)``.

    y(x)   = sum_i N_i(x) W~_i (x - o_i, 1)             (eq. 1)
    N_i(x) = G_i(x) / sum_j G_j(x)
    G_i(x) = (2 pi)^(-N/2) |Sigma_i|^(-1/2) exp(-1/2 (x - mu_i)^T Sigma_i^-1 (x - mu_i))

Everything is computed in log space with a max-subtraction; dead units (``alive`` False)
get log-activation -inf. Each unit's linear model is written about its own origin ``o_i``
(where it was created): ``W~_i (x - o_i, 1)`` is the paper's ``W~_i x~`` with the bias
moved, the same model, but its statistics stay well conditioned however far the inputs
are from 0 (``online_em``). ``origin=None`` means ``o_i = 0``.
"""

from __future__ import annotations

import math

import torch


def augment(x: torch.Tensor) -> torch.Tensor:
    """``x~ = (x, 1)``: ``(..., N) -> (..., N + 1)``."""
    return torch.cat([x, torch.ones_like(x[..., :1])], dim=-1)


def mahalanobis_sq(x, mu, prec):
    """``(x - mu_i)^T Sigma_i^-1 (x - mu_i)``: x ``(B, N)``, mu ``(M, N)``, prec
    ``(M, N, N)`` -> ``(B, M)``."""
    d = (x[:, None, :] - mu[None]).transpose(0, 1)  # (M, B, N)
    # prec is symmetric; a negative value is rounding in a near-singular precision
    return (d * (d @ prec)).sum(-1).transpose(0, 1).clamp(min=0.0)


def log_gaussian(x, mu, prec, logdet_cov, alive, maha=None):
    """``log G_i(x)``, ``(B, M)``; -inf for dead units. ``maha``: the precomputed
    :func:`mahalanobis_sq`, when the caller needs it too."""
    n = x.shape[-1]
    if maha is None:
        maha = mahalanobis_sq(x, mu, prec)
    lg = -0.5 * (n * math.log(2 * math.pi) + logdet_cov[None] + maha)
    return lg.masked_fill(~alive[None], float("-inf"))


def normalized_activations(x, mu, prec, logdet_cov, alive):
    """``N_i(x)``, ``(B, M)``, rows summing to one."""
    return torch.softmax(log_gaussian(x, mu, prec, logdet_cov, alive), dim=-1)


def unit_outputs(x, w, origin=None):
    """``q_i(x) = W~_i (x - o_i, 1)``: x ``(B, N)``, w ``(M, D, N + 1)``, origin ``(M, N)``
    -> ``(B, M, D)``."""
    if origin is None:
        return (augment(x) @ w.reshape(-1, w.shape[-1]).T).reshape(len(x), *w.shape[:2])
    lin = torch.einsum("bmn,mdn->bmd", x[:, None, :] - origin[None], w[..., :-1])
    return lin + w[None, :, :, -1]


Q_LIMIT = 1e150  # as cpgrl.ngnet.kernels.Q_LIMIT


def _usable(lg, q):
    """``lg`` with -inf where a unit's output reaches ``Q_LIMIT`` at x (its square would
    overflow: the unit takes no part there)."""
    return lg.masked_fill(~(q.abs() < Q_LIMIT).all(-1), float("-inf"))


def predict(x, mu, prec, logdet_cov, w, alive, origin=None):
    """The NGnet output ``y(x)``, ``(B, D)``."""
    q = unit_outputs(x, w, origin)
    act = torch.softmax(_usable(log_gaussian(x, mu, prec, logdet_cov, alive), q), dim=-1)
    return (act[:, None, :] @ torch.where(q.abs() < Q_LIMIT, q, 0.0))[:, 0]


def log_joint(x, y, mu, prec, logdet_cov, w, sigma2, alive, lg=None, q=None, origin=None):
    """``log P(x, y, i) = log(1/M) + log G_i(x) + log N(y; q_i(x), sigma_i^2 I)``,
    ``(B, M)``, with M the number of live units. ``lg`` (:func:`log_gaussian`) and ``q``
    (:func:`unit_outputs`) may be passed in when already computed."""
    d = y.shape[-1]
    q = unit_outputs(x, w, origin) if q is None else q
    lg = _usable(log_gaussian(x, mu, prec, logdet_cov, alive) if lg is None else lg, q)
    err = ((y[:, None, :] - q) ** 2).sum(-1)  # (B, M)
    log_y = -0.5 * (d * torch.log(2 * math.pi * sigma2)[None] + err / sigma2[None])
    m = alive.sum().clamp(min=1)
    return lg + log_y - torch.log(m.to(x.dtype))


def posterior(x, y, mu, prec, logdet_cov, w, sigma2, alive, lg=None, q=None, origin=None):
    """E-step responsibilities ``P_i = P(i | x, y)`` ``(B, M)`` and ``log P(x, y)`` ``(B,)``."""
    lj = log_joint(x, y, mu, prec, logdet_cov, w, sigma2, alive, lg, q, origin)
    log_px = torch.logsumexp(lj, dim=-1)
    return torch.exp(lj - log_px[:, None]), log_px


def grad_input(x, mu, prec, logdet_cov, w, alive, origin=None):
    """Analytic ``dy/dx`` for a scalar output (D = 1), ``(B, N)`` (the spec's 4.3):

    dQ/dz = sum_i N_i(z) [ W_i^T - (q_i(z) - Q(z)) Sigma_i^-1 (z - mu_i) ]
    """
    q = unit_outputs(x, w, origin)  # (B, M, 1)
    d = (x[:, None, :] - mu[None]).transpose(0, 1)  # (M, B, N)
    d_prec = d @ prec  # Sigma^-1 (x - mu), (M, B, N); prec is symmetric
    # the Mahalanobis distances from the same product (mahalanobis_sq's formula)
    maha = (d * d_prec).sum(-1).transpose(0, 1).clamp(min=0.0)
    lg = log_gaussian(x, mu, prec, logdet_cov, alive, maha=maha)
    act = torch.softmax(_usable(lg, q), dim=-1)
    q = torch.where(q.abs() < Q_LIMIT, q, 0.0)[..., 0]  # (B, M)
    big_q = (act * q).sum(-1, keepdim=True)
    pd = d_prec.transpose(0, 1)  # (B, M, N)
    lin = w[:, 0, :-1]  # (M, N)
    return (act[:, None, :] @ (lin[None] - (q - big_q)[..., None] * pd))[:, 0]
