"""Each unit of work against its physics floor (issue 34), in one run.

    python benchmarks/bench_floor.py      # also a part of benchmarks/bench.py

For each unit of work, the wall time with the compiled episode path
(``env.rollout=compiled``) and with the step-by-step path (``stepwise``), and the
physics-only time of the same simulation (:mod:`physics_floor`: the same resets and
advances of the native physics seam, replayed alone); the ratios are wall / physics.

* ``episode_b1``: the default learner's training episode (the rollout, the critic's
  pass, the actor's dQ/du step; Taga's gains plus noise sigma 0.2 on u, so episodes
  run their full 5 s; no walk tests), per episode over 8 episodes;
* ``episode_b8``: the same, per episode of batches of 8 (``algo.rollout_batch=8``);
* ``es_generation``: one CMA-ES generation, 10 candidates (Taga's gains plus N(0, 0.3^2)),
  5 s episodes side by side (``population_returns``);
* ``report_test``: the protocol's robust-walk report test of Taga's controller (the 30 s
  walk test, then its 56 trials as one batched rollout, and their gait metrics).

torch at 1 thread, the serial physics kernel. The last stdout line is one JSON object.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from physics_floor import recording, replay  # noqa: E402

from cpgrl.algos.cpg_ac import AlgoConfig, build, train  # noqa: E402
from cpgrl.algos.critics import CriticConfig  # noqa: E402
from cpgrl.baselines.cmaes import population_returns  # noqa: E402
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor  # noqa: E402
from cpgrl.cpg.matsuoka import TAGA_GAINS  # noqa: E402
from cpgrl.cpg.network import CPGConfig  # noqa: E402
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig  # noqa: E402
from cpgrl.protocol import controller_trials  # noqa: E402


def _learner(rollout: str, batch: int, episodes: int):
    kw = {"rollout_batch": batch, "episodes_per_update": batch} if batch > 1 else {}
    algo = AlgoConfig(episodes=episodes, eval_every=10**12, eval_min_gap=10**12,
                      exploration={"kind": "action", "sigma": 0.2}, **kw)  # fmt: skip
    state = build(VirtualEnvConfig(backend="native", rollout=rollout), CPGConfig(),
                  ActorConfig(preset="taga"), CriticConfig(), algo, seed=0)  # fmt: skip
    return lambda: train(state, algo)


def _es(rollout: str):
    env = VirtualBipedEnv(VirtualEnvConfig(backend="native", rollout=rollout), batch_size=(10,))
    gains = np.asarray(TAGA_GAINS) + np.random.default_rng(0).normal(0, 0.3, size=(10, 8))
    return lambda: population_returns(env, gains)


def _report(rollout: str):
    cfg = VirtualEnvConfig(backend="native", rollout=rollout)
    actor = FeedbackActor(ActorConfig(preset="taga"))
    return lambda: controller_trials(cfg, CPGConfig(), actor, name="report")


WORK = {
    "episode_b1": (lambda r: _learner(r, 1, 8), 8),
    "episode_b8": (lambda r: _learner(r, 8, 16), 16),
    "es_generation": (_es, 1),
    "report_test": (_report, 1),
}


def _timed(make, rollout: str, repeats: int) -> float:
    """The fastest of ``repeats`` fresh runs (each built anew: the same work)."""
    best = np.inf
    for _ in range(repeats):
        fn = make(rollout)
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(repeats: int = 3) -> dict:
    torch.set_num_threads(1)
    out = {}
    for name, (make, units) in WORK.items():
        make("compiled")()  # warm: the compiled kernels loaded
        compiled = _timed(make, "compiled", repeats)
        stepwise = _timed(make, "stepwise", repeats)
        with recording() as calls:
            make("stepwise")()
        floor = min(replay(calls) for _ in range(repeats))
        out[name] = {"per_unit_s": {"compiled": round(compiled / units, 5),
                                    "stepwise": round(stepwise / units, 5),
                                    "physics": round(floor / units, 5)},
                     "ratio_to_physics": {"compiled": round(compiled / floor, 2),
                                          "stepwise": round(stepwise / floor, 2)}}  # fmt: skip
    return out


def main() -> None:
    out = measure()
    print("| work | compiled s | stepwise s | physics s | compiled / physics | stepwise / physics |")
    print("|---|---|---|---|---|---|")
    for k, v in out.items():
        p, r = v["per_unit_s"], v["ratio_to_physics"]
        print(f"| {k} | {p['compiled']:.4f} | {p['stepwise']:.4f} | {p['physics']:.4f} | "
              f"{r['compiled']:.2f} | {r['stepwise']:.2f} |")  # fmt: skip
    print(json.dumps(out))


if __name__ == "__main__":
    main()
