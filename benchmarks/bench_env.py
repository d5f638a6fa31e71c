"""Benchmark: the body env's step rate against raw PyBullet ``stepSimulation``.

    python benchmarks/bench_env.py [--seconds 3] [--n-substeps 5] [--batch 1]

Both are measured in this one run on the same URDF and physics step. The env's rate is
counted in physics steps per second (RL steps x n_substeps) so the ratio compares like
with like. The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import pybullet
import torch

from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv
from cpgrl.envs.physics import PhysicsConfig
from cpgrl.envs.physics.bullet import BipedClient


def raw_rate(dt: float, seconds: float) -> float:
    """Bare stepSimulation calls per second on the biped URDF (motors off, no forces)."""
    phys = BipedClient(PhysicsConfig(dt=dt))
    step = phys._step
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            step()
        n += 1000
    return n / (time.perf_counter() - t0)


def step_rate(env, action: torch.Tensor, seconds: float) -> float:
    """Physics steps per second through ``env.step`` with a constant action (any of the
    biped envs: the count is RL steps x n_substeps x sub-envs)."""
    td = env.reset()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        td["action"] = action
        td = env.step(td)["next"]
        if td["done"].any():
            td = env.reset()
        n += 1
    return n * env.config.n_substeps * env.n_envs / (time.perf_counter() - t0)


def env_rate(dt: float, n_substeps: int, batch: int, seconds: float) -> float:
    """Physics steps per second through ``TagaBipedEnv.step`` with zero torques."""
    cfg = BipedEnvConfig(physics=PhysicsConfig(dt=dt), n_substeps=n_substeps, episode_s=1e9)
    bs = (batch,) if batch > 1 else ()
    return step_rate(TagaBipedEnv(cfg, batch_size=bs), torch.zeros(*bs, 6), seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--dt", type=float, default=PhysicsConfig.dt)
    ap.add_argument("--n-substeps", type=int, default=BipedEnvConfig.n_substeps)
    ap.add_argument("--batch", type=int, default=1)
    args = ap.parse_args()
    raw = raw_rate(args.dt, args.seconds)
    env = env_rate(args.dt, args.n_substeps, args.batch, args.seconds)
    result = {
        "platform": platform.platform(),
        "torch_threads": torch.get_num_threads(),
        "pybullet_api": pybullet.getAPIVersion(),
        "dt_s": args.dt,
        "n_substeps": args.n_substeps,
        "batch": args.batch,
        "raw_stepSimulation_per_s": round(raw, 1),
        "env_physics_steps_per_s": round(env, 1),
        "env_rl_steps_per_s": round(env / args.n_substeps, 1),
        "ratio_env_over_raw": round(env / raw, 4),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
