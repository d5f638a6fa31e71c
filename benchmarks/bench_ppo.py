"""PPO's throughput, in frames (PPO steps summed over sub-envs) per wall second, against
the body's raw physics rate measured in the same run.

    python benchmarks/bench_ppo.py [--batches 2] [--envs 1 16 64] [--intervals 5 10 30] [--threads 1]
        [--minibatch 1024]    # experiment=ppo_walker's: --envs 64 --minibatch 4096

For each control interval (ms: physics steps per PPO step) and number of sub-envs, PPO-torque
as ``experiments/train_ppo.py`` builds it (native backend, VecNorm, TorchRL's collector and
ClipPPOLoss, 10 epochs of ``--minibatch``-frame minibatches): ``collect_fps`` is the collector alone
(rollouts of the current policy), ``train_fps`` the whole loop of ``run_ppo`` (collection,
GAE, the epochs of updates), each over ``--batches`` batches of one 5 s episode slot per
sub-env, after one warm-up batch. ``raw_pybullet_steps_per_s`` is bare ``stepSimulation``
and ``native_physics_steps_per_s`` the native seam at batch 1, for scale. The last stdout
line is one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench import physics_rate  # noqa: E402
from bench_env import raw_rate  # noqa: E402

from cpgrl.baselines.ppo import PPOConfig, build, frames_per_batch, run_ppo  # noqa: E402
from cpgrl.cpg.network import CPGConfig  # noqa: E402
from cpgrl.envs.virtual import VirtualEnvConfig  # noqa: E402
from cpgrl.recipes.runfolder import set_threads  # noqa: E402


def rates(interval_ms: int, envs: int, batches: int, minibatch: int = 1024) -> dict:
    env_cfg, cpg_cfg = VirtualEnvConfig(backend="native"), CPGConfig()
    cfg = PPOConfig(env="torque", n_substeps=interval_ms, num_envs=envs, minibatch_size=minibatch,
                    eval_every_frames=10**12, checkpoint_every=10**6)  # fmt: skip
    state = build(env_cfg, cpg_cfg, cfg, seed=0)
    fpb = frames_per_batch(state, cfg)
    it = iter(state.collector)
    next(it)  # warm
    t0 = time.perf_counter()
    for _ in range(batches):
        next(it)
    collect = batches * fpb / (time.perf_counter() - t0)
    run_ppo(state, env_cfg, cpg_cfg, dataclasses.replace(cfg, frames=fpb))  # warm
    state.wall_s = 0.0
    t0 = time.perf_counter()
    out = run_ppo(state, env_cfg, cpg_cfg, dataclasses.replace(cfg, frames=(batches + 1) * fpb))
    train = (out["frames"] - fpb) / (time.perf_counter() - t0)
    state.collector.shutdown()
    return {"interval_ms": interval_ms, "envs": envs, "minibatch": minibatch, "frames_per_batch": fpb,
            "collect_fps": round(collect), "train_fps": round(train),
            "physics_steps_per_s_collect": round(collect * interval_ms)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=2)
    ap.add_argument("--minibatch", type=int, default=1024, help="PPO's minibatch (frames)")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--intervals", type=int, nargs="+", default=[5, 10, 30])
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch's and the native kernel's (1: the serial kernel, as the recipes)",
    )
    args = ap.parse_args()
    set_threads(args.threads)  # as the recipes do (torch_threads, default 1)
    out = {"raw_pybullet_steps_per_s": round(raw_rate(0.001, 2.0)),
           "native_physics_steps_per_s": round(physics_rate("native", 1, 2.0)), "rows": []}  # fmt: skip
    for ms in args.intervals:
        for n in args.envs:
            row = rates(ms, n, args.batches, args.minibatch)
            print(row, flush=True)
            out["rows"].append(row)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
