"""Benchmark every stage of the loop against raw PyBullet, in one run.

    python experiments/bench.py [--seconds 2]

Stages (rates in physics steps per second unless said; ratios to the raw rate):
raw ``stepSimulation`` on the biped URDF at the default physics step (the limit); the
body env step; the virtual system step (CPG + body, zero action); one on-line EM update
of the default critic (updates/s); one whole 5 s training episode (phase 1 and phase 2,
Taga's gains plus exploration noise, so that it lasts the full 5 s), at batch sizes 1
and 8 where the stage supports a batch (the learner runs one episode at a time: batch 1
only). Prints the platform and thread settings; the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_env import env_rate, raw_rate, step_rate  # noqa: E402

from cpgrl.algos.cpg_actor_critic import AlgoConfig, build, train  # noqa: E402
from cpgrl.cpg.feedback import ActorConfig  # noqa: E402
from cpgrl.cpg.network import CPGConfig  # noqa: E402
from cpgrl.envs.biped_physics import PhysicsConfig  # noqa: E402
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig  # noqa: E402
from cpgrl.ngnet.critic import CriticConfig, QCritic  # noqa: E402


def virtual_rate(batch: int, seconds: float) -> float:
    """Physics steps per second through the virtual system with a zero action."""
    bs = (batch,) if batch > 1 else ()
    env = VirtualBipedEnv(VirtualEnvConfig(episode_s=1e9), batch_size=bs)
    return step_rate(env, torch.zeros(*bs, 12), seconds)


def critic_rate(seconds: float) -> tuple[float, int]:
    critic = QCritic(CriticConfig())
    g = torch.Generator().manual_seed(0)
    n_in = critic.config.in_dim
    for _ in range(critic.config.ngnet.max_units * 3):  # fill the net towards its cap
        critic.net.update(
            torch.randn(n_in, generator=g, dtype=torch.float64) * 3, torch.randn(1, generator=g)
        )
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        critic.net.update(
            torch.randn(n_in, generator=g, dtype=torch.float64), torch.randn(1, generator=g)
        )
        n += 1
    return n / (time.perf_counter() - t0), critic.net.n_units


def episode_wall(episodes: int = 3) -> float:
    algo = AlgoConfig(episodes=episodes, eval_every=10**9, eval_min_gap=10**9, noise_sigma=0.2)
    state = build(
        VirtualEnvConfig(), CPGConfig(), ActorConfig(preset="taga"), CriticConfig(), algo, seed=0
    )
    out = train(state, algo, CPGConfig())
    full = [m["wall_s"] for m in out["history"] if m["episode_length_s"] >= 4.99]
    return min(full) if full else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    dt = PhysicsConfig.dt
    out = {"platform": platform.platform(), "python": platform.python_version(), "torch": torch.__version__,
           "torch_threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
           "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}  # fmt: skip
    raw = raw_rate(dt, args.seconds)
    out["raw_stepSimulation_per_s"] = round(raw, 1)
    for b in (1, 8):
        r = env_rate(dt, 5, b, args.seconds)
        out[f"body_env_b{b}_physics_steps_per_s"] = round(r, 1)
        out[f"body_env_b{b}_ratio"] = round(r / raw, 4)
        r = virtual_rate(b, args.seconds)
        out[f"virtual_b{b}_physics_steps_per_s"] = round(r, 1)
        out[f"virtual_b{b}_ratio"] = round(r / raw, 4)
    rate, units = critic_rate(args.seconds)
    out["critic_updates_per_s"] = round(rate, 1)
    out["critic_us_per_update"] = round(1e6 / rate, 1)
    out["critic_units"] = units
    wall = episode_wall()
    out["episode_5s_wall_s"] = round(wall, 3)
    out["episode_5s_physics_steps_per_s"] = round(5.0 / dt / wall, 1)
    out["episode_5s_ratio"] = round(5.0 / dt / wall / raw, 4)
    out["virtual_b8_over_b1_sim_throughput"] = round(
        out["virtual_b8_physics_steps_per_s"] / out["virtual_b1_physics_steps_per_s"], 3
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
