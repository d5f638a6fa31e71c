"""The Matsuoka CPG of Taga's biped as a batched, differentiable torch module.

The module is a thin shell: constants are buffers (or parameters, when listed in
``learnable``), the math is :mod:`cpgrl.cpg.matsuoka`, and the state ``(u, v)`` is passed
in and out (in a tensordict under ``("cpg", "u")`` and ``("cpg", "v")``), never cached
on the module.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from cpgrl.cpg import matsuoka
from cpgrl.validation import check_choice, check_float

CPG_PARAMS = ("w", "tau", "tau_adapt", "beta", "u0")


@dataclass
class CPGConfig:
    """Constants of the basic CPG (spec ``docs/spec/taga_biped.md`` section 3; Taga's values).

    Args:
        u0: tonic drive ``I^bias`` (5.5 walks; the gait speeds up as it rises).
        beta: adaptation gain.
        tau_hip, tau_adapt_hip: time constants of hip neurons 1-4 (s).
        tau_distal, tau_adapt_distal: time constants of knee and ankle neurons 5-12 (s).
        w_mutual, w_hip_cross, w_hip_to_distal: connection weights.
        integrator: ``"euler"`` (explicit Euler at the physics step, the default: the body
            is integrated by PyBullet's semi-implicit Euler at that same step, and at 1 ms
            Euler is within 1e-3 of RK4 at 0.1 ms, see the tests) or ``"rk4"``.
        learnable: names from ``CPG_PARAMS`` to make ``nn.Parameter`` s.
    """

    u0: float = 5.5
    beta: float = 2.5
    tau_hip: float = 0.05
    tau_adapt_hip: float = 0.6
    tau_distal: float = 0.025
    tau_adapt_distal: float = 0.3
    w_mutual: float = -2.0
    w_hip_cross: float = -1.0
    w_hip_to_distal: float = -1.0
    integrator: str = "euler"
    learnable: list[str] = field(default_factory=list)

    def __post_init__(self):
        check_choice("cpg.integrator", self.integrator, ("euler", "rk4"))
        for name in ("tau_hip", "tau_adapt_hip", "tau_distal", "tau_adapt_distal"):
            check_float(f"cpg.{name}", getattr(self, name), 0.0, lo_open=True)
        check_float("cpg.beta", self.beta, 0.0)
        for name in ("u0", "w_mutual", "w_hip_cross", "w_hip_to_distal"):
            check_float(f"cpg.{name}", getattr(self, name))
        unknown = [n for n in self.learnable if n not in CPG_PARAMS]
        if unknown:
            raise ValueError(
                f"unknown learnable CPG parameters {unknown}; choose from {CPG_PARAMS}"
            )

    def check_step(self, dt: float) -> None:
        """Refuse a physics step at which the configured integrator is unstable.

        The fastest rate of the network is the spectral radius of its Jacobian with every
        neuron active (the linear regime: ``(-I + W)/tau`` on u, the adaptation loop
        through ``beta`` and ``tau'``); explicit Euler needs ``dt`` times it below 2, RK4
        below 2.78 (the stability bounds of the two methods on the real axis).

        Raises:
            ValueError: naming the time constants and the step.
        """
        w, tau, tau_adapt, beta, _ = self.arrays()
        n = len(tau)
        jac = np.block([[(w - np.eye(n)) / tau[:, None], -beta * np.diag(1.0 / tau)],
                        [np.diag(1.0 / tau_adapt), -np.diag(1.0 / tau_adapt)]])  # fmt: skip
        rate = float(np.abs(np.linalg.eigvals(jac)).max())
        bound = 2.0 if self.integrator == "euler" else 2.78
        if not dt * rate < bound:
            raise ValueError(
                f"cpg: {self.integrator} at the physics step {dt:g} s is unstable for these "
                f"time constants (step x fastest rate = {dt * rate:.3g}, must be < {bound}); "
                f"raise cpg.tau_hip / cpg.tau_distal (smallest tau {float(tau.min()):g} s), "
                f"bring the weights cpg.w_mutual={self.w_mutual:g} / cpg.w_hip_cross="
                f"{self.w_hip_cross:g} / cpg.w_hip_to_distal={self.w_hip_to_distal:g} or "
                f"cpg.beta={self.beta:g} towards Taga's (-2, -1, -1, 2.5), or lower env.physics.dt"
            )

    def arrays(self) -> tuple:
        """``(w, tau, tau_adapt, beta, u0)`` as numpy values, the argument order of
        :func:`cpgrl.cpg.matsuoka.derivatives`."""
        w = matsuoka.taga_weights(self.w_mutual, self.w_hip_cross, self.w_hip_to_distal)
        tau, tau_adapt = matsuoka.taga_time_constants(
            self.tau_hip, self.tau_adapt_hip, self.tau_distal, self.tau_adapt_distal
        )
        return w, tau, tau_adapt, float(self.beta), float(self.u0)


class MatsuokaCPG(nn.Module):
    """Taga's 12-neuron oscillator network; batched over leading dimensions.

    Args:
        config: :class:`CPGConfig`.
        dtype: dtype of the constants (float64 keeps them exact, e.g. to compare with the
            env's numpy integration).

    Example:
        >>> cpg = MatsuokaCPG(CPGConfig())
        >>> u, v = cpg.initial_state(batch=(8,))
        >>> u, v = cpg.step(u, v, drive=torch.zeros(8, 12), dt=1e-3)
    """

    def __init__(self, config: CPGConfig | None = None, dtype=torch.float32):
        super().__init__()
        self.config = config or CPGConfig()
        for name, value in zip(CPG_PARAMS, self.config.arrays()):
            tensor = torch.as_tensor(np.asarray(value), dtype=dtype)
            if name in self.config.learnable:
                self.register_parameter(name, nn.Parameter(tensor))
            else:
                self.register_buffer(name, tensor)

    def params(self) -> tuple:
        """``(w, tau, tau_adapt, beta, u0)`` as tensors (parameters or buffers)."""
        return tuple(getattr(self, n) for n in CPG_PARAMS)

    def initial_state(self, batch=(), dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """``u = v = 0`` (spec section 3), shape ``(*batch, 12)``."""
        z = torch.zeros(*batch, matsuoka.N_NEURONS, dtype=dtype, device=self.tau.device)
        return z, z.clone()

    def derivatives(self, u, v, drive):
        """``(du/dt, dv/dt)``, see :func:`cpgrl.cpg.matsuoka.derivatives`."""
        return matsuoka.derivatives(u, v, drive, *self.params())

    def step(self, u, v, drive, dt: float, method: str | None = None):
        """One integration step with the drive held; ``method`` defaults to the config's."""
        method = method or self.config.integrator
        stepper = {"euler": matsuoka.euler_step, "rk4": matsuoka.rk4_step}.get(method)
        if stepper is None:
            raise ValueError(f"unknown integrator {method!r}; choose 'euler' or 'rk4'")
        return stepper(u, v, drive, dt, *self.params())

    def forward(self, u, v, drive, dt: float):
        """Same as :meth:`step` with the configured integrator; returns ``(u, v, y)``."""
        u, v = self.step(u, v, drive, dt)
        return u, v, matsuoka.relu(u)

    def rollout(self, u, v, drive, dt: float, n_steps: int):
        """Integrate ``n_steps`` with a constant or per-step drive (``(T, *batch, 12)``).

        Returns:
            ``(us, vs)`` of shape ``(n_steps, *batch, 12)``, differentiable (BPTT).
        """
        us, vs = [], []
        for k in range(n_steps):
            d = drive[k] if drive.dim() == u.dim() + 1 else drive
            u, v = self.step(u, v, d, dt)
            us.append(u)
            vs.append(v)
        return torch.stack(us), torch.stack(vs)


def free_oscillation(config: CPGConfig | None = None, w_act=None, seconds: float = 20.0,
                     dt: float = 1e-3) -> dict:  # fmt: skip
    """Whether the CPG alone (no body, no sensory feedback) still oscillates with a
    learned ``W_act`` added to its own weights (``u = W_act y`` is the actor's
    CPG-internal part, so it acts as ``W + W_act``): the check that learning W_act kept
    the structure a CPG needs. Integrates from a small asymmetric state (numpy, Euler at
    ``dt``) and
    measures the second half: per neuron pair (extensor minus flexor output) the
    peak-to-peak amplitude and the period from the mean interval between upward
    crossings of its mean.

    Returns:
        ``{"oscillates": all six pairs swing by more than 0.1 with a period,
        "period_s": the hip pair's period (None if it does not swing),
        "amplitude": the smallest pair's peak-to-peak}``.
    """
    config = config or CPGConfig()
    w, tau, tau_adapt, beta, u0 = (np.asarray(a, dtype=float) for a in config.arrays())
    if w_act is not None:
        w = w + np.asarray(w_act, dtype=float)
    # a small asymmetric start (right flexors and left extensors ahead): from exactly
    # u = v = 0 a symmetric network sits on its symmetric fixed point
    u = 0.1 * np.array([1.0, 0.0, 0.0, 1.0] * 3)
    v = np.zeros(matsuoka.N_NEURONS)
    n = int(round(seconds / dt))
    ys = np.empty((n, matsuoka.N_NEURONS))
    drive = np.zeros(matsuoka.N_NEURONS)
    for k in range(n):
        u, v = matsuoka.euler_step(u, v, drive, dt, w, tau, tau_adapt, beta, u0)
        ys[k] = np.maximum(u, 0.0)
    late = ys[n // 2 :]
    pairs = late[:, 1::2] - late[:, 0::2]  # (T, 6): extensor minus flexor
    amp = pairs.max(0) - pairs.min(0)
    periods = []
    for j in range(6):
        x = pairs[:, j] - pairs[:, j].mean()
        up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
        periods.append(float(np.diff(up).mean() * dt) if len(up) >= 2 and amp[j] > 0.1 else None)
    return {"oscillates": bool(all(p is not None for p in periods)), "period_s": periods[0],
            "amplitude": float(amp.min())}  # fmt: skip
