"""The walk test's calibration on learned gaits (docs/protocol.md, "Calibration").

CMA-ES from small random gains on the tuning seeds 100.. to its first walk under a loose
walk test (the 30 s run, speed and touchdown counts, no debounce, no alternation or
stance rule), then each first walk judged by the benchmark's walk test: which pass, and
their stance fractions and alternation. Tuning seeds only: nothing here looks at the
report seeds 0-19.

    python benchmarks/calibrate_walk_test.py --seeds 12
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from cpgrl.baselines.cmaes import CMAESConfig, run_cmaes
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import controller_walk_test

KEYS = ("walks", "walk_failures", "stance_r", "stance_l", "alternation", "touchdowns_r",
        "touchdowns_l", "mean_speed_mps")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=12)
    a = p.parse_args()
    env = dataclasses.replace(VirtualEnvConfig(), backend="native")
    loose = WalkCriterion(min_alternation=0.0, min_stance=0.0, max_stance=1.0,
                          min_contact_s=0.0, min_gap_s=0.0)  # fmt: skip
    rows = []
    for seed in range(100, 100 + a.seeds):
        r = run_cmaes(env, CPGConfig(), ActorConfig(preset="random_small"),
                      CMAESConfig(episodes=1500, stop_on_walk=True), seed, loose)  # fmt: skip
        if not r["walked"]:
            rows.append({"seed": seed, "first_walk": None})
            continue
        m, _ = controller_walk_test(env, CPGConfig(), FeedbackActor(ActorConfig(gains=r["first_walk_gains"])))
        rows.append({"seed": seed, "first_walk": r["episodes_to_walk"], **{k: m[k] for k in KEYS}})
        print(json.dumps(rows[-1]), flush=True)
    walked = [r for r in rows if r["first_walk"] is not None]
    print(json.dumps({"seeds": a.seeds, "walked": len(walked),
                      "pass_the_walk_test": sum(r["walks"] for r in walked),
                      "stance_range": [min(min(r["stance_r"], r["stance_l"]) for r in walked),
                                       max(max(r["stance_r"], r["stance_l"]) for r in walked)]}))  # fmt: skip


if __name__ == "__main__":
    main()
