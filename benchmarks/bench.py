"""Benchmark every stage of the loop against raw PyBullet, in one run.

    python benchmarks/bench.py [--seconds 2] [--no-parallel]

Stages (rates in physics steps per second, i.e. simulated milliseconds per wall second,
unless said; every ratio is to the raw rate of this same run):

* ``raw``: bare ``stepSimulation`` on the biped URDF at the default physics step (the
  limit); ``api_floor``: the three PyBullet calls any controller of this body makes per
  physics step (read the joint states, set the joint torques, step), nothing else;
* ``body_env``: ``TagaBipedEnv.step`` (5 ms RL step, zero torques);
* ``virtual``: ``VirtualBipedEnv.step`` with a zero action (CPG + body; it falls and
  resets every 0.3 s, so resets are in the number);
* ``virtual_feedback``: the virtual system driven by Taga's feedback actor (CPG +
  feedback + body: the actor's TorchRL module in the loop; it walks, no resets);
* ``critic``: one on-line EM update of the default critic (19 inputs, 100 units);
* ``episode``: one whole 5 s training episode (phase 1 and phase 2, Taga's gains plus
  exploration noise), wall seconds, with torch at 1 and at 2 threads; at batch 8
  (``algo.rollout_batch=8``) the wall time per episode of a batch;
* ``parallel``: torchrl's ``ParallelEnv`` of 2 workers x 4 clients of the
  virtual-feedback loop (the second core), unless ``--no-parallel``.

Batch 1 and 8 where a stage has a batch. Prints the platform and thread settings; the
last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import pybullet
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_env import env_rate, raw_rate, step_rate  # noqa: E402

from cpgrl.algos.cpg_actor_critic import AlgoConfig, build, train  # noqa: E402
from cpgrl.algos.critics import CriticConfig, NGnetCritic  # noqa: E402
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, make_actor_module  # noqa: E402
from cpgrl.cpg.network import CPGConfig  # noqa: E402
from cpgrl.envs.physics import PhysicsConfig  # noqa: E402
from cpgrl.envs.physics.bullet import BipedClient  # noqa: E402
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig  # noqa: E402


def api_floor_rate(seconds: float) -> float:
    """Physics steps per second of getJointStates + setJointMotorControlArray +
    stepSimulation on the biped, with zero torques (the floor of any controller)."""
    phys = BipedClient()
    get, put, step = phys._get_states, phys._set_motors, phys._step
    body, joints, mode, zeros = phys.body, phys.joints, pybullet.TORQUE_CONTROL, [0.0] * 6
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            get(body, joints)
            put(body, joints, mode, forces=zeros)
            step()
        n += 1000
    return n / (time.perf_counter() - t0)


def _virtual_env(batch: int = 1) -> VirtualBipedEnv:
    """The virtual system without a time limit, batch ``()`` or ``(batch,)``."""
    bs = (batch,) if batch > 1 else ()
    return VirtualBipedEnv(VirtualEnvConfig(episode_s=1e9), batch_size=bs)


def virtual_rate(batch: int, seconds: float) -> float:
    """Physics steps per second through the virtual system with a zero action."""
    env = _virtual_env(batch)
    return step_rate(env, torch.zeros(*env.batch_size, 12), seconds)


def feedback_rate(env, seconds: float) -> float:
    """Physics steps per second of ``env`` (a virtual system, possibly in a torchrl
    ``ParallelEnv``) driven by Taga's feedback actor, step by step."""
    policy = make_actor_module(FeedbackActor(ActorConfig(preset="taga")))
    n_sub = VirtualEnvConfig().n_substeps
    with torch.no_grad():
        td = env.reset()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            td = env.step(policy(td))["next"]
            if td["done"].any():  # Taga's gains walk: this does not happen
                td = env.reset()
            n += 1
        rate = n * n_sub * td.batch_size.numel() / (time.perf_counter() - t0)
    return rate


def critic_rate(seconds: float) -> tuple[float, int]:
    critic = NGnetCritic(CriticConfig())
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


def episode_wall(batch: int = 1, batches: int = 4) -> float:
    """Wall seconds of one full-length (5 s) training episode: the fastest of those
    that reached the time limit at batch 1; at batch > 1, the fastest batch's wall time
    per episode, over batches whose episodes all reached the time limit (else all)."""
    kw = {}
    if batch > 1:
        if "rollout_batch" not in AlgoConfig.__dataclass_fields__:
            return float("nan")  # an older cpgrl (the "before" run): no batched rollouts
        kw = {"rollout_batch": batch, "episodes_per_update": batch}
    # no walk tests: eval_min_gap beyond any episode count (the first episode's distance
    # from the initial last_eval is 10**9)
    algo = AlgoConfig(
        episodes=batch * batches, eval_every=10**12, eval_min_gap=10**12, noise_sigma=0.2, **kw
    )
    state = build(
        VirtualEnvConfig(), CPGConfig(), ActorConfig(preset="taga"), CriticConfig(), algo, seed=0
    )
    hist = train(state, algo)["history"]
    groups = [hist[i : i + batch] for i in range(0, len(hist), batch)]
    full = [g for g in groups if all(m["episode_length_s"] >= 4.99 for m in g)] or groups
    return min(sum(m["wall_s"] for m in g) / len(g) for g in full)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--no-parallel", action="store_true")
    args = ap.parse_args()
    dt = PhysicsConfig.dt
    threads = torch.get_num_threads()
    out = {"platform": platform.platform(), "python": platform.python_version(), "torch": torch.__version__,
           "torch_threads": threads, "cpu_count": os.cpu_count(),
           "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}  # fmt: skip
    print(json.dumps(out), file=sys.stderr)
    raw = raw_rate(dt, args.seconds)
    out["raw_stepSimulation_per_s"] = round(raw, 1)

    def put(name, rate):
        out[f"{name}_physics_steps_per_s"] = round(rate, 1)
        out[f"{name}_ratio"] = round(rate / raw, 4)

    put("api_floor", api_floor_rate(args.seconds))
    for b in (1, 8):
        put(f"body_env_b{b}", env_rate(dt, 5, b, args.seconds))
        put(f"virtual_b{b}", virtual_rate(b, args.seconds))
        put(f"virtual_feedback_b{b}", feedback_rate(_virtual_env(b), args.seconds))
    rate, units = critic_rate(args.seconds)
    out["critic_updates_per_s"] = round(rate, 1)
    out["critic_us_per_update"] = round(1e6 / rate, 1)
    out["critic_units"] = units
    for th in (1, 2):
        torch.set_num_threads(th)
        out[f"episode_5s_wall_s_threads{th}"] = round(episode_wall(), 3)
    torch.set_num_threads(threads)
    wall = out["episode_5s_wall_s_threads1"]
    put("episode_5s_b1", 5.0 / dt / wall)
    torch.set_num_threads(1)
    wall8 = episode_wall(batch=8, batches=2)
    torch.set_num_threads(threads)
    out["episode_5s_b8_wall_s_per_episode"] = round(wall8, 3)
    put("episode_5s_b8", 5.0 / dt / wall8)
    if not args.no_parallel:
        from torchrl.envs import ParallelEnv

        env = ParallelEnv(2, _ParallelMaker(4))
        put("virtual_feedback_parallel2x4", feedback_rate(env, args.seconds))
        env.close()
    for name in ("virtual", "virtual_feedback", "episode_5s"):
        b1 = out[f"{name}_b1_physics_steps_per_s"]
        out[f"{name}_b8_over_b1_sim_throughput"] = round(
            out[f"{name}_b8_physics_steps_per_s"] / b1, 3
        )
    if not args.no_parallel:
        out["virtual_feedback_parallel2x4_over_b1_sim_throughput"] = round(
            out["virtual_feedback_parallel2x4_physics_steps_per_s"]
            / out["virtual_feedback_b1_physics_steps_per_s"],
            3,
        )
    print(json.dumps({k: (None if v != v else v) for k, v in out.items()}))  # NaN: null


class _ParallelMaker:
    """Picklable env factory for ``ParallelEnv`` workers."""

    def __init__(self, batch: int):
        self.batch = batch

    def __call__(self):
        return _virtual_env(self.batch)


if __name__ == "__main__":
    main()
