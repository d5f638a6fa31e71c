"""The same-objective check's table (cpgrl.objective, docs/ppo.md): for each reward
preset and fall rule of PPO-torque's body env (5 ms), the discounted value of Taga's
walk, a stand and a dive at a 0.5 s and a 2 s horizon, and which ranks first.

    python benchmarks/same_objective.py            # the table, as docs/ppo.md has it
    python benchmarks/same_objective.py --json     # the rows
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

from cpgrl.envs.biped_env import BipedEnvConfig
from cpgrl.envs.rewards import RewardConfig
from cpgrl.objective import same_objective

HORIZONS = (0.5, 2.0)
RULES = {"hip < 0.7 m (today's)": {},
         "hip < 0.9 m or a thigh past 90 deg (posture)": {"fall_height": 0.9,
                                                         "thigh_limit": math.pi / 2}}  # fmt: skip
PRESETS = {"paper": {"preset": "paper"}, "locomotion": {"preset": "locomotion"},
           "walker (cap 1.5 m/s)": {"preset": "walker"},
           "walker (cap 3 m/s)": {"preset": "walker", "forward_cap": 3.0}}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--duration", type=float, default=10.0, help="episode length (s)")
    args = ap.parse_args()
    base = BipedEnvConfig(backend="native", n_substeps=5)
    out = []
    for rname, rule in RULES.items():
        for pname, preset in PRESETS.items():
            cfg = dataclasses.replace(base, reward=RewardConfig(**preset), **rule)
            for row in same_objective(cfg, HORIZONS, args.duration):
                out.append({"reward": pname, "fall rule": rname, **row})
    if args.json:
        print(json.dumps(out, indent=1))
        return
    hs = " | ".join(f"value at {h:g} s (rank)" for h in HORIZONS)
    print(f"| reward | fall rule | behaviour | lasts, s | mean speed, m/s | lowest hip, m | "
          f"widest thigh, deg | reward per step | {hs} |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(HORIZONS))
    for r in out:
        vals = " | ".join(f"{r[f'value_{h:g}s']:.1f} ({r[f'rank_{h:g}s']})" for h in HORIZONS)
        print(f"| {r['reward']} | {r['fall rule']} | {r['behaviour']} | {r['lasts_s']:.2f} | "
              f"{r['mean_speed_mps']:.2f} | {r['min_hip_m']:.3f} | {r['max_thigh_deg']:.0f} | "
              f"{r['reward_per_step']:.3f} | {vals} |")  # fmt: skip


if __name__ == "__main__":
    main()
