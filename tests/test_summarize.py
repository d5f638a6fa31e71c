"""experiments/summarize.py on synthetic run folders with known answers."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fake_run(folder: Path, walk_at: int | None, n: int = 6, seed: int = 0) -> None:
    folder.mkdir(parents=True)
    with open(folder / "episodes.csv", "w", newline="") as f:
        cols = [
            "episode",
            "episode_length_s",
            "wall_s",
            *[f"a{i}" for i in range(1, 9)],
            "eval_walks",
        ]
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for e in range(n):
            w.writerow({"episode": e, "episode_length_s": 1.0, "wall_s": 0.5, **{f"a{i}": i for i in range(1, 9)},
                        "eval_walks": "True" if e == walk_at else ("False" if e % 2 else "")})  # fmt: skip
    (folder / "summary.json").write_text(json.dumps({"seed": seed}))


def test_summary_counts_episodes_to_walk(tmp_path):
    fake_run(tmp_path / "sweep" / "s0", walk_at=3, seed=0)
    fake_run(tmp_path / "sweep" / "s1", walk_at=1, seed=1)
    fake_run(tmp_path / "sweep" / "s2", walk_at=None, seed=2)
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "summarize.py"), str(tmp_path / "sweep")],
                          capture_output=True, text=True, check=True)  # fmt: skip
    agg = json.loads(proc.stdout.strip().splitlines()[-1])
    assert agg == {
        "runs": 3,
        "walked": 2,
        "median_episodes_to_walk": 3.0,
        "range_episodes_to_walk": [2, 4],
    }
    table = proc.stdout.splitlines()
    s0 = next(line for line in table if line.startswith("| s0 "))
    assert "| 4 | 2.0 | 4.0 |" in s0  # 4 episodes to walk, 4 x 0.5 s wall, 4 x 1 s simulated
