"""benchmarks/fault_injection.py: SIGKILL at random moments and at chosen points, resume
with the README's command, and the uninterrupted run as the oracle."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def inject(tmp_path, kills: int, episodes: int, timeout: int) -> dict:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "fault_injection.py"), f"--kills={kills}",
         f"--episodes={episodes}", f"--out={tmp_path}"],
        capture_output=True, text=True, timeout=timeout, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def check(report: dict, kills: int) -> None:
    assert report["kills"] == kills and report["kills_missed"] == 0, report
    assert report["resume_failures"] == 0, report.get("first_failure")
    assert report["every_episode_once"] and report["lost_episodes"] == 0
    assert report["duplicated_episodes"] == 0 and report["scalar_logs_every_step_once"]
    assert report["identical"] and report["summary_identical"]


def test_four_kills_leave_the_uninterrupted_run(tmp_path):
    report = inject(tmp_path, kills=4, episodes=30, timeout=600)
    check(report, 4)
    assert report["kills_by_kind"]["checkpoint_write"] == 1
    assert report["kills_by_kind"]["final_eval_start"] == 1


@pytest.mark.slow
def test_twenty_kills_leave_the_uninterrupted_run(tmp_path):
    report = inject(tmp_path, kills=20, episodes=120, timeout=1800)
    check(report, 20)
