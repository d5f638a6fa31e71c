"""CMA-ES over the gains: from Taga's gains with a small step it walks at once; the
recipe runs end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cpgrl.baselines.cmaes import CMAESConfig, run_cmaes
from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion

ROOT = Path(__file__).resolve().parents[1]


def test_from_taga_gains_the_first_generation_walks():
    """Taga's gains with a small step: the first generation's mean walks; the search goes
    on past it (to its episode cap), the mean's walk tests feeding the result tracker,
    whose selection trials and walk tests are on the ledger beside the episodes."""
    from cpgrl.protocol import ProtocolConfig, TrialSetConfig

    crit = WalkCriterion(duration_s=10.0, window_s=5.0, min_touchdowns=3)
    small = ProtocolConfig(selection=TrialSetConfig(1, 1, 1), push_after_s=2.0,
                           push_impulses_ns=[20.0])  # fmt: skip
    out = run_cmaes(VirtualEnvConfig(episode_s=1.0), CPGConfig(), ActorConfig(preset="taga"),
                    CMAESConfig(episodes=30, sigma0=0.02, popsize=4), seed=0, criterion=crit,
                    protocol=small)  # fmt: skip
    assert out["walked"] and out["episodes_to_walk"] == 4 and out["episodes"] == 30
    assert out["result"]["episode"] == 4 and out["result"]["selection"]["trials"] == 3
    # 30 one-second episodes (34 intervals each), 7 walk tests of the mean (the last
    # generation is cut short), each as long as it ran
    b = out["budget"]
    assert b["train_sim_s"] == pytest.approx(30 * 34 * 0.03, abs=1e-3) and b["episodes"] == 30
    tests = [r["eval_time_s"] for r in out["history"] if "eval_time_s" in r]
    assert len(tests) == 7 and max(tests) == pytest.approx(334 * 0.03)
    walk_s = sum(tests)
    assert b["eval_sim_s"] == pytest.approx(walk_s + out["result"]["selection"]["sim_s"], abs=1e-3)
    assert [r["episode"] for r in out["history"]] == list(range(out["episodes"]))
    assert (
        max(
            abs(a - b)
            for a, b in zip(out["final_gains"], (1.5, 1.0, 1.5, 1.5, -3.0, 1.5, 3.0, 1.5))
        )
        < 0.1
    )


def test_recipe_runs(tmp_path):
    args = ["cmaes.episodes=6", "cmaes.popsize=3", "env.episode_s=0.5", "criterion.duration_s=1",
            "criterion.window_s=0.5", f"hydra.run.dir={tmp_path}"]  # fmt: skip
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train_cmaes.py"), *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 6 and summary["method"] == "cmaes"
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 7
    # again into the same folder: refused, and without suggesting a resume it does not have
    again = subprocess.run([sys.executable, str(ROOT / "experiments" / "train_cmaes.py"), *args],
                           capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert again.returncode != 0 and "this recipe has no resume" in again.stderr
    assert "resume=true" not in again.stderr
    from cpgrl import checkpoint

    state = checkpoint.load(tmp_path / "checkpoint.pt", method="cmaes")["state"]
    search = state["search"]
    assert search["episodes"] == 6 and search["method"].es.countiter == 2  # two generations of 3
    with pytest.raises(checkpoint.CheckpointError, match="cmaes"):
        checkpoint.load(tmp_path / "checkpoint.pt", method="cpg_actor_critic")
    # walk.py replays the final mean on the run's own system: its metrics to the bit
    replay = tmp_path / "replay"
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "walk.py"), f"from_run={tmp_path}",
                           "controller=final", "video.enabled=false", f"hydra.run.dir={replay}"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (replay / "metrics.json").read_text() == (
        tmp_path / "final" / "metrics.json"
    ).read_text()


def test_tiny_multirun(tmp_path):
    args = ["-m", "seed=0,1", "cmaes.episodes=3", "cmaes.popsize=3", "env.episode_s=0.5",
            "criterion.duration_s=1", "criterion.window_s=0.5", f"hydra.sweep.dir={tmp_path}"]  # fmt: skip
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train_cmaes.py"), *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    seeds = sorted(json.loads(p.read_text())["seed"] for p in tmp_path.glob("*/summary.json"))
    assert seeds == [0, 1]


def test_a_population_side_by_side_is_each_candidate_alone():
    """The generation's batched rollout gives each candidate exactly its own episode."""
    import numpy as np
    import torch

    from cpgrl.baselines.cmaes import population_returns
    from cpgrl.cpg.feedback import FeedbackActor, make_actor_module
    from cpgrl.envs.virtual import VirtualBipedEnv

    cfg = VirtualEnvConfig(episode_s=1.5)
    gains = np.random.default_rng(0).normal(0, 1.5, size=(5, 8))
    batch = population_returns(VirtualBipedEnv(cfg, batch_size=(5,)), gains)
    for g, got in zip(gains, batch):
        env = VirtualBipedEnv(cfg)
        with torch.no_grad():
            td = env.rollout(
                100, policy=make_actor_module(FeedbackActor(ActorConfig(gains=list(g))))
            )
        assert got["return"] == float(td["next", "reward"].double().sum())
        assert got["episode_length_s"] == float(td["next", "time"][-1])
