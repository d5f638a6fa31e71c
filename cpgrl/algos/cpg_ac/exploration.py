"""The exploration: how a rollout departs from the actor's policy, and its schedule.

Two kinds (``algo/exploration``): ``action`` (the paper's: fresh Gaussian noise on u at
every RL step, :class:`FlexorNoise`) and ``gains`` (parameter space: each rollout runs
the gains ``a + delta``, ``delta ~ N(0, sigma^2 I_8)`` drawn once per episode,
:class:`GainNoise`). Both own their generator and their ``sigma``; the rollout policy
of either is :func:`exploration_policy`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from cpgrl.algos.cpg_ac.parts import Registry
from cpgrl.cpg.feedback import FeedbackActor
from cpgrl.validation import check_float

EXPLORATIONS = Registry("exploration")


@dataclass
class NoiseSchedule:
    """What every exploration has: its size and how it changes.

    Args:
        sigma: the noise's standard deviation (u units on each of the six flexor
            inputs for ``action``, the extensor's the negative; gain units on each of
            the eight gains for ``gains``).
        decay, min: per-episode decay of sigma, and its floor (applied after each batch
            of ``algo.rollout_batch`` rollouts, as ``decay**rollout_batch``: the rollouts
            of a batch all draw with its first sigma and are scored with it).
        antithetic: with ``algo.rollout_batch`` even, the second half of a batch's
            rollouts explores with the first half's noise negated (step for step; for
            ``gains``, the episode's ``delta``): mirrored sampling, each rollout's noise
            still N(0, sigma^2). Meant for the likelihood-ratio updates, whose pair sum
            cancels the part of the return that is even in the noise.
        after_walk: once the walk test first passes, sigma is multiplied by this (1:
            unchanged; ``min`` still floors it).
    """

    kind: str = "action"
    sigma: float = 0.5
    decay: float = 1.0
    min: float = 0.1
    antithetic: bool = False
    after_walk: float = 1.0

    def __post_init__(self):
        check_float("algo.exploration.sigma", self.sigma, 0.0)
        check_float("algo.exploration.decay", self.decay, 0.0, 1.0, lo_open=True)
        check_float("algo.exploration.min", self.min, 0.0)
        check_float("algo.exploration.after_walk", self.after_walk, 0.0, lo_open=True)


@dataclass
class ActionNoiseConfig(NoiseSchedule):
    """``algo/exploration=action`` (the default). ``corr``: the noise's correlation from
    one RL step to the next (0: white, the paper's; rho: an AR(1) process with the same
    sigma, see :class:`FlexorNoise`)."""

    kind: str = "action"
    corr: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        check_float("algo.exploration.corr", self.corr, 0.0, 1.0, hi_open=True)


@dataclass
class GainNoiseConfig(NoiseSchedule):
    """``algo/exploration=gains``: the noise is held for the episode (no ``corr``)."""

    kind: str = "gains"


class FlexorNoise(nn.Module):
    """Adds ``kron(eps, (1, -1))``, ``eps ~ N(0, sigma^2 I_6)``, to the 12 actor outputs
    (the extensor's noise mirrors the flexor's, as its feedback does). Owns its generator.

    With ``corr = rho > 0`` the noise is an AR(1) process in time, ``eps_t = rho eps_{t-1}
    + sqrt(1 - rho^2) xi_t`` (the same marginal ``sigma``; correlation time ``-dt / ln rho``),
    restarted by :meth:`restart` at each episode's start.

    With ``antithetic=True`` and a batch of even size ``2m``, rollouts ``m..2m-1`` get the
    negated noise of rollouts ``0..m-1`` (mirrored sampling; with ``corr`` the AR(1) state
    stays mirrored). An action without an even batch dimension (a single step's, such as
    the bootstrap's after a surviving episode) gets plain noise."""

    Config = ActionNoiseConfig
    kind = "action"

    def __init__(self, sigma: float, seed: int, corr: float = 0.0, antithetic: bool = False):
        super().__init__()
        self.sigma = float(sigma)
        self.corr = float(corr)
        self.antithetic = bool(antithetic)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.register_buffer("sign", torch.tensor([1.0, -1.0]))
        self._z = None  # the AR(1) state in units of sigma

    @classmethod
    def from_config(cls, cfg: ActionNoiseConfig, seed: int) -> FlexorNoise:
        return cls(cfg.sigma, seed=seed, corr=cfg.corr, antithetic=cfg.antithetic)

    def restart(self) -> None:
        self._z = None

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        if self.sigma <= 0:
            return action
        return action + self._scaled(self._correlated(self._draw(action.shape)), action.shape,
                                     action.dtype)  # fmt: skip

    def episode(self, shape, steps: int) -> torch.Tensor:
        """``(steps, *shape)`` float32: the noise :meth:`forward` would add to ``steps``
        successive actions of ``shape`` (the compiled episode path's): the same draws,
        one per step, and the same float32 arithmetic, done for all steps at once where
        it is elementwise."""
        shape = torch.Size(shape)
        xi = torch.stack([self._correlated(self._draw(shape)) for _ in range(steps)])
        return self._scaled(xi, torch.Size((steps, *shape)), torch.float32)

    def _draw(self, shape: torch.Size) -> torch.Tensor:
        """One step's standard normal draws ``(*shape[:-1], 6)`` (mirrored in a batch)."""
        if self.antithetic and len(shape) >= 2 and shape[0] % 2 == 0:
            half = torch.randn(shape[0] // 2, *shape[1:-1], 6, generator=self.generator)
            return torch.cat([half, -half])
        return torch.randn(*shape[:-1], 6, generator=self.generator)

    def _correlated(self, xi: torch.Tensor) -> torch.Tensor:
        """The AR(1) step (``corr > 0``; its state kept)."""
        if self.corr > 0:
            z = self._z
            fresh = z is None or z.shape != xi.shape
            xi = xi if fresh else self.corr * z + math.sqrt(1.0 - self.corr**2) * xi
            self._z = xi
        return xi

    def _scaled(self, xi: torch.Tensor, shape: torch.Size, dtype) -> torch.Tensor:
        eps = xi * self.sigma
        return (eps[..., :, None] * self.sign).reshape(shape).to(dtype)


class GainNoise(nn.Module):
    """Parameter-space exploration: ``delta ~ N(0, sigma^2 I_8)`` on the eight gains, one
    draw per rollout, held from :meth:`restart` (each episode's start) to the next.

    :meth:`draw` returns the held ``delta`` for the batch shape it was drawn with (the
    first call after :meth:`restart`, the rollout's first step, draws and holds it; a
    call with another batch shape draws and holds anew). :meth:`hold` sets the held
    ``delta`` (the bootstrap step after an episode of a batch acts with that episode's
    own ``a + delta_j``, as its rollout did). With ``antithetic=True`` and an even batch ``2m``,
    rollouts ``m..2m-1`` run ``-delta`` of rollouts ``0..m-1``. Owns its generator.
    The executed u differs from pi(S) by ``J_t delta``, state-dependent and held for the
    episode, as CMA-ES's candidates are."""

    Config = GainNoiseConfig
    kind = "gains"

    def __init__(self, sigma: float, seed: int, antithetic: bool = False):
        super().__init__()
        self.sigma = float(sigma)
        self.antithetic = bool(antithetic)
        self.generator = torch.Generator().manual_seed(int(seed))
        self._delta = None

    @classmethod
    def from_config(cls, cfg: GainNoiseConfig, seed: int) -> GainNoise:
        return cls(cfg.sigma, seed=seed, antithetic=cfg.antithetic)

    def restart(self) -> None:
        self._delta = None

    def hold(self, delta: torch.Tensor) -> None:
        self._delta = delta

    def draw(self, batch_shape) -> torch.Tensor:
        batch_shape = tuple(batch_shape)
        if self._delta is not None and tuple(self._delta.shape[:-1]) == batch_shape:
            return self._delta
        if self.antithetic and batch_shape and batch_shape[0] % 2 == 0:
            half = torch.randn(batch_shape[0] // 2, *batch_shape[1:], 8, generator=self.generator)
            xi = torch.cat([half, -half])
        else:
            xi = torch.randn(*batch_shape, 8, generator=self.generator)
        self._delta = xi * self.sigma
        return self._delta


EXPLORATIONS.register(FlexorNoise)
EXPLORATIONS.register(GainNoise)
Exploration = FlexorNoise | GainNoise


def make_exploration(cfg: NoiseSchedule, seed: int) -> Exploration:
    """The exploration of ``cfg``'s kind, its generator seeded from the run's ``seed``."""
    return EXPLORATIONS[cfg.kind].from_config(cfg, seed=10_007 * seed + 1)


class _NoisyActor(nn.Module):
    """pi(S) and pi(S) plus the exploration noise, in one call (with :class:`GainNoise`,
    also the rollout's gain noise ``delta``)."""

    def __init__(self, actor: FeedbackActor, noise: Exploration):
        super().__init__()
        self.actor = actor
        self.noise = noise

    def forward(self, sensors: torch.Tensor, y: torch.Tensor):
        mean = self.actor(sensors, y)
        if self.noise.kind == "gains":
            delta = self.noise.draw(sensors.shape[:-1])
            return mean, self.actor.with_gains(sensors, y, self.actor.gains + delta), delta
        return mean, self.noise(mean)


def exploration_policy(actor: FeedbackActor, noise: Exploration) -> TensorDictModule:
    """``("sensors", ("cpg", "y")) -> ("action_mean", "action")``: the actor's pi(S) and
    pi(S) plus the noise (with :class:`GainNoise`, also ``"gain_noise"``: the rollout's
    ``delta``, the same at every step). One ``TensorDictModule`` (a
    ``TensorDictSequential`` of the two cost twice the tensordict overhead per step,
    ``docs/speed.md``)."""
    gains = noise.kind == "gains"
    return TensorDictModule(
        _NoisyActor(actor, noise),
        in_keys=["sensors", ("cpg", "y")],
        out_keys=["action_mean", "action", *(["gain_noise"] if gains else [])],
    )
