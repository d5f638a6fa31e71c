"""Run a controller on the virtual system and measure its gait.

:func:`rollout_controller` is the one place a fixed controller is run for evaluation
(``experiments/walk.py``, the trainer's periodic walk test, the push tests).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import torch

from cpgrl.cpg.feedback import FeedbackActor, make_actor_module
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.gait import WalkCriterion, gait_metrics, walks

log = logging.getLogger(__name__)

TRAJ_KEYS = ("time", "hip_pos", "hip_vel", "theta", "dtheta", "foot_height", "contact", "grf",
             "torques", "reward", ("cpg", "u"), ("cpg", "v"), ("cpg", "y"))  # fmt: skip


def rollout_controller(
    env_config: VirtualEnvConfig,
    cpg_config: CPGConfig,
    actor: FeedbackActor,
    duration_s: float,
    frame_every_s: float | None = None,
    frame_size: tuple[int, int] = (320, 240),
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Run ``actor`` (no exploration noise) for up to ``duration_s`` on a fresh env.

    Returns:
        numpy arrays by name (``"time"``, ``"hip_pos"``, ``"theta"``, ..., ``"cpg_y"``),
        each starting with the initial state at t = 0, plus ``"fell"`` (bool array of one)
        and ``"frames"`` (``(F, H, W, 3)`` uint8, when ``frame_every_s`` is set).
    """
    cfg = dataclasses.replace(env_config, episode_s=duration_s)
    env = VirtualBipedEnv(cfg, cpg_config, seed=seed)
    policy = make_actor_module(actor)
    frames = []
    every = None if frame_every_s is None else max(1, round(frame_every_s / cfg.control_dt))

    def grab(e, td):
        if every is not None and len(frames) < 10_000 and int(e._steps[0]) % every == 0:
            frames.append(e.render(0, width=frame_size[0], height=frame_size[1]))

    with torch.no_grad():
        start = env.reset()
        if every is not None:
            frames.append(env.render(0, width=frame_size[0], height=frame_size[1]))
        td = env.rollout(
            cfg.max_steps,
            policy=policy,
            tensordict=start,
            auto_reset=False,
            callback=grab if every is not None else None,
        )
    out = trajectory_arrays(start, td)
    if every is not None:
        out["frames"] = np.stack(frames)
    env.close()
    return out


def trajectory_arrays(start, td) -> dict[str, np.ndarray]:
    """Numpy arrays of a rollout ``td`` (one episode, unbatched env) that started at
    ``start``: each key of ``TRAJ_KEYS`` the env has, from t = 0; plus ``fell`` and
    ``action``."""
    out = {}
    for key in TRAJ_KEYS:
        if key not in td["next"].keys(True):
            continue
        name = "_".join(key) if isinstance(key, tuple) else key
        first = torch.zeros(1) if key in ("reward", "time") else start[key]
        out[name] = torch.cat([first[None], td["next", key]]).numpy()
    out["time"] = out["time"][:, 0]
    out["fell"] = np.array([bool(td["next", "terminated"][-1])])
    out["action"] = td["action"].numpy()
    return out


def walk_test_policy(env, policy, criterion: WalkCriterion | None = None) -> dict:
    """The walk test for any policy on any of the biped envs (unbatched, its
    ``episode_s`` at least ``criterion.duration_s``): one rollout from a reset, run in
    TorchRL's deterministic exploration mode; returns :func:`trajectory_metrics`."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    criterion = criterion or WalkCriterion()
    steps = int(np.ceil(criterion.duration_s / env.base_env.config.control_dt - 1e-9))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        start = env.reset()
        td = env.rollout(steps, policy=policy, tensordict=start, auto_reset=False)
    return trajectory_metrics(trajectory_arrays(start, td), criterion)


def trajectory_metrics(traj: dict, criterion: WalkCriterion | None = None) -> dict:
    """Gait measures (second half of the run) plus the walk criterion's verdict."""
    criterion = criterion or WalkCriterion()
    args = (traj["time"], traj["hip_pos"][:, 0], traj["hip_pos"][:, 1], traj["theta"],
            traj["contact"], bool(traj["fell"][0]))  # fmt: skip
    metrics = gait_metrics(*args)
    passed, why = walks(gait_metrics(*args, window_s=criterion.window_s), criterion)
    metrics["walks"] = passed
    metrics["walk_failures"] = why
    return metrics


def evaluate_walk(
    env_config: VirtualEnvConfig,
    cpg_config: CPGConfig,
    actor: FeedbackActor,
    criterion: WalkCriterion | None = None,
) -> dict:
    """The walk test: a ``criterion.duration_s`` episode from the reference initial
    condition without exploration noise; returns :func:`trajectory_metrics`."""
    criterion = criterion or WalkCriterion()
    cfg = dataclasses.replace(env_config, init_noise=0.0)
    return trajectory_metrics(
        rollout_controller(cfg, cpg_config, actor, criterion.duration_s), criterion
    )
