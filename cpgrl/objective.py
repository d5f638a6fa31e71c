"""The same-objective check: which behaviour does an MDP's reward rank first?

Before a learner is blamed for not walking, its MDP should pay a walk more than what it
can do instead. For a body-env config (its reward preset, its fall rule, its control
interval) and a discount, :func:`same_objective` gives the discounted value
``V = sum_t gamma^t r_t`` from the reference start of three behaviours of the body:

* ``walk``: Taga's hand-tuned CPG gait (the virtual system at the MDP's control
  interval; 1.30 m/s over a 10 s episode from rest, 1.32 m/s once under way; it never
  falls);
* ``stand``: a PD hold of both legs upright (:class:`PostureHold`, the hip settles at
  1.04 m and stays there);
* ``dive``: the same PD hold aimed at both thighs 1 rad forward: the hip surges ahead at
  up to 3 m/s and falls at about 0.6 s (what PPO-torque found under the locomotion
  reward, docs/results.md).

Each value is the MDP's own: the episode ends at the env's fall rule (the env runs with
the config's ``fall_height`` and ``thigh_limit``), and the reward is the env's reward
function (:func:`cpgrl.envs.rewards.terms`) of the state reached, with torques as the
action: the torque env's action, and for the walk the torques of each interval's last
physics step (the virtual system's own action is the CPG input ``u``, so its env reward
would charge ``u``; the control cost is 1e-3 of the reward's scale either way). ``benchmarks/same_objective.py``
prints the table for every preset and horizon (docs/ppo.md).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from cpgrl.envs import rewards
from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv, body_fields, fallen

BEHAVIOURS = ("walk", "stand", "dive")
HOLD_KP, HOLD_KD = 2000.0, 100.0  # N m / rad, N m s / rad: stands the body 30 s
DIVE_LEAN = 1.0  # rad: both thighs and shanks aimed this far forward of vertical


def gamma_for_horizon(horizon_s: float, control_dt: float) -> float:
    """The discount per RL step whose horizon ``dt / (1 - gamma)`` is ``horizon_s``
    (0.99 per 5 ms is a 0.5 s horizon; 0.9975 per 5 ms, 2 s)."""
    if not horizon_s > control_dt:
        raise ValueError(f"a horizon of {horizon_s} s must exceed the control interval "
                         f"{control_dt} s")  # fmt: skip
    return 1.0 - control_dt / horizon_s


class PostureHold(nn.Module):
    """Joint torques that hold each leg segment's angle from vertical at ``target``
    (thigh_r, thigh_l, shank_r, shank_l): a PD law on the generalized forces, which the
    model receives as ``thigh: Tr_hip + Tr_knee`` and ``shank: -Tr_knee - Tr_ankle``, so
    the knee carries the shank's share and the hip the rest; the ankles stay off.
    Torques are clipped to the env's limits."""

    def __init__(self, target, limits, kp: float = HOLD_KP, kd: float = HOLD_KD):
        super().__init__()
        self.register_buffer("target", torch.as_tensor(target, dtype=torch.float32))
        self.register_buffer("limits", torch.as_tensor(limits, dtype=torch.float32))
        self.kp, self.kd = kp, kd

    def forward(self, theta: torch.Tensor, dtheta: torch.Tensor) -> torch.Tensor:
        q = -self.kp * (theta - self.target) - self.kd * dtheta
        thigh, shank = q[..., :2], q[..., 2:]
        tau = torch.cat([thigh + shank, -shank, torch.zeros_like(shank)], -1)
        return torch.maximum(torch.minimum(tau, self.limits), -self.limits)


def trajectory(behaviour: str, env_cfg, duration_s: float, cpg_cfg=None) -> dict:
    """One noise-free episode of ``behaviour`` (:data:`BEHAVIOURS`) on ``env_cfg``'s body,
    fall rule and control interval, up to ``duration_s`` or its fall
    (:func:`cpgrl.evaluate.rollout_policy`'s arrays, from t = 0)."""
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, make_actor_module
    from cpgrl.evaluate import rollout_policy

    if behaviour not in BEHAVIOURS:
        raise ValueError(f"behaviour {behaviour!r}: choose from {BEHAVIOURS}")
    fields = {**body_fields(env_cfg), "episode_s": duration_s, "perturbations": [],
              "init_noise": 0.0, "init_noise_rate": 0.0}  # fmt: skip
    if behaviour == "walk":
        from cpgrl.cpg.network import CPGConfig
        from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig

        env = VirtualBipedEnv(VirtualEnvConfig(**fields), cpg_cfg or CPGConfig())
        policy = make_actor_module(FeedbackActor(ActorConfig(preset="taga")))
    else:
        env = TagaBipedEnv(BipedEnvConfig(**fields))
        target = [0.0] * 4 if behaviour == "stand" else [DIVE_LEAN] * 4
        hold = PostureHold(target, env_cfg.torque_limits)
        policy = TensorDictModule(hold, in_keys=["theta", "dtheta"], out_keys=["action"])
    try:
        return rollout_policy(env, policy, duration_s)[0]
    finally:
        env.close()


def step_rewards(traj: dict, env_cfg) -> np.ndarray:
    """The reward of each RL step of ``traj`` under ``env_cfg``'s preset and fall rule:
    ``r_t`` for the state reached at step t + 1, the torques applied as the action."""
    action = traj["torques"][1:] if "torques" in traj else traj["action"]
    fell = fallen(traj["hip_height"][1:, 0], traj["theta"][1:], env_cfg.fall_height,
                  env_cfg.thigh_limit)  # fmt: skip
    terms = rewards.terms(env_cfg.reward, traj["hip_height"][1:, 0], traj["foot_height"][1:],
                          traj["hip_vel"][1:, 0], action,
                          np.asarray(env_cfg.torque_limits, dtype=np.float32), ~fell)  # fmt: skip
    return np.sum(list(terms.values()), axis=0)


def discounted_value(r: np.ndarray, gamma: float) -> float:
    """``sum_t gamma^t r_t``."""
    return float(np.sum(r * gamma ** np.arange(len(r))))


def same_objective(env_cfg, horizons_s=(0.5, 2.0), duration_s: float = 10.0,
                   cpg_cfg=None) -> list[dict]:  # fmt: skip
    """One row per behaviour: how long it lasts, its mean speed and mean reward per step,
    and its discounted value at each horizon (``value_<h>s``); ``rank_<h>s`` numbers the
    behaviours from the best (1)."""
    rows = []
    for name in BEHAVIOURS:
        traj = trajectory(name, env_cfg, duration_s, cpg_cfg)
        r = step_rewards(traj, env_cfg)
        row = {"behaviour": name, "lasts_s": float(traj["time"][-1]), "fell": bool(traj["fell"][0]),
               "mean_speed_mps": float(traj["hip_vel"][1:, 0].mean()),
               "min_hip_m": float(traj["hip_height"][:, 0].min()),
               "max_thigh_deg": float(np.degrees(np.abs(traj["theta"][:, :2]).max())),
               "reward_per_step": float(r.mean())}  # fmt: skip
        for h in horizons_s:
            row[f"value_{h:g}s"] = discounted_value(r, gamma_for_horizon(h, env_cfg.control_dt))
        rows.append(row)
    for h in horizons_s:
        key = f"value_{h:g}s"
        order = sorted(rows, key=lambda row: -row[key])
        for k, row in enumerate(order):
            row[f"rank_{h:g}s"] = k + 1
    return rows


def walk_ranks_first(rows: list[dict], horizon_s: float) -> bool:
    """Whether the walk has the largest value at ``horizon_s`` (ties count against it)."""
    values = {row["behaviour"]: row[f"value_{horizon_s:g}s"] for row in rows}
    return all(values["walk"] > v for k, v in values.items() if k != "walk") and math.isfinite(
        values["walk"]
    )
