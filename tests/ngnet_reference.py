"""The NGnet kernels' independent twins in plain torch: the oracle of
tests/test_ngnet.py's kernel tests (moved out of cpgrl/ngnet/online_em.py, where
nothing used them but the tests)."""

from __future__ import annotations

import math

import torch


def accumulate_reference(net, x, y, p, eta: float) -> dict:
    """The statistics step of :func:`kernels.accumulate` in plain torch, vectorised over
    units, from the net's current buffers; returns the new ``s1, sx, c, b, syy`` and, for
    the recursive solver, ``l, w, logdet_c, pending`` (the net is not changed). The
    kernel's independent twin, for the tests."""
    cfg = net.config
    live = net.alive
    wi = eta * torch.as_tensor(p, dtype=x.dtype) * live
    keep = 1.0 - eta
    xs = x[None] - net.origin  # (M, N)
    xt = torch.cat([xs, torch.ones(len(xs), 1, dtype=x.dtype)], -1)  # (M, K)
    dev = ((x[None] - net.mu) ** 2).sum(-1) / net.in_dim
    ridge = cfg.alpha * torch.clamp(dev, min=cfg.var_floor) * wi
    eye = torch.zeros(net.in_dim + 1, dtype=x.dtype)
    eye[:-1] = 1.0
    sel = lambda new, old: torch.where(live.reshape(-1, *[1] * (new.dim() - 1)), new, old)  # noqa: E731
    out = {
        "s1": sel(net.s1 * keep + wi, net.s1),
        "sx": sel(net.sx * keep + wi[:, None] * xs, net.sx),
        "c": sel(
            net.c * keep
            + wi[:, None, None] * xt[:, :, None] * xt[:, None, :]
            + ridge[:, None, None] * torch.diag(eye),
            net.c,
        ),  # fmt: skip
        "b": sel(net.b * keep + wi[:, None, None] * y[None, :, None] * xt[:, None, :], net.b),
        "syy": sel(net.syy * keep + wi * (y @ y), net.syy),
    }
    if cfg.solver == "recursive":
        s = wi / keep
        lx = (net.l @ xt[:, :, None])[..., 0]  # (M, K)
        denom = 1.0 + s * (lx * xt).sum(-1)
        l_new = (net.l - (s / denom)[:, None, None] * lx[:, :, None] * lx[:, None, :]) / keep
        resid = y[None] - (net.w @ xt[:, :, None])[..., 0]  # (M, D)
        w_new = net.w + (wi[:, None] * resid)[:, :, None] * (l_new @ xt[:, :, None])[:, None, :, 0]
        out.update(
            l=sel(l_new, net.l), w=sel(w_new, net.w),
            logdet_c=sel(net.logdet_c + (net.in_dim + 1) * math.log(keep) + torch.log(denom),
                         net.logdet_c),
            pending=sel(net.pending * keep + ridge, net.pending),
        )  # fmt: skip
    return out


def derive_reference(net) -> dict:
    """:func:`kernels.derive` in plain torch from the net's statistics: ``mu``, ``prec``,
    ``logdet_cov``, ``sigma2`` of the live units (the kernel's twin, for the tests)."""
    live = net.alive
    s1 = net.s1[live]
    n, k = net.in_dim, net.in_dim + 1
    mu = net.origin[live] + net.sx[live] / s1[:, None]
    prec = s1[:, None, None] * net.l[live][:, :n, :n]
    logdet_cov = net.logdet_c[live] - k * torch.log(s1)
    fit = (net.w[live] * net.b[live]).sum((-1, -2))
    sigma2 = torch.clamp((net.syy[live] - fit) / (net.out_dim * s1), min=net.config.sigma2_floor)
    return {"mu": mu, "prec": prec, "logdet_cov": logdet_cov, "sigma2": sigma2}
