"""On-line EM for the NGnet (Sato & Ishii 2000, section 3), with unit production and
deletion (section 5) and the regularisation for near-singular inputs.

Per sample (x, y), with P_i the E-step responsibilities:

    <<f>>_i(t) = (1 - eta(t)) <<f>>_i(t-1) + eta(t) f(x, y) P_i            (eq. 23)
    eta(t)     = 1 / (1 + lambda(t) / eta(t-1))                            (eq. 24)

The input second moments are kept as ``C_i = <<x~ x~^T>>_i`` plus the ridge
``alpha <<max(|x - mu_i|^2 / N, var_floor)>>_i`` on the x block, so that
``Sigma_i = C_i[:N,:N] / <<1>>_i - mu_i mu_i^T`` is regularised as
``Sigma_i + alpha max(tr Sigma_i / N, var_floor) I``. Two M-step solvers read the same
statistics: ``"recursive"`` keeps ``L_i = C_i^-1`` by Sherman-Morrison (one rank-one
update per sample, O(M N^2)) and the regressors by the recursive least-squares step;
every ``ridge_every`` samples ``L_i`` is re-factorised exactly from ``C_i`` (a batched
Cholesky, which folds in the ridge accumulated since and resets the rounding drift of
the rank-one updates). ``"direct"`` solves with a batched Cholesky factorisation of
``C_i`` at every update, O(M N^3).

**Numerical safety.** Unit ``i``'s statistics are about its own origin ``o_i`` (where it
was created): ``x~ = (x - o_i, 1)``. The model is the paper's (the bias absorbs the
shift), but ``C_i`` stays as well conditioned as the unit's spread allows, wherever the
inputs lie (about the world origin, inputs at 1e6 make ``C_i`` singular in float64). The
absolute ``var_floor`` keeps ``Sigma_i`` regular when a unit's samples collapse onto one
point (the same sample repeated under forgetting). And an update is all or nothing
(:func:`transaction`): any error, or a state that is not finite after it, restores every
buffer bitwise and raises.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch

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
_BUFFERS = ("alive", "age", "low_count", "t", "eta", "s1", "sx", "c", "l", "logdet_c", "b",
            "syy", "pending", "origin", "mu", "prec", "logdet_cov", "w", "sigma2")  # fmt: skip
_VIEWS = (*_BUFFERS, "init_width")


class NGnetUpdateError(ValueError):
    """An on-line EM step failed (or left a non-finite state); the net is unchanged."""


@contextlib.contextmanager
def transaction(net):
    """All or nothing: on any exception inside, or a non-finite state at the end, every
    buffer is restored to its value on entry (bitwise) and :class:`NGnetUpdateError` is
    raised (chained to the cause). Nested transactions join the outermost one."""
    if net.__dict__.get("_in_transaction"):
        yield
        return
    v = _views(net)
    snap = net.__dict__.get("_snapshot")
    if snap is None or any(snap[k].shape != v[k].shape for k in _BUFFERS):
        snap = {k: np.empty_like(v[k]) for k in _BUFFERS}
        net.__dict__["_snapshot"] = snap
    for k in _BUFFERS:
        np.copyto(snap[k], v[k])
    net.__dict__["_in_transaction"] = True
    try:
        yield
        if not _state_ok(net):
            raise FloatingPointError("the statistics of a unit are no longer finite")
    except Exception as err:
        v = _views(net)
        for k in _BUFFERS:
            np.copyto(v[k], snap[k])
        if isinstance(err, NGnetUpdateError):
            raise
        raise NGnetUpdateError(
            f"NGnet update failed ({type(err).__name__}: {err}); the state is left unchanged"
        ) from err
    finally:
        net.__dict__["_in_transaction"] = False


def _state_ok(net) -> bool:
    v = _views(net)
    return bool(kernels.state_ok(v["alive"], v["s1"], v["sx"], v["l"], v["b"], v["w"], v["syy"],
                                 v["logdet_c"], v["mu"], v["prec"], v["logdet_cov"], v["sigma2"]))  # fmt: skip


def _derive(net) -> None:
    """M-step read-out of the statistics: mu, Sigma^-1, log|Sigma|, sigma^2."""
    v = _views(net)
    kernels.derive(
        v["alive"], v["s1"], v["sx"], v["l"], v["b"], v["w"], v["syy"], v["logdet_c"],
        v["origin"], v["mu"], v["prec"], v["logdet_cov"], v["sigma2"], net.config.sigma2_floor,
    )  # fmt: skip


def add_unit(net, x, y, weight: float) -> int:
    """Create a unit at ``(x, y)`` with statistics of weight ``weight`` (what production
    does), outside the on-line EM (to build a net by hand). Returns its index."""
    x, y = net.check_sample(x, y)
    if net.n_units >= net.capacity:
        raise ValueError(f"the net is at its capacity of {net.capacity} units")
    v = _views(net)
    i = kernels.produce(x.numpy(), y.numpy(), weight, v["init_width"], step_config(net),
                        v["alive"], v["age"], v["low_count"], v["s1"], v["sx"], v["c"], v["l"],
                        v["logdet_c"], v["b"], v["syy"], v["pending"], v["origin"], v["w"], -1,
                        v["prec"], v["logdet_cov"])  # fmt: skip
    _derive(net)
    return int(i)


_SCHEDULES = {"constant": 0.0, "inverse_linear": 1.0, "annealed": 2.0}
_FAILURES = {
    kernels.ESTEP_NOT_FINITE: "the E-step is not finite",
    kernels.UNEXPLAINED_AT_CAPACITY: "no unit gives the sample a finite density and the net "
                                     "is at its capacity",
    kernels.NOT_POSITIVE_DEFINITE: "a unit's second-moment matrix is not positive definite",
    kernels.TARGET_NOT_FINITE: "a target is not finite (the net's prediction overflowed)",
}  # fmt: skip


def step_config(net) -> np.ndarray:
    """The ``cfg`` array of :func:`kernels.em_step` for the net's config (cached)."""
    cached = net.__dict__.get("_step_cfg")
    if cached is not None and cached[0] is net.config:
        return cached[1]
    c = net.config
    k = kernels
    cfg = np.zeros(k.N_CFG)
    cfg[[k.C_SCHEDULE, k.C_LAM, k.C_A, k.C_C, k.C_LAM_START, k.C_TAU]] = (
        _SCHEDULES[c.schedule], c.lam, c.a, c.c, c.lam_start, c.tau)  # fmt: skip
    cfg[[k.C_ALPHA, k.C_VAR_FLOOR, k.C_RIDGE_EVERY]] = (c.alpha, c.var_floor, c.ridge_every)
    cfg[[k.C_SIGMA2_INIT, k.C_SIGMA2_FLOOR, k.C_NEW_WEIGHT]] = (c.sigma2_init, c.sigma2_floor,
                                                                c.new_unit_weight)  # fmt: skip
    cfg[[k.C_PRODUCE_DISTANCE, k.C_PRODUCE_ERROR]] = (c.produce_distance, c.produce_error)
    cfg[[k.C_DELETE_THRESHOLD, k.C_DELETE_PATIENCE]] = (c.delete_threshold, c.delete_patience)
    cfg[[k.C_MAX_UNITS, k.C_RECURSIVE]] = (c.max_units, float(c.solver == "recursive"))
    cfg[k.C_PRODUCTION] = float(c.production == "neighbour")
    net.__dict__["_step_cfg"] = (c, cfg)
    return cfg


def _state(net) -> tuple:
    """The kernels' view of the net: the buffers in :func:`kernels.em_step`'s order."""
    v = _views(net)
    return (v["t"].reshape(1), v["eta"].reshape(1), v["alive"], v["age"], v["low_count"],
            v["s1"], v["sx"], v["c"], v["l"], v["logdet_c"], v["b"], v["syy"], v["pending"],
            v["origin"], v["mu"], v["prec"], v["logdet_cov"], v["w"], v["sigma2"])  # fmt: skip


@torch.no_grad()
def update(net, x: torch.Tensor, y: torch.Tensor, atomic: bool = True) -> dict:
    """One on-line EM step on the sample ``(x, y)`` (shapes ``(N,)`` and ``(D,)``):
    eta(t), the E-step, unit production or the statistics' update (Sherman-Morrison,
    recursive least squares, the periodic exact re-factorisation), the M-step read-out,
    unit deletion (:func:`kernels.em_step`, one compiled call).

    The input is validated before anything changes: a wrong width, a non-finite value or
    one whose square overflows raises ``ValueError``. The step is all or nothing
    (:func:`transaction`, unless the caller holds one: ``atomic=False``): on any failure
    every buffer, the sample count and eta included, is as it was, and
    :class:`NGnetUpdateError` is raised.

    Returns:
        diagnostics: ``log_likelihood`` (log P(x, y) before the step), ``eta``, ``units``,
        ``produced`` (0/1), ``deleted`` (count), ``max_responsibility``, ``error``
        (|y - y_hat(x)| before the step).
    """
    x, y = net.check_sample(x, y)
    if not atomic:
        return _update(net, x, y)
    with transaction(net):
        return _update(net, x, y)


def _update(net, x, y) -> dict:
    m = net.capacity
    diag = np.empty(6)
    status = kernels.em_step(
        x.numpy(), y.numpy(), _views(net)["init_width"], step_config(net), *_state(net),
        np.empty(m), np.empty(m), np.empty((net.in_dim + 1, net.in_dim + 1)), diag,
    )  # fmt: skip
    if status != kernels.OK:
        raise FloatingPointError(_FAILURES[status])
    return {"log_likelihood": float(diag[0]), "max_responsibility": float(diag[1]),
            "error": float(diag[2]), "produced": int(diag[3]), "deleted": int(diag[4]),
            "eta": float(diag[5]), "units": net.n_units}  # fmt: skip


@torch.no_grad()
def td_pass(net, z: torch.Tensor, r: torch.Tensor, z_last: torch.Tensor | None, gamma: float,
            nstep: int) -> dict:  # fmt: skip
    """On-line EM over an episode towards the n-step targets (:func:`kernels.td_pass`, one
    compiled call), all or nothing. ``z`` ``(T, N)``, ``r`` ``(T,)``; ``z_last``: the
    input after the last step to bootstrap from (None: the episode ended terminal).

    Returns:
        ``errors`` (T,) (|target - Q| before each step), ``produced``, ``deleted``.
    """
    z = torch.as_tensor(z, dtype=net.mu.dtype).reshape(-1, net.in_dim).contiguous()
    r = torch.as_tensor(r, dtype=net.mu.dtype).reshape(-1).contiguous()
    if net.out_dim != 1 or len(r) != len(z):
        raise ValueError(
            f"td_pass needs a scalar net and one reward per input ({len(r)} vs {len(z)})"
        )
    for x in (z, r) + (() if z_last is None else (z_last,)):
        if not (torch.isfinite(x).all() and math.isfinite(float((x.double() ** 2).sum()))):
            raise ValueError("td_pass: inputs or rewards non-finite or overflowing; the state "
                             "is left unchanged")  # fmt: skip
    last = (torch.zeros(net.in_dim, dtype=z.dtype) if z_last is None
            else torch.as_tensor(z_last, dtype=z.dtype).reshape(-1).contiguous())  # fmt: skip
    errors = np.full(len(z), np.nan)
    counts = np.zeros(2)
    with transaction(net):
        t, status = kernels.td_pass(
            z.numpy(), r.numpy(), last.numpy(), z_last is not None, float(gamma), int(nstep),
            _views(net)["init_width"], step_config(net), *_state(net), errors, counts,
        )  # fmt: skip
        if status != kernels.OK:
            raise FloatingPointError(f"at step {t}: {_FAILURES[status]}")
    return {"errors": errors, "produced": int(counts[0]), "deleted": int(counts[1])}


def _views(net) -> dict:
    """Numpy views (shared memory) of the buffers the compiled kernels update in place,
    cached on the net while each buffer's storage is where its view points
    (``load_state_dict`` copies into the buffers; ``net.to(...)``, a deep copy or
    unpickling give new storage, and the views are rebuilt)."""
    bufs = net._buffers
    cache = net.__dict__.get("_numpy_views")
    if cache is not None and all(bufs[k].data_ptr() == a for k, a in cache[0].items()):
        return cache[1]
    views = {k: bufs[k].numpy() for k in _VIEWS}
    net.__dict__["_numpy_views"] = ({k: v.ctypes.data for k, v in views.items()}, views)
    return views
