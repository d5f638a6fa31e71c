"""On-line EM for the NGnet (Sato & Ishii 2000, section 3), with unit production and
deletion (section 5) and the regularisation for near-singular inputs.

Per sample (x, y), with P_i the E-step responsibilities:

    <<f>>_i(t) = (1 - eta(t)) <<f>>_i(t-1) + eta(t) f(x, y) P_i            (eq. 23)
    eta(t)     = 1 / (1 + lambda(t) / eta(t-1))                            (eq. 24)

The input second moments are kept as ``C_i = <<x~ x~^T>>_i`` plus the ridge
``alpha <<|x - mu_i|^2 / N>>_i`` on the x block, so that
``Sigma_i = C_i[:N,:N] / <<1>>_i - mu_i mu_i^T`` is regularised as
``Sigma_i + alpha (tr Sigma_i / N) I``. Two M-step solvers read the same statistics:
``"recursive"`` keeps ``L_i = C_i^-1`` by Sherman-Morrison (one rank-one update per
sample, O(M N^2)) and the regressors by the recursive least-squares step; the ridge is
folded into ``L_i`` by one rank-N Woodbury update every ``ridge_every`` samples (exact
then; ``ridge_every = 1`` is exact always). ``"direct"`` solves with a batched Cholesky
factorisation of ``C_i`` at every update, O(M N^3).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from cpgrl.ngnet import functional as F
from cpgrl.ngnet import kernels


# ---------------------------------------------------------------------- eta schedules
def next_eta(eta_prev: float, lam: float) -> float:
    """``eta(t) = 1 / (1 + lambda(t) / eta(t-1))`` (Sato & Ishii 2000, eq. 24)."""
    return 1.0 / (1.0 + lam / eta_prev)


def schedule_lambda(
    t: int, kind: str, lam: float, a: float, c: float, lam_start: float, tau: float
) -> float:
    """``lambda(t)`` (t >= 2) of a named schedule.

    * ``"constant"``: ``lambda``; eta(t) -> 1 - lambda (lambda = 1: eta(t) = 1/t).
    * ``"inverse_linear"``: ``1 - (1 - a) / (a (t - 1) + c)``, which with
      ``1/eta(1) = a + c`` gives exactly ``eta(t) = 1 / (a t + c)``.
    * ``"annealed"``: from ``lam_start`` to ``lambda`` with time constant ``tau`` samples,
      ``lambda - (lambda - lam_start) exp(-t / tau)``: fast forgetting first, then a
      constant memory of ``1/(1 - lambda)`` (the RL setting of the spec's 4.4).
    """
    if kind == "constant":
        return lam
    if kind == "inverse_linear":
        return 1.0 - (1.0 - a) / (a * (t - 1) + c)
    if kind == "annealed":
        return lam - (lam - lam_start) * math.exp(-t / tau)
    raise ValueError(f"unknown eta schedule {kind!r}; choose constant, inverse_linear or annealed")


def first_eta(kind: str, a: float, c: float) -> float:
    """``eta(1)``: 1 (the first sample is the whole mean) or ``1/(a + c)``."""
    return 1.0 / (a + c) if kind == "inverse_linear" else 1.0


def eta_sequence(
    n: int,
    kind: str = "constant",
    lam: float = 1.0,
    a: float = 1.0,
    c: float = 0.0,
    lam_start: float = 0.9,
    tau: float = 1000.0,
) -> list[float]:
    """``[eta(1), ..., eta(n)]`` of a schedule (for tests and plots)."""  # fmt: skip
    etas = [first_eta(kind, a, c)]
    for t in range(2, n + 1):
        etas.append(next_eta(etas[-1], schedule_lambda(t, kind, lam, a, c, lam_start, tau)))
    return etas[:n]


# ---------------------------------------------------------------------- the update
def _derive(net) -> None:
    """M-step read-out of the statistics: mu, Sigma^-1, log|Sigma|, W~, sigma^2."""
    if net.config.solver == "direct":
        chol, info = torch.linalg.cholesky_ex(net.c)
        bad = (info != 0) & net.alive
        if bad.any():  # an ill-conditioned unit: keep its previous inverse
            chol = torch.where(bad[:, None, None], torch.linalg.cholesky(net.l.inverse()), chol)
        net.l.copy_(torch.cholesky_inverse(chol))
        net.logdet_c.copy_(2 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1))
        torch.bmm(net.b, net.l, out=net.w)
    v = _views(net)
    kernels.derive(
        v["alive"], v["s1"], v["sx"], v["l"], v["b"], v["w"], v["syy"], v["logdet_c"],
        v["mu"], v["prec"], v["logdet_cov"], v["sigma2"], net.config.sigma2_floor,
    )  # fmt: skip


def _produce(net, x, y, eta: float) -> int:
    """Create a unit at (x, y): mu = x, Sigma = diag(chi^2), W~ = (0, y), sigma^2 = sigma0^2,
    with statistics of weight ``eta`` consistent with those values. Returns its index."""
    free = torch.nonzero(~net.alive).flatten()
    i = int(free[0])
    cfg = net.config
    n, k = net.in_dim, net.in_dim + 1
    w0 = max(eta * cfg.new_unit_weight, 1e-12)
    xt = F.augment(x[None])[0]
    cov = torch.diag(net.init_width**2)
    c = torch.zeros(k, k, dtype=x.dtype)
    c[:n, :n] = cov + torch.outer(x, x)
    c[:n, n] = c[n, :n] = x
    c[n, n] = 1.0
    wt = torch.zeros(net.out_dim, k, dtype=x.dtype)
    wt[:, n] = y
    net.s1[i] = w0
    net.sx[i] = w0 * x
    net.c[i] = w0 * c
    net.l[i] = torch.linalg.inv(net.c[i])
    net.logdet_c[i] = torch.linalg.slogdet(net.c[i])[1]
    net.b[i] = w0 * y[:, None] * xt[None, :]
    net.syy[i] = w0 * ((y**2).sum() + net.out_dim * cfg.sigma2_init)
    net.pending[i] = 0.0
    net.w[i] = wt
    net.alive[i] = True
    net.age[i] = 0
    net.low_count[i] = 0
    return i


@torch.no_grad()
def update(net, x: torch.Tensor, y: torch.Tensor) -> dict:
    """One on-line EM step on the sample ``(x, y)`` (shapes ``(N,)`` and ``(D,)``).

    The input is validated before anything changes: a wrong width or a non-finite
    value raises ``ValueError`` and leaves the state as it was.

    Returns:
        diagnostics: ``log_likelihood`` (log P(x, y) before the step), ``eta``, ``units``,
        ``produced`` (0/1), ``deleted`` (count), ``max_responsibility``, ``error``
        (|y - y_hat(x)| before the step).
    """
    cfg = net.config
    x, y = net.check_sample(x, y)
    # --- learning rate
    t = int(net.t) + 1
    if t == 1:
        eta = first_eta(cfg.schedule, cfg.a, cfg.c)
    else:
        lam = schedule_lambda(t, cfg.schedule, cfg.lam, cfg.a, cfg.c, cfg.lam_start, cfg.tau)
        eta = next_eta(float(net.eta), lam)
    net.t.fill_(t)
    net.eta.fill_(eta)
    diag = {"eta": eta, "produced": 0, "deleted": 0}
    alive = net.alive
    n_alive = int(alive.sum())
    if n_alive == 0:
        _produce(net, x, y, eta)
        _derive(net)
        diag.update(log_likelihood=float("nan"), units=1, produced=1, max_responsibility=1.0,
                    error=float("nan"))  # fmt: skip
        return diag
    v = _views(net)
    xn, yn = x.numpy(), y.numpy()
    # --- E-step with the current parameters (compiled: cpgrl.ngnet.kernels)
    p = np.empty(net.capacity, dtype=xn.dtype)
    maha = np.empty(net.capacity, dtype=xn.dtype)
    log_px, p_max, err = kernels.estep(
        xn, yn, v["mu"], v["prec"], v["logdet_cov"], v["w"], v["sigma2"], v["alive"], p, maha
    )
    diag.update(log_likelihood=log_px, max_responsibility=p_max, error=err)
    # --- unit production: a sample no unit explains
    if (
        math.sqrt(maha.min() / net.in_dim) > cfg.produce_distance
        and err > cfg.produce_error
        and n_alive < cfg.max_units
    ):
        _produce(net, x, y, eta)
        diag["produced"] = 1
    else:
        # eta(1) = 1 only ever meets an empty net (the first sample makes the first unit);
        # units that exist before that (e.g. loaded) get at most half the weight
        kernels.accumulate(
            xn, yn, p, min(eta, 0.5), cfg.alpha, cfg.solver == "recursive", v["alive"],
            v["mu"], v["s1"], v["sx"], v["c"], v["b"], v["syy"], v["l"], v["w"],
            v["logdet_c"], v["pending"],
        )  # fmt: skip
        if cfg.solver == "recursive" and cfg.alpha > 0 and t % cfg.ridge_every == 0:
            apply_ridge(net)
    # --- M-step
    _derive(net)
    # --- unit deletion: <<1>> below threshold for longer than the memory
    patience = cfg.delete_patience
    kills = kernels.deletion_candidates(
        v["alive"], v["s1"], v["low_count"], v["age"], cfg.delete_threshold, patience
    )
    if kills and n_alive - kills >= 1:
        kill = net.alive & (net.low_count > patience) & (net.age > patience)
        net.alive[kill] = False
        net.reset_units(kill)
        diag["deleted"] = kills
        _derive(net)
    v["age"] += v["alive"]
    diag["units"] = int(v["alive"].sum())
    return diag


_BUFFERS = ("alive", "age", "low_count", "s1", "sx", "c", "l", "logdet_c", "b", "syy",
            "pending", "mu", "prec", "logdet_cov", "w", "sigma2")  # fmt: skip


def _views(net) -> dict:
    """Numpy views (shared memory) of the buffers the compiled kernels update in place,
    cached on the net while each buffer's storage is where its view points
    (``load_state_dict`` copies into the buffers; ``net.to(...)``, a deep copy or
    unpickling give new storage, and the views are rebuilt)."""
    bufs = net._buffers
    cache = net.__dict__.get("_numpy_views")
    if cache is not None and all(bufs[k].data_ptr() == a for k, a in cache[0].items()):
        return cache[1]
    views = {k: bufs[k].numpy() for k in _BUFFERS}
    net.__dict__["_numpy_views"] = ({k: v.ctypes.data for k, v in views.items()}, views)
    return views


def apply_ridge(net) -> None:
    """Fold the pending ridge ``R_i E_N`` into ``L_i`` by Woodbury (rank N), then make the
    regressors exact, ``W~_i = <<y x~^T>>_i L_i``."""
    n = net.in_dim
    sel = net.alive & (net.pending > 0)
    if not sel.any():
        return
    l = net.l[sel]
    r = net.pending[sel]
    # L' = L - r L U (I + r U^T L U)^-1 U^T L, stable for small r
    s = torch.eye(n, dtype=l.dtype) + r[:, None, None] * l[:, :n, :n]
    chol = torch.linalg.cholesky(0.5 * (s + s.transpose(-1, -2)))
    top = l[:, :n, :]  # (m, N, K) = U^T L
    l_new = l - r[:, None, None] * (top.transpose(-1, -2) @ torch.cholesky_solve(top, chol))
    net.l[sel] = 0.5 * (l_new + l_new.transpose(-1, -2))
    net.logdet_c[sel] += 2 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    net.w[sel] = net.b[sel] @ net.l[sel]
    net.pending[sel] = 0.0
