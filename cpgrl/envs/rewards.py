"""Reward terms as pure functions (numpy arrays or torch tensors, batched over leading
dimensions); each returns its *weighted* term, so a reward is exactly the sum of its
terms. Three presets (``env.reward``):

``"paper"`` (Sato, Nakamura & Ishii 2002, section 4):

    r~(x) = 0.5 r_height(x) + 0.02 r_speed(x)
    r_height = h_hip - 0.8 - min(h_foot_r, h_foot_l)     (keep the hip high)
    r_speed  = max(-1, min(dx_hip/dt, 1))                (move forward)

``"locomotion"`` (the gymnasium walker tasks' form, Walker2d-v5):

    r = w_f dx_hip/dt + healthy - w_c |a / a_max|^2        (forward, alive, control)

with the action ``a`` scaled by its bounds (the walker's actions lie in [-1, 1]).

``"walker"``: the locomotion form with the forward speed clipped to ``+-forward_cap``
(m/s), so that going faster than a walk pays nothing more (uncapped, a one-legged hop
at 5.75 m/s is worth about three walks, and a dive's burst of speed pays before it
falls). Pair it with the env's posture termination (``env.thigh_limit``, a higher
``env.fall_height``): ``cpgrl.objective`` measures which behaviour each reward ranks
first (``docs/ppo.md``).
Heights are above the ground under the point (``cpgrl.envs.body.BODY_OUTPUTS``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgrl.validation import check_choice, check_float, choice_enum

PRESETS = {
    "paper": ("reward_height", "reward_speed"),
    "locomotion": ("reward_forward", "reward_alive", "reward_ctrl"),
    "walker": ("reward_forward", "reward_alive", "reward_ctrl"),
}

RewardPreset = choice_enum("RewardPreset", PRESETS)


@dataclass
class RewardConfig:
    """Which reward, and its weights.

    Args:
        preset: ``"paper"``, ``"locomotion"`` or ``"walker"``.
        height_weight, speed_weight: the paper's weights (0.5 and 0.02).
        forward_weight, healthy_reward, ctrl_weight: the locomotion and walker presets'
            (1.0, 1.0 and 1e-3, Walker2d-v5's defaults).
        forward_cap: the walker preset's bound on the rewarded speed (m/s; Taga's gait
            walks at 1.32 m/s on average, peaking at 1.73).
    """

    preset: RewardPreset = RewardPreset.paper
    height_weight: float = 0.5
    speed_weight: float = 0.02
    forward_weight: float = 1.0
    healthy_reward: float = 1.0
    ctrl_weight: float = 1e-3
    forward_cap: float = 1.5

    def __post_init__(self):
        check_choice("env.reward.preset", self.preset, tuple(PRESETS))
        for name in ("height_weight", "speed_weight", "forward_weight", "healthy_reward",
                     "ctrl_weight"):  # fmt: skip
            check_float(f"env.reward.{name}", getattr(self, name))
        check_float("env.reward.forward_cap", self.forward_cap, 0.0, lo_open=True, allow_inf=True)
        if self.preset != "walker" and self.forward_cap != 1.5:
            raise ValueError(f"env.reward.forward_cap applies to the walker preset only (the "
                             f"{self.preset} preset does not clip its speed term this way); "
                             "set env.reward.preset=walker or leave the cap")  # fmt: skip

    @property
    def terms(self) -> tuple[str, ...]:
        return PRESETS[self.preset]


def _minimum(a, b):
    return np.minimum(a, b) if isinstance(a, np.ndarray) else a.minimum(b)


def _clip(x, lo, hi):
    return np.clip(x, lo, hi) if isinstance(x, np.ndarray) else x.clamp(lo, hi)


def height_term(hip_z, foot_z_r, foot_z_l, weight: float = 0.5, offset: float = 0.8):
    """``weight * (h_hip - offset - min(h_foot_r, h_foot_l))`` (m, weighted)."""
    return weight * (hip_z - offset - _minimum(foot_z_r, foot_z_l))


def speed_term(hip_dx, weight: float = 0.02, limit: float = 1.0):
    """``weight * clip(dx_hip/dt, -limit, limit)`` (m/s, weighted)."""
    return weight * _clip(hip_dx, -limit, limit)


def forward_term(hip_dx, weight: float = 1.0, cap: float | None = None):
    """``weight * dx_hip/dt`` (m/s, weighted; unclipped as the walker tasks, or clipped
    to ``+-cap``)."""
    return weight * (hip_dx if cap is None else _clip(hip_dx, -cap, cap))


def ctrl_term(action, action_max, weight: float = 1e-3):
    """``-weight * sum((a / a_max)^2)`` over the last dimension."""
    return -weight * ((action / action_max) ** 2).sum(-1)


def terms(config: RewardConfig, hip_height, foot_height, hip_dx, action, action_max,
          healthy) -> dict:  # fmt: skip
    """The weighted terms of ``config.preset`` for a batch (their sum is the reward).

    Args:
        hip_height ``(n,)``, foot_height ``(n, 2)``, hip_dx ``(n,)``: the state reached;
        action ``(n, A)`` and its bounds ``action_max`` (``(A,)``): what was applied;
        healthy ``(n,)``: not fallen (the locomotion preset's alive bonus is paid then).
    """
    if config.preset == "paper":
        return {
            "reward_height": height_term(
                hip_height, foot_height[..., 0], foot_height[..., 1], weight=config.height_weight
            ),  # fmt: skip
            "reward_speed": speed_term(hip_dx, weight=config.speed_weight),
        }
    cap = config.forward_cap if config.preset == "walker" else None
    return {
        "reward_forward": forward_term(hip_dx, weight=config.forward_weight, cap=cap),
        "reward_alive": config.healthy_reward * healthy,
        "reward_ctrl": ctrl_term(action, action_max, weight=config.ctrl_weight),
    }
