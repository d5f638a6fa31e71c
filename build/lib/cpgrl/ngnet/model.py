"""The normalized Gaussian network as a torch module of buffers (like BatchNorm).

State is buffers only, with fixed capacity and an alive mask (so updates stay
vectorised over units); ``forward`` has no side effect and is differentiable in its
input; learning is the explicit :meth:`NGnet.update` (on-line EM, no gradients).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from cpgrl.ngnet import functional as F
from cpgrl.ngnet import kernels, online_em
from cpgrl.validation import check_choice, check_float, check_int


@dataclass
class NGnetConfig:
    """Size and learning rule of an NGnet (Sato & Ishii 2000).

    Args:
        max_units: capacity M (memory and time per update stay bounded).
        solver: ``"recursive"`` (Sherman-Morrison, O(M N^2) per sample plus N rank-one
            updates for the ridge) or ``"direct"`` (batched Cholesky, O(M N^3)).
        schedule: eta schedule, ``"constant"`` (lambda), ``"inverse_linear"``
            (eta = 1/(a t + c)) or ``"annealed"`` (lam_start -> lam with time constant tau).
        lam, a, c, lam_start, tau: schedule constants.
        alpha: ridge for near-singular inputs, Sigma + alpha (tr Sigma / N) I.
        var_floor: absolute floor of the ridge's variance term, so that
            ``Sigma + alpha max(tr Sigma / N, var_floor) I`` stays regular where the samples
            of a unit collapse onto one point (the same sample repeated); in the units of
            the inputs squared.
        ridge_every: the recursive solver folds the ridge into its inverse every this
            many samples (1: exact at every step; larger: cheaper, exact at those steps).
        init_width: chi, the initial standard deviation of a new unit on every input
            dimension (a scalar; scale the inputs to make it fit every dimension).
        sigma2_init: sigma_0^2 of a new unit; sigma2_floor: floor of sigma_i^2.
        new_unit_weight: a new unit's statistics weigh ``eta * new_unit_weight``.
        production: a new unit's covariance: ``"fixed"`` (``diag(init_width^2)``, Sato &
            Ishii's) or ``"neighbour"`` (that of the unit most responsible for the sample:
            widths learned along inputs that carry no signal are kept, see
            ``docs/ngnet.md``).
        produce_distance: produce a unit only if x is further than this many standard
            deviations (normalised Mahalanobis distance sqrt(d^2/N)) from every unit ...
        produce_error: ... and the output error |y - y_hat| exceeds this.
        delete_threshold: a unit whose <<1>> stays below ``delete_threshold / M_alive``
        delete_patience: for more than this many samples (and is older) is deleted.
        dtype: ``"float64"`` (default: the recursive inverse needs it) or ``"float32"``.
    """

    max_units: int = 100
    solver: str = "recursive"
    schedule: str = "constant"
    lam: float = 1.0
    a: float = 1.0
    c: float = 0.0
    lam_start: float = 0.9
    tau: float = 1000.0
    alpha: float = 0.1
    var_floor: float = 1e-4
    ridge_every: int = 10
    init_width: float = 0.2
    sigma2_init: float = 0.01
    sigma2_floor: float = 1e-4
    new_unit_weight: float = 1.0
    production: str = "fixed"
    produce_distance: float = 1.0
    produce_error: float = 0.25
    delete_threshold: float = 0.01
    delete_patience: int = 1000
    dtype: str = "float64"

    def __post_init__(self):
        p = "ngnet."
        check_int(p + "max_units", self.max_units, 1)
        check_choice(p + "solver", self.solver, ("recursive", "direct"))
        check_choice(p + "schedule", self.schedule, ("constant", "inverse_linear", "annealed"))
        check_float(p + "lam", self.lam, 0.0, 1.0, lo_open=True)
        check_float(p + "lam_start", self.lam_start, 0.0, 1.0, lo_open=True)
        check_float(p + "a", self.a, 0.0, lo_open=True)
        check_float(p + "c", self.c, 0.0)
        check_float(p + "tau", self.tau, 0.0, lo_open=True)
        check_float(p + "alpha", self.alpha, 0.0)
        check_float(p + "var_floor", self.var_floor, 0.0)
        check_int(p + "ridge_every", self.ridge_every, 1)
        check_float(p + "init_width", self.init_width, 0.0, lo_open=True)
        check_float(p + "sigma2_init", self.sigma2_init, 0.0, lo_open=True)
        check_float(p + "sigma2_floor", self.sigma2_floor, 0.0, lo_open=True)
        check_float(p + "new_unit_weight", self.new_unit_weight, 0.0, lo_open=True)
        check_choice(p + "production", self.production, ("fixed", "neighbour"))
        check_float(p + "produce_distance", self.produce_distance, 0.0, allow_inf=True)
        check_float(p + "produce_error", self.produce_error, 0.0, allow_inf=True)
        check_float(p + "delete_threshold", self.delete_threshold, 0.0)
        check_int(p + "delete_patience", self.delete_patience, 0)
        check_choice(p + "dtype", self.dtype, ("float64", "float32"))


class NGnet(nn.Module):
    """Normalized Gaussian network ``R^N -> R^D`` trained by on-line EM.

    Args:
        in_dim: N; out_dim: D; config: :class:`NGnetConfig`.

    Example:
        >>> net = NGnet(2, 1)
        >>> for x, y in samples:
        ...     net.update(x, y)
        >>> y_hat = net(torch.zeros(5, 2))
    """

    def __init__(self, in_dim: int, out_dim: int = 1, config: NGnetConfig | None = None):
        super().__init__()
        self.config = config or NGnetConfig()
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)
        m, n, d, k = self.config.max_units, self.in_dim, self.out_dim, self.in_dim + 1
        dt = getattr(torch, self.config.dtype)

        def buf(name, *shape, dtype=dt):
            self.register_buffer(name, torch.zeros(shape, dtype=dtype))

        buf("alive", m, dtype=torch.bool)  # (M,) unit in use
        buf("age", m, dtype=torch.long)  # (M,) samples since creation
        buf("low_count", m, dtype=torch.long)  # (M,) samples with <<1>> below threshold
        buf("t", dtype=torch.long)  # () samples seen
        buf("eta")  # () current learning rate
        buf("s1", m)  # (M,) <<1>>
        buf("sx", m, n)  # (M, N) <<x - o>>
        buf("c", m, k, k)  # (M, K, K) <<x~ x~^T>> + ridge, x~ = (x - o, 1)
        buf("l", m, k, k)  # (M, K, K) its inverse (recursive solver)
        buf("logdet_c", m)  # (M,) log|C|
        buf("b", m, d, k)  # (M, D, K) <<y x~^T>>
        buf("syy", m)  # (M,) <<|y|^2>>
        buf("pending", m)  # (M,) ridge in C not yet folded into L (recursive solver)
        buf("origin", m, n)  # (M, N) where each unit was created: its statistics are about it
        buf("mu", m, n)  # (M, N) centres
        buf("prec", m, n, n)  # (M, N, N) Sigma^-1
        buf("logdet_cov", m)  # (M,) log|Sigma|
        buf("w", m, d, k)  # (M, D, K) linear regressors W~ = (W, b): q = W (x - o) + b
        buf("sigma2", m)  # (M,) output variances
        self.register_buffer(
            "init_width", torch.full((n,), float(self.config.init_width), dtype=dt)
        )
        self.reset_units(torch.ones(m, dtype=torch.bool))

    @torch.no_grad()
    def reset_units(self, mask: torch.Tensor) -> None:
        """Blank the units in ``mask``: identity second moments (so batched solves stay
        regular), zero weights and regressors."""
        n, k, dt = self.in_dim, self.in_dim + 1, self.mu.dtype
        for name in (
            "s1",
            "sx",
            "b",
            "syy",
            "pending",
            "mu",
            "origin",
            "w",
            "logdet_c",
            "logdet_cov",
            "age",
            "low_count",
        ):
            getattr(self, name)[mask] = 0
        self.c[mask] = torch.eye(k, dtype=dt)
        self.l[mask] = torch.eye(k, dtype=dt)
        self.prec[mask] = torch.eye(n, dtype=dt)
        self.sigma2[mask] = 1.0

    @property
    def capacity(self) -> int:
        return self.config.max_units

    @property
    def n_units(self) -> int:
        return int(self.alive.sum())

    def check_sample(self, x, y):
        """Validate one sample; returns it as ``(N,)``, ``(D,)`` tensors of the net's dtype."""
        x = torch.as_tensor(x, dtype=self.mu.dtype).reshape(-1)
        y = torch.as_tensor(y, dtype=self.mu.dtype).reshape(-1)
        if x.numel() != self.in_dim:
            raise ValueError(f"NGnet input must have {self.in_dim} entries, got {x.numel()}")
        if y.numel() != self.out_dim:
            raise ValueError(f"NGnet output must have {self.out_dim} entries, got {y.numel()}")
        if not (torch.isfinite(x).all() and torch.isfinite(y).all()):
            raise ValueError("NGnet sample has NaN or inf entries; the state is left unchanged")
        if not (math.isfinite(float(x @ x)) and math.isfinite(float(y @ y))):
            raise ValueError(
                f"NGnet sample too large: its square overflows (max |x| = {float(x.abs().max()):.3g}, "
                f"max |y| = {float(y.abs().max()):.3g}); scale the inputs. The state is left unchanged"
            )
        return x, y

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``y(x)`` for ``(..., N)`` inputs -> ``(..., D)``; no side effects."""
        if x.shape[-1] != self.in_dim:
            raise ValueError(
                f"NGnet input must have last dimension {self.in_dim}, got {tuple(x.shape)}"
            )
        if self.n_units == 0:
            raise RuntimeError("the NGnet has no units yet: call update() with a sample first")
        lead = x.shape[:-1]
        xf = x.reshape(-1, self.in_dim).to(self.mu.dtype)
        if (xf.requires_grad and torch.is_grad_enabled()) or xf.device.type != "cpu":
            # differentiable in x, or off the CPU: torch
            out = F.predict(
                xf, self.mu, self.prec, self.logdet_cov, self.w, self.alive, self.origin
            )
        else:  # the same formula, compiled (cpgrl.ngnet.kernels.predict)
            out = torch.empty(len(xf), self.out_dim, dtype=xf.dtype)
            v = online_em._views(self)
            kernels.predict(
                xf.detach().contiguous().numpy(), v["mu"], v["prec"], v["logdet_cov"],
                v["w"], v["origin"], v["alive"], out.numpy(),
            )  # fmt: skip
        return out.reshape(*lead, self.out_dim).to(x.dtype)

    def grad_input(self, x: torch.Tensor) -> torch.Tensor:
        """Analytic ``dy/dx`` (D = 1), ``(B, N)``: the spec's section 4.3."""
        xf = x.reshape(-1, self.in_dim).to(self.mu.dtype)
        return F.grad_input(
            xf, self.mu, self.prec, self.logdet_cov, self.w, self.alive, self.origin
        ).to(x.dtype)

    def update(self, x: torch.Tensor, y: torch.Tensor) -> dict:
        """One on-line EM step (no gradients); see :func:`online_em.update`."""
        return online_em.update(self, x, y)

    def update_many(self, xs: torch.Tensor, ys: torch.Tensor) -> dict:
        """On-line EM over the rows of ``xs`` ``(T, N)`` and ``ys`` ``(T, D)`` in order;
        validated whole first, and all or nothing: if any step fails, the state is
        restored to what it was before the first. Returns mean diagnostics."""
        xs = torch.as_tensor(xs, dtype=self.mu.dtype).reshape(-1, self.in_dim)
        ys = torch.as_tensor(ys, dtype=self.mu.dtype).reshape(len(xs), -1)
        if ys.shape[-1] != self.out_dim:
            raise ValueError(f"NGnet outputs must have {self.out_dim} columns, got {ys.shape[-1]}")
        if not (torch.isfinite(xs).all() and torch.isfinite(ys).all()):
            raise ValueError("NGnet samples have NaN or inf entries; the state is left unchanged")
        produced = deleted = 0
        errs = []
        with online_em.transaction(self):
            for x, y in zip(xs, ys):
                d = online_em.update(self, x, y, atomic=False)
                produced += d["produced"]
                deleted += d["deleted"]
                errs.append(d["error"])
        return {"produced": produced, "deleted": deleted, "units": self.n_units,
                "mean_error": float(torch.tensor(errs).nanmean()) if errs else float("nan")}  # fmt: skip
