"""experiments/walk.py end to end: the run folder and the metrics line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(args, tmp_path):
    return subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "walk.py"), f"hydra.run.dir={tmp_path}", *args],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip


def test_walk_writes_run_folder_and_metrics(tmp_path):
    proc = run(["duration_s=3", "video.seconds=0.3"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads(proc.stdout.strip().splitlines()[-1])
    # Taga's gains do not fall; 3 s is about 4 m at 1.3 m/s
    assert metrics["fell"] is False and 3.0 < metrics["distance_m"] < 5.0
    for name in (
        "config.yaml",
        "metrics.json",
        "trajectory.npz",
        "gait.png",
        "timeseries.png",
        "walk.gif",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert json.loads((tmp_path / "metrics.json").read_text()) == metrics


def test_walk_rejects_bad_gains(tmp_path):
    proc = run(["actor.gains=[1,2,3]", "video.enabled=false"], tmp_path)
    assert proc.returncode != 0
    assert "actor.gains needs 8 numbers" in proc.stderr
