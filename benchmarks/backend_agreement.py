"""How often the native backend and PyBullet agree on the report set's trials
(docs/protocol.md, "Backend"): Taga's gains, and the results recorded by run folders.

    python benchmarks/backend_agreement.py                      # Taga's gains
    python benchmarks/backend_agreement.py multirun/benchmark/cmaes/seed1 ...

For each controller: the trials passed on each backend, and the trials where they differ
(kind, phase, push).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.protocol import controller_trials


def agreement(env, cpg, actor_cfg) -> dict:
    out = {}
    for backend in ("native", "bullet"):
        t0 = time.perf_counter()
        out[backend] = controller_trials(dataclasses.replace(env, backend=backend), cpg,
                                         FeedbackActor(actor_cfg), name="report")  # fmt: skip
        out[backend]["wall_s"] = round(time.perf_counter() - t0, 1)
    # a controller that fails the unperturbed walk test on a backend runs no trial there:
    # every trial counts as failed on it
    n = out["native"]["trials"]
    passed = {k: ([t["passed"] for t in out[k]["per_trial"]] or [False] * n) for k in out}
    plan = out["native"]["per_trial"] or out["bullet"]["per_trial"]
    differ = [{k: t[k] for k in ("kind", "index", "phase", "impulse_ns")} | {"native": x}
              for t, x, y in zip(plan, passed["native"], passed["bullet"]) if x != y]  # fmt: skip
    return {"native_walks": out["native"]["walks"], "bullet_walks": out["bullet"]["walks"],
            "native_passed": out["native"]["passed"], "bullet_passed": out["bullet"]["passed"],
            "trials": n, "agree": n - len(differ), "differ": differ,
            "bullet_walk_failures": out["bullet"]["walk_failures"],
            "wall_s": {k: out[k]["wall_s"] for k in out}}  # fmt: skip


def main() -> None:
    from cpgrl import runs
    from cpgrl.cpg.network import CPGConfig
    from cpgrl.envs.virtual import VirtualEnvConfig

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="*")
    a = p.parse_args()
    if not a.runs:
        print(json.dumps({"controller": "taga", **agreement(VirtualEnvConfig(), CPGConfig(),
                                                             ActorConfig(preset="taga"))}))  # fmt: skip
    for run in a.runs:
        c = runs.load_controller(run, "result")
        print(json.dumps({"controller": str(run), **agreement(c.env, c.cpg, c.actor)}), flush=True)


if __name__ == "__main__":
    main()
