"""Benchmark every stage of the loop, on both physics backends, against raw PyBullet, in
one run.

    python benchmarks/bench.py [--seconds 2] [--no-parallel]

Rates are physics steps per second (1 ms steps: simulated milliseconds per wall second;
a batch counts every sub-env's steps); every ratio is to the raw rate of this same run.

* ``raw``: bare ``stepSimulation`` on the biped URDF (PyBullet's limit);
  ``api_floor``: the three PyBullet calls any controller of this body makes per physics
  step (read the joint states, set the joint torques, step), nothing else;
* ``physics_<backend>_b<N>``: the physics seam's ``advance`` alone, N sub-envs, 30-step
  control intervals of random torques (sd 30 N m), each body reset every 0.3 s;
* ``virtual_feedback_<backend>_b<N>``: the virtual system (CPG + Taga's feedback + body,
  rewards, outputs) through ``fast_rollout``, N copies of Taga's controller side by side;
* ``body_env_b1``: ``TagaBipedEnv.step`` through torchrl's ``EnvBase.step`` (5 ms RL step,
  zero torques, PyBullet);
* ``critic``: one on-line EM update of the default critic (19 inputs, 100 units), and
  the critic's pass over a 5 s episode (167 steps, one compiled call);
* ``episode_5s_<backend>``: one whole 5 s training episode (the rollout, the critic's
  pass, the actor's step; Taga's gains plus exploration noise), wall seconds, torch at 1
  thread; ``..._b8``: per episode of a batch of 8 (``algo.rollout_batch=8``);
* ``cmaes_generation_<backend>``: one CMA-ES generation (10 candidates, 5 s episodes),
  wall seconds;
* ``parallel``: torchrl's ``ParallelEnv`` of 2 workers x 4 PyBullet virtual systems with
  the feedback actor, stepped through torchrl (unless ``--no-parallel``);
* ``floor``: each unit of work (a training episode at batch 1 and 8, an ES generation,
  the report test) compiled and step by step, as a ratio to the physics-only time of
  the same simulation (``bench_floor.py``), measured first, while the serial kernel runs.

The stages on the native backend run the compiled episode path where it applies
(``env.rollout=compiled``, the default: ``virtual_feedback_native_*``,
``episode_5s_native*``, ``cmaes_generation_native``).

Prints the platform and thread settings; the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import pybullet
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_env import env_rate, raw_rate  # noqa: E402
from bench_floor import measure as floor_measure  # noqa: E402

from cpgrl.algos.cpg_ac import AlgoConfig, build, train  # noqa: E402
from cpgrl.algos.critics import CriticConfig, NGnetCritic  # noqa: E402
from cpgrl.baselines.cmaes import population_returns  # noqa: E402
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, FeedbackPopulation, make_actor_module  # noqa: E402
from cpgrl.cpg.matsuoka import TAGA_GAINS  # noqa: E402
from cpgrl.cpg.network import CPGConfig  # noqa: E402
from cpgrl.envs.body import REFERENCE_Q0  # noqa: E402
from cpgrl.envs.physics import PhysicsConfig, make_physics  # noqa: E402
from cpgrl.envs.physics.bullet import BipedClient  # noqa: E402
from cpgrl.envs.terrain import Terrain  # noqa: E402
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig  # noqa: E402

BACKENDS = ("bullet", "native")


def api_floor_rate(seconds: float) -> float:
    """Physics steps per second of getJointStates + setJointMotorControlArray +
    stepSimulation on the biped, with zero torques (the floor of any controller)."""
    phys = BipedClient()
    get, put, step = phys._get_states, phys._set_motors, phys._step
    robot, joints, mode, zeros = phys.body, phys.joints, pybullet.TORQUE_CONTROL, [0.0] * 6
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            get(robot, joints)
            put(robot, joints, mode, forces=zeros)
            step()
        n += 1000
    return n / (time.perf_counter() - t0)


def physics_rate(backend: str, n: int, seconds: float) -> float:
    """Physics steps per second of the seam's ``advance`` alone (see the docstring)."""
    phys = make_physics(backend, n, PhysicsConfig(), Terrain())
    torques = np.random.default_rng(0).normal(0, 30, size=(10, 30, n, 6))
    active = np.ones(n, dtype=bool)
    q0, dq0 = np.tile(REFERENCE_Q0, (n, 1)), np.zeros((n, 6))
    phys.advance(torques[0], active)  # compiled, warm
    steps, wall = 0, 0.0
    while wall < seconds:
        phys.reset(np.arange(n), q0, dq0)
        t0 = time.perf_counter()
        for interval in torques:
            phys.advance(interval, active)
        wall += time.perf_counter() - t0
        steps += 300 * n
    phys.close()
    return steps / wall


def feedback_rate(backend: str, n: int, seconds: float) -> float:
    """Physics steps per second of the virtual system with Taga's controller (fast
    rollouts of 5 s; Taga's gains walk, so every sub-env runs the whole 5 s)."""
    env = VirtualBipedEnv(VirtualEnvConfig(backend=backend), batch_size=(n,) if n > 1 else ())
    policy = make_actor_module(FeedbackPopulation(torch.tensor([TAGA_GAINS] * n)))
    if n == 1:
        policy = make_actor_module(FeedbackActor(ActorConfig(preset="taga")))
    with torch.no_grad():
        env.fast_rollout(policy, 10)  # warm
        steps, wall = 0, 0.0
        while wall < seconds:
            t0 = time.perf_counter()
            td = env.fast_rollout(policy, env.config.max_steps, until="all")
            wall += time.perf_counter() - t0
            steps += int(td.shape[-1]) * env.config.n_substeps * n
    return steps / wall


def critic_rates(seconds: float) -> dict:
    critic = NGnetCritic(CriticConfig())
    g = torch.Generator().manual_seed(0)
    n_in = critic.config.in_dim
    for _ in range(critic.config.ngnet.max_units * 3):  # fill the net towards its cap
        critic.net.update(torch.randn(n_in, generator=g, dtype=torch.float64) * 3,
                          torch.randn(1, generator=g))  # fmt: skip
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        critic.net.update(torch.randn(n_in, generator=g, dtype=torch.float64),
                          torch.randn(1, generator=g))  # fmt: skip
        n += 1
    per_update = (time.perf_counter() - t0) / n
    from cpgrl.ngnet import online_em

    z = torch.randn(167, n_in, generator=g, dtype=torch.float64)
    r = torch.rand(167, generator=g, dtype=torch.float64)
    online_em.td_pass(critic.net, z, r, z[-1], 0.985, 10)  # compiled, warm
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        online_em.td_pass(critic.net, z, r, z[-1], 0.985, 10)
        k += 1
    return {"critic_us_per_update": round(1e6 * per_update, 1), "critic_units": critic.net.n_units,
            "critic_pass_ms_per_episode": round(1e3 * (time.perf_counter() - t0) / k, 2)}  # fmt: skip


def episode_wall(backend: str, batch: int = 1, batches: int = 4) -> float:
    """Wall seconds of one full-length (5 s) training episode: the fastest of those
    that reached the time limit; at batch > 1, per episode of the fastest batch whose
    episodes all reached the limit (else of any)."""
    kw = {"rollout_batch": batch, "episodes_per_update": batch} if batch > 1 else {}
    # no walk tests: eval_min_gap beyond any episode count
    algo = AlgoConfig(episodes=batch * batches, eval_every=10**12, eval_min_gap=10**12,
                      exploration={"kind": "action", "sigma": 0.2}, **kw)  # fmt: skip
    state = build(VirtualEnvConfig(backend=backend), CPGConfig(), ActorConfig(preset="taga"),
                  CriticConfig(), algo, seed=0)  # fmt: skip
    hist = train(state, algo)["history"]
    groups = [hist[i : i + batch] for i in range(0, len(hist), batch)]
    full = [g for g in groups if all(m["episode_length_s"] >= 4.99 for m in g)] or groups
    return min(sum(m["wall_s"] for m in g) / len(g) for g in full)


def cmaes_generation(backend: str, repeats: int = 3) -> float:
    env = VirtualBipedEnv(VirtualEnvConfig(backend=backend), batch_size=(10,))
    gains = np.asarray(TAGA_GAINS) + np.random.default_rng(0).normal(0, 0.3, size=(10, 8))
    population_returns(env, gains)  # warm
    t0 = time.perf_counter()
    for _ in range(repeats):
        population_returns(env, gains)
    return (time.perf_counter() - t0) / repeats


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
    out["floor"] = floor_measure()
    torch.set_num_threads(threads)
    # the body env and the critic (torch at this process's threads) before the native
    # kernel's parallel (OpenMP) pool first runs: its spinning threads then slow torch
    # ops (docs/speed.md, "Threads"); measured after it, the body env read 70 steps/s
    # where alone it reads ~8,000. Whether the later stages that run torch at the default
    # threads (virtual_feedback_*, parallel) lose to it too is not measured
    put("body_env_b1", env_rate(dt, 5, 1, args.seconds))
    out.update(critic_rates(args.seconds))
    for b in (1, 8, 64, 256):
        put(f"physics_native_b{b}", physics_rate("native", b, args.seconds))
    for b in (1, 8):
        put(f"physics_bullet_b{b}", physics_rate("bullet", b, args.seconds))
    for backend in BACKENDS:
        for b in (1, 8) if backend == "bullet" else (1, 8, 64):
            put(f"virtual_feedback_{backend}_b{b}", feedback_rate(backend, b, args.seconds))
    torch.set_num_threads(1)
    for backend in BACKENDS:
        out[f"episode_5s_{backend}_wall_s"] = round(episode_wall(backend), 4)
        out[f"episode_5s_b8_{backend}_wall_s_per_episode"] = round(episode_wall(backend, 8, 2), 4)
        out[f"cmaes_generation_{backend}_wall_s"] = round(cmaes_generation(backend), 3)
    torch.set_num_threads(threads)
    if not args.no_parallel:
        from torchrl.envs import ParallelEnv

        env = ParallelEnv(2, _ParallelMaker(4))
        put("parallel_2x4_bullet_feedback", _torchrl_feedback_rate(env, args.seconds))
        env.close()
    print(json.dumps({k: (None if v != v else v) for k, v in out.items()}))  # NaN: null


def _torchrl_feedback_rate(env, seconds: float) -> float:
    """Physics steps per second of ``env`` driven by Taga's feedback actor through
    torchrl's ``step`` (for envs that fast_rollout does not cover: ``ParallelEnv``)."""
    policy = make_actor_module(FeedbackActor(ActorConfig(preset="taga")))
    n_sub = VirtualEnvConfig().n_substeps
    with torch.no_grad():
        td = env.reset()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            td = env.step(policy(td))["next"]
            if td["done"].any():
                td = env.reset()
            n += 1
        return n * n_sub * td.batch_size.numel() / (time.perf_counter() - t0)


class _ParallelMaker:
    """Picklable env factory for ``ParallelEnv`` workers."""

    def __init__(self, batch: int):
        self.batch = batch

    def __call__(self):
        return VirtualBipedEnv(VirtualEnvConfig(episode_s=1e9), batch_size=(self.batch,))


if __name__ == "__main__":
    main()
