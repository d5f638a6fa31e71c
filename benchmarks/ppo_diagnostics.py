"""What each PPO run learned, from its own record: a table per run folder.

    python benchmarks/ppo_diagnostics.py multirun/benchmark/ppo_torque [--stand-s 4.9]

Per run (``episodes.csv`` and ``summary.json``): the frames and simulated seconds at the
first batch whose mean episode lasts at least ``--stand-s`` (the slot's whole 5 s: from
then on no episode ends early), and the last batch's return per episode, reward per
step, PPO's diagnostics (approximate KL, clip fraction, explained variance, sigma), the
final policy's walk-test distance and whether it fell. A Markdown table on stdout, then
one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from cpgrl import runs
from cpgrl.recipes.summarize import runs_in
from cpgrl.viz.curves import read_episodes


def diagnose(run: Path, stand_s: float) -> dict:
    ep = read_episodes(run / "episodes.csv")
    s = runs.read_summary(run)
    full = np.flatnonzero(ep["mean_episode_length_s"] >= stand_s)
    i = int(full[0]) if len(full) else None
    final = s.get("final") or {}
    return {"run": str(run), "seed": s.get("seed"),
            "full_slots_from_frames": None if i is None else int(ep["frames"][i]),
            "full_slots_from_train_s": None if i is None else float(ep["train_sim_s"][i]),
            **{k: round(float(ep[k][-1]), 4) for k in ("return_per_episode", "reward_per_step",
                                                        "kl_approx", "clip_fraction",
                                                        "explained_variance", "sigma")},
            "final_walks": final.get("walks"), "final_distance_m": final.get("walk_distance_m"),
            "final_fell_at_s": final.get("long_run_fell_at_s"), "wall_s": s.get("wall_s")}  # fmt: skip


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path, help="PPO run folders or folders of them")
    ap.add_argument("--stand-s", type=float, default=4.9)
    args = ap.parse_args(argv)
    out = [diagnose(r, args.stand_s) for f in args.folders for r in runs_in(f)]
    cols = ["seed", "full_slots_from_frames", "full_slots_from_train_s", "return_per_episode",
            "reward_per_step", "kl_approx", "clip_fraction", "explained_variance", "sigma",
            "final_walks", "final_distance_m", "final_fell_at_s"]  # fmt: skip
    print("| run | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for d in out:
        cells = [f"{d[c]:.3g}" if isinstance(d[c], float) else str(d[c]) for c in cols]
        print(f"| {Path(d['run']).parent.name}/{Path(d['run']).name} | " + " | ".join(cells) + " |")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
