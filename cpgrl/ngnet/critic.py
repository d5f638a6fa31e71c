"""The NGnet as a Q-critic over the virtual system: input features from a tensordict,
the Sarsa target, and a ``TensorDictModule`` view for TorchRL.

The critic's input is ``z = (nu, x, u)`` (Sato et al. 2002): the CPG state, the body state
without hip x, and the actor's output. Each block is scaled to unit size by a fixed,
named scale so that one initial unit width fits every dimension.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from cpgrl.ngnet.model import NGnet, NGnetConfig

# name -> (tensordict key, column selection, scale). Scales are the typical magnitudes in
# Taga's gait (u up to about 4, v about 1.5, angles 0.8 rad, rates 8 rad/s).
FEATURES: dict[str, tuple] = {
    "cpg_u": (("cpg", "u"), slice(None), 3.0),
    "cpg_v": (("cpg", "v"), slice(None), 1.5),
    "hip_z": ("hip_pos", slice(1, 2), 0.05),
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


@dataclass
class CriticConfig:
    """The Q-critic: which features, and the NGnet underneath.

    Args:
        features: names from ``FEATURES``; the action block must be last: ``action_flexor``
            (the six independent u of the structured feedback), ``action`` (all 12), or
            their exploration parts ``action_delta_flexor`` / ``action_delta`` (u - pi(S),
            the default: the deterministic part of u is a function of the state features,
            so a critic regressing on u can trade its coefficient against the state's;
            through the noise alone dQ/du is identified. Measured with two seeds, the
            raw u learned as fast: docs/learning.md). The default is the reduced input
            of body state, contacts and action (19 dims), which learned faster than the
            paper's full 41-dim input with the CPG state (docs/learning.md).
        ngnet: the :class:`NGnetConfig`.
    """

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
        unknown = [f for f in self.features if f not in FEATURES]
        if unknown:
            raise ValueError(f"unknown critic features {unknown}; choose from {sorted(FEATURES)}")
        if not self.features or self.features[-1] not in ACTION_FEATURES:
            raise ValueError(
                f"the last critic feature must be an action block, one of {ACTION_FEATURES}"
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


def sarsa_target(reward, q_next, terminated, gamma: float):
    """``r + gamma Q(z')``, or ``r`` at a terminal step (eq. 7-8 of Sato et al. 2002)."""
    return reward + gamma * q_next * (~terminated).to(reward.dtype)


class QCritic(nn.Module):
    """Q(z) = NGnet(z): the CPG-actor-critic's critic.

    Args:
        config: :class:`CriticConfig`.
    """

    def __init__(self, config: CriticConfig | None = None):
        super().__init__()
        self.config = config or CriticConfig()
        self.net = NGnet(self.config.in_dim, 1, self.config.ngnet)

    def features(self, td: TensorDictBase) -> torch.Tensor:
        return features(td, self.config.features)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Q of scaled inputs ``(..., N)`` -> ``(..., 1)``; 0 before the first update."""
        if self.net.n_units == 0:
            return torch.zeros(*z.shape[:-1], 1, dtype=z.dtype)
        return self.net(z)

    def action_gradient(self, z: torch.Tensor) -> torch.Tensor:
        """dQ/du in the critic's scaled action units, ``(B, action_dim)`` (spec 4.3)."""
        if self.net.n_units == 0:
            return torch.zeros(z.shape[0], self.config.action_dim, dtype=z.dtype)
        return self.net.grad_input(z)[:, -self.config.action_dim :]

    @property
    def action_scale(self) -> float:
        return FEATURES[self.config.features[-1]][2]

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
                from tensordict import TensorDict

                td = TensorDict(dict(zip(keys, tensors)), batch_size=tensors[0].shape[:-1])
                return self.critic(features(td, names).double()).float()

        return TensorDictModule(_Q(self), in_keys=keys, out_keys=[out_key])
