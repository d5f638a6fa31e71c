"""The robustness battery: trial outcomes against runs alone, the gait classes against
hand-made contact patterns, the bands, the recipe end to end (also from a run folder)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.terrain import TerrainConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.evaluate import evaluate_walk
from cpgrl.robustness import BatteryConfig, gait_window, headline, run_battery

ROOT = Path(__file__).resolve().parents[1]
TAGA = FeedbackActor(ActorConfig(preset="taga"))
SMALL = BatteryConfig(push_impulses_ns=[20.0], slopes_deg=[0.0, 6.0], steps_m=[0.03],
                      loads_percent=[0.0, 30.0], u0_values=[5.5], sweep_min=5.3,
                      sweep_max=5.7, sweep_step=0.2, hold_s=2.0)  # fmt: skip


def test_gait_classes_by_hand():
    t = np.arange(0, 4, 0.01)
    walk = np.stack([(t % 1) < 0.6, ((t + 0.5) % 1) < 0.6], -1).astype(float)  # overlap
    run = np.stack([(t % 1) < 0.4, ((t + 0.5) % 1) < 0.4], -1).astype(float)  # gaps
    for contact, gait, flight in ((walk, "walk", 0.0), (run, "run", 0.2)):
        traj = {"time": t, "contact": contact, "hip_pos": np.stack([1.5 * t, t * 0], -1)}
        g = gait_window(traj, 1.0, 3.0)
        assert g["gait"] == gait and g["flight"] == pytest.approx(flight, abs=0.02)
        assert g["speed_mps"] == pytest.approx(1.5)


def test_battery_trials_are_the_runs_alone():
    """Each trial equals the same run made alone (a slope on its own terrain, a load as
    an env perturbation); Taga's gains walk on flat ground and fall on +6 degrees."""
    out = run_battery(VirtualEnvConfig(), CPGConfig(), TAGA, SMALL)
    flat = evaluate_walk(VirtualEnvConfig(), CPGConfig(), TAGA)
    up = evaluate_walk(VirtualEnvConfig(terrain=TerrainConfig(kind="slope", slope_deg=6.0)),
                       CPGConfig(), TAGA)  # fmt: skip
    assert out["slopes"]["+0"]["survived"] and not flat["fell"]
    assert out["slopes"]["+6"]["survived"] == (not up["fell"]) is False
    assert out["slopes"]["+0"]["distance_m"] == pytest.approx(flat["distance_m"])
    assert out["loads"]["+0%"]["distance_m"] == pytest.approx(flat["distance_m"])
    assert set(out["pushes"]) == {"+20", "-20"} and out["pushes"]["+20"]["survived"]
    assert out["u0_from_rest"]["5.5"]["gait"] == "walk"
    levels = [r["u0"] for r in out["u0_sweep"]["up"]]
    assert levels == [5.5, 5.7]  # from the controller's own u0 up
    head = headline(out)
    assert head["slopes_survived_deg"] == [0.0, 0.0] and head["loads_survived_percent"][0] == 0.0


def test_the_recipe_on_a_run_folder(tmp_path):
    """robustness.py from_run= takes the run's controller and config; one JSON, one figure."""
    train = [sys.executable, str(ROOT / "experiments" / "train.py"), "actor.preset=taga",
             "algo.episodes=1", "env.episode_s=0.3", "video.enabled=false", "evaluation.long_s=1",
             "evaluation.push_impulses_ns=[20]", "criterion.duration_s=2", "criterion.window_s=1",
             f"hydra.run.dir={tmp_path / 'run'}"]  # fmt: skip
    assert subprocess.run(train, capture_output=True, cwd=ROOT, timeout=300).returncode == 0
    cmd = [sys.executable, str(ROOT / "experiments" / "robustness.py"),
           f"from_run={tmp_path / 'run'}", "controller=final", "criterion.duration_s=2",
           "criterion.window_s=1", "battery.push_impulses_ns=[20]", "battery.slopes_deg=[0]",
           "battery.steps_m=[0.01]", "battery.loads_percent=[10]", "battery.u0_values=[5.5]",
           "battery.sweep_min=5.5", "battery.sweep_max=5.5", "battery.hold_s=1",
           f"hydra.run.dir={tmp_path / 'rob'}"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    head = json.loads(proc.stdout.strip().splitlines()[-1])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert head["gains"] == pytest.approx(summary["final_gains"], abs=1e-5)  # the run's own
    assert "final controller" in head["controller"]
    full = json.loads((tmp_path / "rob" / "robustness.json").read_text())
    # the same controller, exactly: the flat-ground trial is the run's own walk test
    assert full["trials"]["slopes"]["+0"]["distance_m"] == summary["final"]["walk_distance_m"]
    assert (tmp_path / "rob" / "robustness.png").stat().st_size > 10_000
