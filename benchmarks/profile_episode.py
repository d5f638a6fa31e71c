"""Where the time of one 5 s training episode goes.

    python benchmarks/profile_episode.py [--episodes 6] [--threads 1] [--cprofile]
        [--backend bullet|native] [--rollout stepwise|compiled]

Runs the CPG-actor-critic (Taga's gains plus exploration noise, so that episodes last
the full 5 s, no walk tests) with timers around the stages of the loop, and reports the
mean wall milliseconds per full-length episode in each (an episode that falls early is
left out). The timers wrap functions, so their own cost is one extra Python call per
timed call (well under 1 % here), unlike a tracing profiler, which inflates the many
small calls of the physics loop. ``--cprofile`` adds cProfile's top functions for one
more episode. ``--rollout compiled`` (native only) profiles the compiled episode path
(:mod:`cpgrl.envs.episode`): its kernel (CPG, body, reward, outputs in one call), the
noise drawn for it, the tensordict built from its buffers; its physics row is then the
physics-only time of the same episodes (``physics_floor.py``: their native resets and
advances, recorded on the step-by-step path and replayed alone). The last stdout line
is one JSON object.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import dataclasses
import functools
import io
import json
import pstats
import sys
import time
from collections import defaultdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from cpgrl.algos import cpg_ac as cac  # noqa: E402
from cpgrl.algos.cpg_ac import loop
from cpgrl.algos.critics import CriticConfig, NGnetCritic
from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.biped_env import TagaBipedEnv
from cpgrl.envs.physics.bullet import BulletPhysics
from cpgrl.envs.physics.native import NativePhysics
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig

TOTALS: dict[str, float] = defaultdict(float)


def timed(name: str, fn):
    """``fn`` with its wall time added to ``TOTALS[name]`` (exclusive of nothing:
    nested timers overlap, and the report subtracts the inner ones)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            TOTALS[name] += time.perf_counter() - t0

    return wrapper


def instrument_compiled() -> None:
    """The compiled path's stages (its kernel is looked up in the module at each call)."""
    from cpgrl.algos.cpg_ac.exploration import FlexorNoise
    from cpgrl.envs import episode

    episode.virtual_episode = timed("kernel", episode.virtual_episode)
    FlexorNoise.episode = timed("noise", FlexorNoise.episode)
    TagaBipedEnv._stack_rollout = timed("stack", TagaBipedEnv._stack_rollout)
    VirtualBipedEnv.fast_rollout = timed("rollout_total", VirtualBipedEnv.fast_rollout)
    NGnetCritic.update = timed("critic_pass_total", NGnetCritic.update)
    loop._learn = timed("learn_total", loop._learn)


def instrument() -> None:
    """Wrap the stages (module attributes, so every caller sees the timed version)."""
    BulletPhysics.advance = timed("physics_advance", BulletPhysics.advance)
    NativePhysics.advance = timed("physics_advance", NativePhysics.advance)
    VirtualBipedEnv._interval_torques = timed("cpg_interval", VirtualBipedEnv._interval_torques)
    TagaBipedEnv._pack_arrays = timed("env_pack", TagaBipedEnv._pack_arrays)
    TagaBipedEnv._check_action = timed("env_check_action", TagaBipedEnv._check_action)
    TagaBipedEnv._step_arrays = timed("env_step_total", TagaBipedEnv._step_arrays)
    VirtualBipedEnv.fast_rollout = timed("rollout_total", VirtualBipedEnv.fast_rollout)
    NGnetCritic.forward = timed("critic_forward", NGnetCritic.forward)
    NGnetCritic.update = timed("critic_pass_total", NGnetCritic.update)
    cac.CPGActorLoss.forward = timed("actor_loss_forward", cac.CPGActorLoss.forward)
    loop._learn = timed("learn_total", loop._learn)  # train() calls the loop module's


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cprofile", action="store_true")
    ap.add_argument("--backend", default="bullet", choices=["bullet", "native"])
    ap.add_argument("--rollout", default="stepwise", choices=["stepwise", "compiled"])
    args = ap.parse_args()
    if args.rollout == "compiled" and args.backend != "native":
        ap.error("--rollout compiled needs --backend native")
    torch.set_num_threads(args.threads)
    algo = cac.AlgoConfig(episodes=2, eval_every=10**12, eval_min_gap=10**12,
                          exploration={"kind": "action", "sigma": 0.2})  # fmt: skip
    state = cac.build(
        VirtualEnvConfig(backend=args.backend, rollout=args.rollout),
        CPGConfig(),
        ActorConfig(preset="taga"),
        CriticConfig(),
        algo,
        seed=0,
    )
    cac.train(state, algo)  # warm-up: compiled kernels loaded, units produced
    if args.rollout == "compiled":
        return compiled(state, algo, args)
    instrument()
    per_episode = []
    while len(per_episode) < args.episodes and state.episode < 200:
        TOTALS.clear()
        algo.episodes = state.episode + 1
        t0 = time.perf_counter()
        cac.train(state, algo)
        wall = time.perf_counter() - t0
        if state.history[-1]["episode_length_s"] >= 4.99:
            per_episode.append({"wall": wall, **TOTALS})
    n = len(per_episode)
    mean = {k: 1e3 * sum(e.get(k, 0.0) for e in per_episode) / n for k in per_episode[0]}
    physics = mean["physics_advance"]
    inner = physics + mean["cpg_interval"] + mean["env_pack"] + mean["env_check_action"]
    rows = {
        f"physics ({args.backend}): the seam's advance, one call per control interval": physics,
        "CPG: the compiled control-interval integration": mean["cpg_interval"],
        "env: output tensordict (_pack) and action check": mean["env_pack"]
        + mean["env_check_action"],
        "env: the rest of _step (loop, rewards, flags)": mean["env_step_total"] - inner,
        "rollout loop: the policy (actor + noise), buffers, the tensordict": (
            mean["rollout_total"] - mean["env_step_total"]
        ),
        "critic: its pass over the episode (targets and on-line EM, one compiled call)": mean[
            "critic_pass_total"
        ],
        "actor: loss (dQ/du, forward) + backward + optimiser step, metrics": mean["learn_total"]
        - mean["critic_pass_total"],
        "train loop, other": mean["wall"] - mean["rollout_total"] - mean["learn_total"],
    }
    print(f"{n} full-length episodes, mean wall {mean['wall']:.1f} ms per 5 s episode")
    print("| stage | ms per episode | share |\n|---|---|---|")
    for k, v in rows.items():
        print(f"| {k} | {v:.1f} | {100 * v / mean['wall']:.0f} % |")
    if args.cprofile:
        algo.episodes = state.episode + 1
        prof = cProfile.Profile()
        prof.runcall(cac.train, state, algo)
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
        print(buf.getvalue())
    print(json.dumps({"episodes": n, "torch_threads": args.threads,
                      "mean_wall_ms": round(mean["wall"], 1),
                      **{k: round(v, 1) for k, v in rows.items()}}))  # fmt: skip


def compiled(state, algo, args) -> None:
    """The compiled path's profile (see the module docstring)."""
    from physics_floor import recording, replay

    snapshot = copy.deepcopy(state)  # the same episodes again, step by step, for the floor
    instrument_compiled()
    per_episode, lengths = [], []
    while len(per_episode) < args.episodes and state.episode < 200:
        TOTALS.clear()
        algo.episodes = state.episode + 1
        t0 = time.perf_counter()
        cac.train(state, algo)
        wall = time.perf_counter() - t0
        lengths.append(state.history[-1]["episode_length_s"])
        if lengths[-1] >= 4.99:
            per_episode.append({"wall": wall, **TOTALS})
    snapshot.env.config = dataclasses.replace(snapshot.env.config, rollout="stepwise")
    algo.episodes = snapshot.episode + len(lengths)
    with recording() as calls:
        cac.train(snapshot, algo)
    assert [m["episode_length_s"] for m in snapshot.history[-len(lengths):]] == lengths
    full = sum(1 for x in lengths if x >= 4.99)
    physics = 1e3 * min(replay(calls) for _ in range(3)) * full / len(lengths)  # (all full)
    n = len(per_episode)
    mean = {k: 1e3 * sum(e.get(k, 0.0) for e in per_episode) / n for k in per_episode[0]}
    rows = {
        "physics (native) alone: the same episodes' resets and advances, replayed": physics / n,
        "compiled kernel: actor, CPG, body, reward, outputs (the physics included)": mean["kernel"],
        "the noise on u, drawn for the kernel by the exploration": mean["noise"],
        "the trajectory tensordict from the kernel's buffers": mean["stack"],
        "rollout, other (the reset, the plan)": mean["rollout_total"] - mean["kernel"]
        - mean["noise"] - mean["stack"],
        "critic: its pass over the episode (targets and on-line EM, one compiled call)": mean[
            "critic_pass_total"
        ],
        "actor: loss (dQ/du, forward) + backward + optimiser step, metrics": mean["learn_total"]
        - mean["critic_pass_total"],
        "train loop, other": mean["wall"] - mean["rollout_total"] - mean["learn_total"],
    }
    print(f"{n} full-length episodes, mean wall {mean['wall']:.1f} ms per 5 s episode "
          f"({mean['wall'] / rows[next(iter(rows))]:.1f}x its physics alone)")  # fmt: skip
    print("| stage | ms per episode | share |\n|---|---|---|")
    for k, v in rows.items():
        print(f"| {k} | {v:.1f} | {100 * v / mean['wall']:.0f} % |")
    print(json.dumps({"episodes": n, "torch_threads": args.threads, "rollout": "compiled",
                      "mean_wall_ms": round(mean["wall"], 1),
                      **{k: round(v, 1) for k, v in rows.items()}}))  # fmt: skip


if __name__ == "__main__":
    main()
