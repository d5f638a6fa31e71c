"""Summarise training run folders (train.py or train_cmaes.py) as a Markdown table.

    python experiments/summarize.py multirun/train/<date> [more folders ...]

Each argument is a run folder or a folder of run folders (a Hydra multirun). For each
run: seed, whether and when the walk test first passed, training wall seconds and
simulated seconds to that point, the final gains, and (train.py runs) the final
evaluation. A run still in progress is read from its episodes.csv. The last stdout line
is one JSON object with the aggregate (runs, walked, median and range of episodes to
walk).
"""

from __future__ import annotations

import csv
import json
import statistics
import sys
from pathlib import Path


def runs_in(path: Path) -> list[Path]:
    if (path / "episodes.csv").is_file():
        return [path]
    return sorted(p.parent for p in path.glob("*/episodes.csv"))


def read_run(run: Path) -> dict:
    with open(run / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    first = next((i for i, r in enumerate(rows) if r.get("eval_walks") == "True"), None)
    upto = rows[: first + 1] if first is not None else rows
    summary = (
        json.loads((run / "summary.json").read_text()) if (run / "summary.json").is_file() else {}
    )
    return {
        "run": run.name,
        "seed": summary.get("seed", ""),
        "episodes": len(rows),
        "episodes_to_walk": first + 1 if first is not None else None,
        "wall_s_to_walk": round(sum(float(r["wall_s"]) for r in upto), 1),
        "sim_s_to_walk": round(sum(float(r["episode_length_s"]) for r in upto), 1),
        "gains": [round(float(g), 2) for g in summary["final_gains"]]
        if "final_gains" in summary
        else [round(float(rows[-1][f"a{i}"]), 2) for i in range(1, 9)]
        if rows
        else [],
        "done": bool(summary),
        "summary": summary,
    }


def main(argv: list[str]) -> None:
    runs = [read_run(r) for a in argv for r in runs_in(Path(a))]
    print(
        "| run | seed | episodes | episodes to walk | wall s to walk | sim s to walk | final gains | final speed | largest push survived (fwd / back, N s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        final = r["summary"].get("final") or {}
        survived = (f"{final.get('largest_push_forward_ns')} / {final.get('largest_push_backward_ns')}"
                    if final else "")  # fmt: skip
        speed = final.get("speed_mps")
        print(f"| {r['run']} | {r['seed']} | {r['episodes']}{'' if r['done'] else ' (running)'} | "
              f"{r['episodes_to_walk'] or 'not yet' if not r['done'] else r['episodes_to_walk'] or 'no'} | "
              f"{r['wall_s_to_walk']} | {r['sim_s_to_walk']} | {r['gains']} | "
              f"{'' if speed is None else f'{speed:.3f}'} | {survived} |")  # fmt: skip
    walked = [r["episodes_to_walk"] for r in runs if r["episodes_to_walk"]]
    print(json.dumps({
        "runs": len(runs), "walked": len(walked),
        "median_episodes_to_walk": statistics.median(walked) if walked else None,
        "range_episodes_to_walk": [min(walked), max(walked)] if walked else None,
    }))  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
