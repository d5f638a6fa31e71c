"""TorchRL's PPO on both envs: a tiny budget end to end, and the recipe's run folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cpgrl.baselines.ppo import PPOConfig, build_modules, make_env, run_ppo
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion

ROOT = Path(__file__).resolve().parents[1]
CRIT = WalkCriterion(duration_s=1.0, window_s=0.5, min_touchdowns=0)


@pytest.mark.parametrize("kind,n_act,n_obs", [("torque", 6, 14), ("virtual", 12, 38)])
def test_modules_fit_the_env(kind, n_act, n_obs):
    env = make_env(kind, VirtualEnvConfig(), CPGConfig(), seed=0)
    td = env.reset()
    assert td["observation"].shape == (n_obs,)
    actor, _ = build_modules(env, PPOConfig(env=kind))
    with torch.no_grad():
        a = actor(td)["action"]
    assert a.shape == (n_act,) and env.action_spec.is_in(a)


@pytest.mark.parametrize("kind", ["torque", "virtual"])
def test_tiny_budget_runs_and_counts_episodes(kind):
    cfg = PPOConfig(
        env=kind, episodes=8, frames_per_batch=100, minibatch_size=50, epochs=2, eval_every=1
    )
    out = run_ppo(VirtualEnvConfig(episode_s=0.5), CPGConfig(), cfg, seed=0, criterion=CRIT)
    # episodes are counted from done flags: a 0.5 s limit is 17 steps, so 100 frames hold >= 5
    assert out["episodes"] >= 8 and out["history"][0]["episodes"] >= 5
    assert all("eval_walks" in h for h in out["history"])


def test_recipe_runs(tmp_path):
    args = ["ppo.env=torque", "ppo.episodes=6", "ppo.frames_per_batch=100", "ppo.minibatch_size=50",
            "ppo.epochs=1", "env.episode_s=0.5", "criterion.duration_s=1", "criterion.window_s=0.5",
            f"hydra.run.dir={tmp_path}"]  # fmt: skip
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train_ppo.py"), *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["method"] == "ppo_torque" and summary["episodes"] >= 6
    for name in ("config.yaml", "episodes.csv", "checkpoint.pt", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0


def test_tiny_multirun_over_both_envs(tmp_path):
    args = ["-m", "ppo.env=torque,virtual", "ppo.episodes=3", "ppo.frames_per_batch=60", "ppo.minibatch_size=30",
            "ppo.epochs=1", "env.episode_s=0.3", "criterion.duration_s=1", "criterion.window_s=0.5",
            f"hydra.sweep.dir={tmp_path}"]  # fmt: skip
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train_ppo.py"), *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    methods = sorted(json.loads(p.read_text())["method"] for p in tmp_path.glob("*/summary.json"))
    assert methods == ["ppo_torque", "ppo_virtual"]
