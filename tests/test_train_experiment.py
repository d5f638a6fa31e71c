"""experiments/train.py end to end: run folder, summary line, resume, multirun, bad input."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ["algo.episodes=4", "algo.eval_every=2", "algo.checkpoint_every=2", "env.episode_s=0.5",
        "critic=ngnet_reduced", "video.enabled=false", "final_eval.duration_s=1",
        "final_eval.push_impulses_ns=[20]", "criterion.duration_s=1", "criterion.window_s=0.5"]  # fmt: skip


def train(args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "experiments" / "train.py"), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)  # fmt: skip


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_train_writes_run_folder_and_resumes(tmp_path):
    proc = train([*TINY, f"hydra.run.dir={tmp_path}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 4 and len(summary["final_gains"]) == 8
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    for name in (
        "config.yaml",
        "episodes.csv",
        "checkpoint.pt",
        "learning_curves.png",
        "learned/gait.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    first = rows(tmp_path / "episodes.csv")
    assert [int(r["episode"]) for r in first] == [0, 1, 2, 3]
    assert (tmp_path / "logs" / "scalars" / "return.csv").read_text().count("\n") == 4
    # resume with a larger budget: the old episodes stay, the new ones follow
    proc = train([*TINY, "algo.episodes=6", "resume=true", f"hydra.run.dir={tmp_path}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    after = rows(tmp_path / "episodes.csv")
    assert [int(r["episode"]) for r in after] == list(range(6))
    assert after[:4] == first
    assert (tmp_path / "logs" / "scalars" / "return.csv").read_text().count("\n") == 6


def test_multirun_over_seeds(tmp_path):
    proc = train(
        ["-m", "seed=0,1", *TINY, "algo.episodes=2", f"hydra.sweep.dir={tmp_path}"], timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summaries = sorted(tmp_path.glob("*/summary.json"))
    assert len(summaries) == 2
    seeds = sorted(json.loads(p.read_text())["seed"] for p in summaries)
    assert seeds == [0, 1]


def test_joblib_parallel_sweep(tmp_path):
    proc = train(["-m", "+sweep=local_parallel", "seed=0,1", *TINY, "algo.episodes=2",
                  f"hydra.sweep.dir={tmp_path}"], timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(tmp_path.glob("*/summary.json"))) == 2


def test_missing_checkpoint_and_unknown_key_fail_clearly(tmp_path):
    proc = train([*TINY, "resume=true", f"hydra.run.dir={tmp_path / 'nothing'}"])
    assert proc.returncode != 0 and "no checkpoint at" in proc.stderr
    proc = train([*TINY, "algo.episodez=3", f"hydra.run.dir={tmp_path / 'x'}"])
    assert proc.returncode != 0 and "episodez" in proc.stderr
    assert not (tmp_path / "x" / "episodes.csv").exists()


def test_from_taga_gains_the_first_walk_test_passes(tmp_path):
    """Taga's gains walk: the first walk test passes and first_walk/ is drawn."""
    args = ["actor.preset=taga", "algo.episodes=2", "algo.eval_every=1", "env.episode_s=0.5",
            "critic=ngnet_reduced", "video.enabled=false", "final_eval.duration_s=1",
            "final_eval.push_impulses_ns=[20]", "criterion.duration_s=3", "criterion.window_s=2",
            "criterion.min_touchdowns=1", f"hydra.run.dir={tmp_path}"]  # fmt: skip
    proc = train(args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["walked"] and summary["episodes_to_walk"] == 1
    assert 1.2 < summary["first_walk_speed_mps"] < 1.45
    assert (tmp_path / "first_walk" / "gait.png").stat().st_size > 0
