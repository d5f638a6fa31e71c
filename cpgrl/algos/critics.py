"""The critics the CPG-actor-critic learns with: the protocol the learner depends on, the
biped's feature table, and the NGnet Q-critic (Sato, Nakamura & Ishii 2002).

A critic (:class:`Critic`) gives the learner four things, all from tensordicts of a
trajectory (the virtual system's outputs with the actor's ``"action"`` and
``"action_mean"``), so that a second critic slots in without the learner knowing its
inputs:

* ``q(td)``: ``Q`` of each step, ``(T,)``;
* ``action_gradient(td, at)``: ``dQ/du`` in the env's action units, ``(T, 12)`` (zero
  where the critic has no input), at the executed action (``at="executed"``, the paper's
  eq. 9) or at the actor's own ``u = pi(S)`` (``"policy"``);
* ``update(td, bootstrap, gamma, nstep)``: learn from one episode in time order; the
  target is the n-step return with ``Q`` of ``bootstrap`` (the step after the last, with
  the actor's action) unless the episode ended terminal (``bootstrap=None``);
* ``state_dict`` / ``load_state_dict``.

The NGnet stays a general approximator (:mod:`cpgrl.ngnet`); what is the biped here is
the feature table: which keys of the tensordict the critic sees, and their scales.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from cpgrl.ngnet import online_em
from cpgrl.ngnet.model import NGnet, NGnetConfig
from cpgrl.validation import check_choice

N_ACTION = 12  # the virtual system's u

# name -> (tensordict key, column selection, scale). Scales are the typical magnitudes in
# Taga's gait (u up to about 4, v about 1.5, angles 0.8 rad, rates 8 rad/s). The hip's
# height is above the ground under it (``hip_height``; on flat ground the world z).
FEATURES: dict[str, tuple] = {
    "cpg_u": (("cpg", "u"), slice(None), 3.0),
    "cpg_v": (("cpg", "v"), slice(None), 1.5),
    "hip_z": ("hip_height", slice(None), 0.05),
    "hip_vel": ("hip_vel", slice(None), 1.0),
    "theta": ("theta", slice(None), 0.5),
    "dtheta": ("dtheta", slice(None), 5.0),
    "contact": ("contact", slice(None), 1.0),
    "action_flexor": ("action", slice(0, None, 2), 5.0),
    "action": ("action", slice(None), 5.0),
    # the exploration part of the action, u - pi(S): dQ/du identified by the noise alone
    "action_delta_flexor": (("action", "action_mean"), slice(0, None, 2), 1.0),
    "action_delta": (("action", "action_mean"), slice(None), 1.0),
}
FEATURE_OFFSETS = {"hip_z": 1.0}
FEATURE_SIZES = {"cpg_u": 12, "cpg_v": 12, "hip_z": 1, "hip_vel": 2, "theta": 4, "dtheta": 4,
                 "contact": 2, "action_flexor": 6, "action": 12, "action_delta_flexor": 6,
                 "action_delta": 12}  # fmt: skip
ACTION_FEATURES = ("action_flexor", "action", "action_delta_flexor", "action_delta")


@runtime_checkable
class Critic(Protocol):
    """What the CPG-actor-critic needs of a critic (see the module docstring);
    ``metrics``: the names of what :meth:`update` returns (episodes.csv's columns)."""

    metrics: tuple[str, ...]

    def q(self, td: TensorDictBase) -> torch.Tensor: ...

    def action_gradient(self, td: TensorDictBase, at: str = "executed") -> torch.Tensor: ...

    def update(self, td: TensorDictBase, bootstrap: TensorDictBase | None, gamma: float,
               nstep: int = 1) -> dict: ...  # fmt: skip

    def state_dict(self) -> dict: ...

    def load_state_dict(self, sd: dict): ...


@dataclass
class CriticConfig:
    """The Q-critic: which features, and the NGnet underneath.

    Args:
        kind: ``"ngnet"`` (the paper's critic; the natural-gradient learner adds its own).
        features: names from ``FEATURES``; the action block must be last: ``action_flexor``
            (the six independent u of the structured feedback), ``action`` (all 12), or
            their exploration parts ``action_delta_flexor`` / ``action_delta`` (u - pi(S),
            the default: the deterministic part of u is a function of the state features,
            so a critic regressing on u can trade its coefficient against the state's;
            through the noise alone dQ/du is identified. With the raw u the default
            learner walked on 1 of 5 tuning seeds against 5 of 5: the departures table of
            docs/paper.md; this docstring had said, citing two seeds, that it learned as
            fast). The
            default is the reduced input
            of body state, contacts and action (19 dims), which learned faster than the
            paper's full 41-dim input with the CPG state (docs/learning.md).
        ngnet: the :class:`NGnetConfig`.
    """

    kind: str = "ngnet"
    features: list[str] = field(
        default_factory=lambda: [
            "hip_z",
            "hip_vel",
            "theta",
            "dtheta",
            "contact",
            "action_delta_flexor",
        ]
    )
    ngnet: NGnetConfig = field(
        default_factory=lambda: NGnetConfig(lam=0.999, schedule="annealed", lam_start=0.99, tau=2000.0,
                                            init_width=1.0, produce_error=0.05, sigma2_init=1e-3,
                                            max_units=100)
    )  # fmt: skip

    def __post_init__(self):
        check_choice("critic.kind", self.kind, ("ngnet",))
        unknown = [f for f in self.features if f not in FEATURES]
        if unknown:
            raise ValueError(f"critic.features: unknown {unknown}; choose from {sorted(FEATURES)}")
        if not self.features or self.features[-1] not in ACTION_FEATURES:
            raise ValueError(
                f"critic.features: the last must be an action block, one of {ACTION_FEATURES}"
            )
        if isinstance(self.ngnet, dict):
            self.ngnet = NGnetConfig(**self.ngnet)

    @property
    def in_dim(self) -> int:
        return sum(FEATURE_SIZES[f] for f in self.features)

    @property
    def action_dim(self) -> int:
        return FEATURE_SIZES[self.features[-1]]


def features(td: TensorDictBase, names: list[str]) -> torch.Tensor:
    """Scaled critic input ``z`` ``(*batch, N)`` from a tensordict."""
    cols = []
    for name in names:
        key, sel, scale = FEATURES[name]
        if isinstance(key, tuple) and key[1] == "action_mean":  # u - pi(S)
            value = td.get(key[0]) - td.get(key[1])
        else:
            value = td.get(key)
        cols.append((value[..., sel] - FEATURE_OFFSETS.get(name, 0.0)) / scale)
    return torch.cat(cols, dim=-1)


def nstep_target(r: torch.Tensor, t: int, nstep: int, gamma: float, powers: torch.Tensor,
                 q_next) -> torch.Tensor:  # fmt: skip
    """``sum_{k<n} gamma^k r_{t+k} + gamma^n Q(z_{t+n})`` with the sum cut at the episode's
    end (then ``n`` is the steps left) and no bootstrap where ``q_next`` is None (a
    terminal end); ``powers`` is ``gamma ** arange(nstep)``. One-step (``nstep = 1``):
    the paper's Sarsa target ``r_t + gamma Q(z_{t+1})`` (eq. 8). The torch twin of the
    target arithmetic inside ``cpgrl.ngnet.kernels.td_pass`` (the tests' reference)."""
    end = min(t + nstep, len(r))
    target = (powers[: end - t] * r[t:end]).sum()
    if q_next is not None:
        target = target + gamma ** (end - t) * q_next
    return target


class NGnetCritic(nn.Module):
    """``Q(z) = NGnet(z)``: the CPG-actor-critic's critic (:class:`Critic`).

    Args:
        config: :class:`CriticConfig`.
    """

    metrics = ("td_error", "units", "produced", "deleted")  # what update() returns

    def __init__(self, config: CriticConfig | None = None):
        super().__init__()
        self.config = config or CriticConfig()
        self.net = NGnet(self.config.in_dim, 1, self.config.ngnet)
        key, sel, scale = FEATURES[self.config.features[-1]]
        self._action_cols = np.arange(N_ACTION)[sel]  # the u entries the critic sees
        self._action_scale = scale
        self._delta = isinstance(key, tuple)

    def features(self, td: TensorDictBase) -> torch.Tensor:
        return features(td, self.config.features)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Q of scaled inputs ``(..., N)`` -> ``(..., 1)``; 0 before the first update."""
        if self.net.n_units == 0:
            return torch.zeros(*z.shape[:-1], 1, dtype=z.dtype)
        return self.net(z)

    # ------------------------------------------------------------------ the protocol
    def q(self, td: TensorDictBase) -> torch.Tensor:
        with torch.no_grad():
            return self(self.features(td).double())[..., 0]

    def action_gradient(self, td: TensorDictBase, at: str = "executed") -> torch.Tensor:
        """``dQ/du`` ``(T, 12)`` in the env's action units (the spec's 4.3 through the
        feature scale), zero for the u entries the critic does not see."""
        z = self.features(td).double()
        if at == "policy":
            if not self._delta:
                raise ValueError("dQ/du at u = pi(S) needs the critic's action block to be "
                                 "u - pi(S) (critic.features ending in action_delta...)")  # fmt: skip
            z = z.clone()
            z[:, -self.config.action_dim :] = 0.0
        out = torch.zeros(len(z), N_ACTION)
        if self.net.n_units == 0:
            return out
        with torch.no_grad():
            g = self.net.grad_input(z)[:, -self.config.action_dim :]
        out[:, self._action_cols] = (g / self._action_scale).float()
        return out

    @torch.no_grad()
    def update(self, td: TensorDictBase, bootstrap: TensorDictBase | None, gamma: float,
               nstep: int = 1) -> dict:  # fmt: skip
        """On-line EM over one episode in time order towards the n-step target
        (:func:`nstep_target`), each target taken with the critic as it is just before
        that step's update: one compiled pass (``online_em.td_pass``), all or nothing.

        Returns:
            ``td_error``: the mean of |target_t - Q(z_t)| just before each update (for
            ``nstep = 1``, the one-step TD error), and the unit counts.
        """
        z = self.features(td).double()
        terminal = bool(td["next", "terminated"][-1])  # no bootstrap past a terminal step
        z_last = None if bootstrap is None or terminal else self.features(bootstrap).double()
        r = td["next", "reward"].double().reshape(-1)
        out = online_em.td_pass(self.net, z, r, z_last, gamma, nstep)
        errs = out["errors"][np.isfinite(out["errors"])]  # NaN: the very first sample
        return {"td_error": float(errs.mean()) if len(errs) else float("nan"),
                "units": self.net.n_units, "produced": out["produced"],
                "deleted": out["deleted"]}  # fmt: skip

    def value_module(self, out_key="state_action_value") -> TensorDictModule:
        """A TorchRL value module reading the raw keys and writing ``out_key``."""
        keys = []
        for name in self.config.features:
            k = FEATURES[name][0]
            for kk in k if isinstance(k, tuple) and k[1] == "action_mean" else (k,):
                if kk not in keys:
                    keys.append(kk)
        names = self.config.features

        class _Q(nn.Module):
            def __init__(self, critic):
                super().__init__()
                self.critic = critic

            def forward(self, *tensors):
                td = TensorDict(dict(zip(keys, tensors)), batch_size=tensors[0].shape[:-1])
                return self.critic(features(td, names).double()).float()

        return TensorDictModule(_Q(self), in_keys=keys, out_keys=[out_key])


def make_critic(config: CriticConfig) -> Critic:
    """The critic ``config.kind`` names."""
    if config.kind == "ngnet":
        return NGnetCritic(config)
    raise ValueError(f"unknown critic.kind {config.kind!r}")
