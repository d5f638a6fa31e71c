"""One evaluation protocol for every method: run a controller, measure its gait.

The protocol (:class:`EvalConfig`, :func:`evaluate`), for any policy on any of the
biped envs, noise-free and from the reference initial condition:

* the **walk test**: a ``criterion.duration_s`` run (20 s) judged by the walk criterion
  (:mod:`cpgrl.gait`) over its final ``criterion.window_s``;
* a **long run** (30 s) for speed, stride and duty factor, over its second half;
* **hip pushes** of +-20 to +-100 N s in steps of 20, each over 0.1 s at t = 5 s, one run
  of the walk test's length each (survived: no fall in it; a run that falls before the
  push is reported as such, not as a failed push); the largest survived each way (every
  smaller push of that sign survived too).

The push runs are one batched rollout (one sub-env per push, each its own perturbation).
:func:`evaluate_controller` is the protocol for a CPG feedback actor on the virtual
system (what train.py, CMA-ES and the robustness battery use); PPO passes its own env
factory and policy to :func:`evaluate`. :func:`rollout_controller` runs one controller
for the pictures and the video (``experiments/walk.py``).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from cpgrl.cpg.feedback import FeedbackActor, make_actor_module
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.biped_env import protocol_env
from cpgrl.envs.perturbations import Perturbation, push
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.gait import WalkCriterion, gait_metrics, walks
from cpgrl.validation import check_float

log = logging.getLogger(__name__)

TRAJ_KEYS = ("time", "hip_pos", "hip_vel", "hip_height", "theta", "dtheta", "foot_height",
             "contact", "grf", "torques", "reward", ("cpg", "u"), ("cpg", "v"), ("cpg", "y"))  # fmt: skip


@dataclass
class EvalConfig:
    """The evaluation protocol (see the module docstring).

    Args:
        long_s: the long run for speed and stride (s).
        push_time_s, push_duration_s: when each push starts and how long it lasts (s).
        push_impulses_ns: the push sizes (N s); each is tried forward and backward.
    """

    long_s: float = 30.0
    push_time_s: float = 5.0
    push_duration_s: float = 0.1
    push_impulses_ns: list[float] = field(default_factory=lambda: [20.0, 40.0, 60.0, 80.0, 100.0])

    def __post_init__(self):
        check_float("evaluation.long_s", self.long_s, 0.0, lo_open=True)
        check_float("evaluation.push_time_s", self.push_time_s, 0.0)
        check_float("evaluation.push_duration_s", self.push_duration_s, 0.0, lo_open=True)
        if not self.push_impulses_ns:
            raise ValueError("evaluation.push_impulses_ns must list at least one push size "
                             "(N s), e.g. [20, 40, 60]; got []")  # fmt: skip
        for k, j in enumerate(self.push_impulses_ns):
            check_float(f"evaluation.push_impulses_ns[{k}]", j, 0.0, lo_open=True)

    def pushes(self) -> list[float]:
        """The signed impulses tried: +20, -20, +40, -40, ..."""
        return [s * j for j in self.push_impulses_ns for s in (1.0, -1.0)]


# ---------------------------------------------------------------- rollouts
def trajectory_arrays(start, td) -> dict[str, np.ndarray]:
    """Numpy arrays of a rollout ``td`` (one episode of one sub-env) that started at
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


def rollout_policy(env, policy, duration_s: float) -> list[dict[str, np.ndarray]]:
    """Run ``policy`` on every sub-env of ``env`` from a reset for up to ``duration_s``
    (a fallen sub-env stops while the others go on: torchrl's partial steps), noise-free
    (TorchRL's deterministic exploration mode). Returns one :func:`trajectory_arrays`
    per sub-env."""
    from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from cpgrl.envs.biped_env import TagaBipedEnv

    base = getattr(env, "base_env", env)
    steps = int(np.ceil(duration_s / base.config.control_dt - 1e-9))
    fast = (isinstance(env, TagaBipedEnv) and type(policy) is TensorDictModule
            and not isinstance(policy, ProbabilisticTensorDictSequential))  # fmt: skip
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        if fast:  # a CPG actor on the env itself: the same rollout, without torchrl's cost
            td = env.fast_rollout(policy, steps, until="all")
            start = td[..., 0]
        else:
            start = env.reset()
            td = env.rollout(steps, policy=policy, tensordict=start, auto_reset=False,
                             break_when_any_done=False, break_when_all_done=True)  # fmt: skip
    if not env.batch_size:
        return [trajectory_arrays(start, td)]
    trajs = []
    for i in range(env.batch_size[0]):
        done = td["next", "done"][i, :, 0]
        end = int(torch.nonzero(done)[0]) + 1 if done.any() else td.shape[1]
        trajs.append(trajectory_arrays(start[i], td[i, :end]))
    return trajs


def rollout_recorded(env, policy, frame_every_s: float | None = None,
                     frame_size: tuple[int, int] = (320, 240)) -> dict[str, np.ndarray]:  # fmt: skip
    """One noise-free episode of ``policy`` on an unbatched ``env`` (a biped env or a
    ``TransformedEnv`` on one) up to its time limit, recorded.

    Returns:
        numpy arrays by name (``"time"``, ``"hip_pos"``, ``"theta"``, ..., ``"cpg_y"`` where
        the env has a CPG), each starting with the initial state at t = 0, plus ``"fell"``
        (bool array of one), the ground's profile, and ``"frames"`` (``(F, H, W, 3)``
        uint8, when ``frame_every_s`` is set).
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    base = getattr(env, "base_env", env)
    frames = []
    every = None if frame_every_s is None else max(1, round(frame_every_s / base.config.control_dt))

    def grab(e, td):
        if every is not None and len(frames) < 10_000 and int(base._steps[0]) % every == 0:
            frames.append(base.render(0, width=frame_size[0], height=frame_size[1]))

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        start = env.reset()
        if every is not None:
            frames.append(base.render(0, width=frame_size[0], height=frame_size[1]))
        td = env.rollout(base.config.max_steps, policy=policy, tensordict=start, auto_reset=False,
                         callback=grab if every is not None else None)  # fmt: skip
    out = trajectory_arrays(start, td)
    out["ground_x"], out["ground_z"] = base.terrain.profile(
        float(out["hip_pos"][:, 0].min()) - 1.0, float(out["hip_pos"][:, 0].max()) + 1.0
    )
    if every is not None:
        out["frames"] = np.stack(frames)
    return out


def rollout_controller(
    env_config: VirtualEnvConfig,
    cpg_config: CPGConfig,
    actor: FeedbackActor,
    duration_s: float,
    frame_every_s: float | None = None,
    frame_size: tuple[int, int] = (320, 240),
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """:func:`rollout_recorded` of a CPG feedback actor on a fresh virtual env of
    ``duration_s``."""
    cfg = dataclasses.replace(env_config, episode_s=duration_s)
    env = VirtualBipedEnv(cfg, cpg_config, seed=seed)
    out = rollout_recorded(env, make_actor_module(actor), frame_every_s, frame_size)
    env.close()
    return out


# ---------------------------------------------------------------- measures
def trajectory_metrics(traj: dict, criterion: WalkCriterion | None = None,
                       window_s: float | None = None) -> dict:  # fmt: skip
    """Gait measures over one window (``window_s``; default the criterion's window) plus
    the walk criterion's verdict on them (``walks``, ``walk_failures``)."""
    criterion = criterion or WalkCriterion()
    height = traj["hip_height"][:, 0] if "hip_height" in traj else traj["hip_pos"][:, 1]
    metrics = gait_metrics(traj["time"], traj["hip_pos"][:, 0], height, traj["theta"],
                           traj["contact"], bool(traj["fell"][0]),
                           window_s=criterion.window_s if window_s is None else window_s,
                           criterion=criterion)  # fmt: skip
    if window_s is None or window_s == criterion.window_s:
        metrics["walks"], metrics["walk_failures"] = walks(metrics, criterion)
    return metrics


def cut(traj: dict, steps: int) -> dict:
    """The first ``steps`` RL steps of a trajectory: what a run with that time limit from
    the same start gives (it did not fall if the longer run fell only later)."""
    keep = min(steps + 1, len(traj["time"]))
    out = {k: v[:keep] if k in TRAJ_NAMES else v for k, v in traj.items()}
    out["action"] = traj["action"][: keep - 1]
    if keep < len(traj["time"]):
        out["fell"] = np.array([False])
    return out


TRAJ_NAMES = {"_".join(k) if isinstance(k, tuple) else k for k in TRAJ_KEYS}


def push_results(trajs: list[dict], impulses: list[float], push_time_s: float,
                 duration_s: float) -> dict:  # fmt: skip
    """``{"+20": {"survived", "fell_at_s", "fell_before_push"}, ...}`` and the largest
    survived push each way (every smaller one of that sign survived too; 0 when the
    smallest fell, None when no push of that sign was tried)."""
    table = {}
    for j, traj in zip(impulses, trajs):
        fell = bool(traj["fell"][0])
        t_end = float(traj["time"][-1])
        before = fell and t_end < push_time_s
        table[f"{j:+g}"] = {"survived": None if before else not fell,
                            "fell_at_s": t_end if fell else None, "fell_before_push": before}  # fmt: skip
    out = {"pushes": table}
    for sign, name in ((1.0, "forward"), (-1.0, "backward")):
        tried = {abs(j): bool(table[f"{j:+g}"]["survived"]) for j in impulses if j * sign > 0}
        out[f"largest_push_{name}_ns"] = largest_survived(tried) if tried else None
    return out


def largest_survived(survived: dict[float, bool]) -> float:
    """The largest push size whose every smaller size survived too (``survived``: size ->
    whether it did); 0 when the smallest did not."""
    largest = 0.0
    for j in sorted(survived):
        if not survived[j]:
            break
        largest = j
    return largest


def evaluate(make_env: Callable[[list[list[Perturbation]], float], object], policy,
             protocol: EvalConfig | None = None, criterion: WalkCriterion | None = None) -> dict:  # fmt: skip
    """The protocol for any policy (see the module docstring).

    Args:
        make_env: ``make_env(per_env_perturbations, duration_s)`` -> a TorchRL env (or a
            TransformedEnv on one) with one sub-env per list, time limit ``duration_s``,
            no initial noise, each sub-env with its perturbations.
        policy: a TensorDict module producing ``"action"`` (deterministic mode is set).
        protocol, criterion: :class:`EvalConfig`, :class:`WalkCriterion`.

    Returns:
        ``{"walk": <the walk test's metrics>, "long": <the long run's>, "pushes": {...},
        "largest_push_forward_ns", "largest_push_backward_ns"}``.
    """
    protocol = protocol or EvalConfig()
    criterion = criterion or WalkCriterion()
    long_s = max(protocol.long_s, criterion.duration_s)
    env = make_env([[]], long_s)
    (long,) = rollout_policy(env, policy, long_s)
    control_dt = getattr(env, "base_env", env).config.control_dt
    walk_steps = int(np.ceil(criterion.duration_s / control_dt - 1e-9))
    walk = trajectory_metrics(cut(long, walk_steps), criterion)  # its first 20 s
    long_metrics = trajectory_metrics(long, criterion, window_s=long_s / 2)
    impulses = protocol.pushes()
    per_env = [[push(j, protocol.push_time_s, protocol.push_duration_s)] for j in impulses]
    trajs = rollout_policy(make_env(per_env, criterion.duration_s), policy, criterion.duration_s)
    return {"walk": walk, "long": long_metrics,
            **push_results(trajs, impulses, protocol.push_time_s, criterion.duration_s)}  # fmt: skip


def controller_env_factory(env_config: VirtualEnvConfig, cpg_config: CPGConfig):
    """``make_env`` of :func:`evaluate` and of :mod:`cpgrl.protocol` for the virtual
    system: batched, noise-free, the configured world (terrain, and the config's
    perturbations before the protocol's); ``starts``: each sub-env's ``(q, dq)`` (None:
    the reference start)."""

    def make_env(per_env: list[list[Perturbation]], duration_s: float, starts=None):
        cfg = protocol_env(env_config, episode_s=duration_s)
        env = VirtualBipedEnv(
            cfg, cpg_config, batch_size=(len(per_env),) if len(per_env) > 1 else ()
        )
        env.set_perturbations([[*cfg.perturbations, *ps] for ps in per_env])
        set_starts(env, starts)
        return env

    return make_env


def set_starts(env, starts) -> None:
    """Each sub-env of the biped env ``env`` starts from its ``(q, dq)`` of ``starts``
    (an entry None: the reference start; ``starts`` None or all None: nothing set)."""
    if starts is not None and any(s is not None for s in starts):
        from cpgrl.envs.body import REFERENCE_Q0

        env.set_start_states([(REFERENCE_Q0, (0.0,) * 6) if s is None else s for s in starts])


def evaluate_controller(env_config: VirtualEnvConfig, cpg_config: CPGConfig, actor: FeedbackActor,
                        protocol: EvalConfig | None = None,
                        criterion: WalkCriterion | None = None) -> dict:  # fmt: skip
    """:func:`evaluate` for a CPG feedback actor on the virtual system."""
    return evaluate(controller_env_factory(env_config, cpg_config), make_actor_module(actor),
                    protocol, criterion)  # fmt: skip


def walk_test_policy(env, policy, criterion: WalkCriterion | None = None) -> dict:
    """The walk test alone for any policy on any of the biped envs (unbatched, its
    ``episode_s`` at least ``criterion.duration_s``); returns :func:`trajectory_metrics`."""
    criterion = criterion or WalkCriterion()
    (traj,) = rollout_policy(env, policy, criterion.duration_s)
    return trajectory_metrics(traj, criterion)


def evaluate_walk(
    env_config: VirtualEnvConfig,
    cpg_config: CPGConfig,
    actor: FeedbackActor,
    criterion: WalkCriterion | None = None,
) -> dict:
    """The walk test alone: a ``criterion.duration_s`` episode from the reference initial
    condition without exploration noise; returns :func:`trajectory_metrics` (those of
    :func:`cpgrl.protocol.controller_walk_test`, the one walk test, without its budget
    and push-timing entries)."""
    from cpgrl.protocol import controller_walk_test

    metrics, _ = controller_walk_test(env_config, cpg_config, actor, criterion)
    return {k: v for k, v in metrics.items() if k not in ("sim_s", "push_reference_s")}


def summary(result: dict) -> dict:
    """The flat numbers of one :func:`evaluate` result, for tables and summary.json."""
    w, lg = result["walk"], result["long"]
    return {
        "walks": w["walks"], "walk_distance_m": w["distance_m"],
        "speed_mps": lg["mean_speed_mps"], "stride_period_s": lg["stride_period_s"],
        "stride_length_m": lg["stride_length_m"], "duty_factor": lg["duty_factor"],
        "long_run_fell_at_s": lg["time_survived_s"] if lg["fell"] else None,
        "largest_push_forward_ns": result["largest_push_forward_ns"],
        "largest_push_backward_ns": result["largest_push_backward_ns"],
    }  # fmt: skip
