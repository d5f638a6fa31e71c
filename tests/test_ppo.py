"""TorchRL's PPO on the biped: the policies, the control interval, frame and episode
counts, CPG-PPO's distribution, and the recipe's exact resume after a kill."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cpgrl.baselines.ppo import (
    DIAGNOSTICS,
    MirroredNormal,
    PPOConfig,
    build,
    env_config,
    episode_returns,
    frames_per_batch,
    run_ppo,
)
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion

ROOT = Path(__file__).resolve().parents[1]
CRIT = WalkCriterion(duration_s=1.0, window_s=0.5, min_touchdowns=0)
NATIVE = VirtualEnvConfig(backend="native", episode_s=0.1)


@pytest.mark.parametrize("kind,n_act,n_obs,dt", [("torque", 6, 14, 0.005), ("virtual", 12, 38, 0.03),
                                                 ("cpg", 12, 38, 0.03)])  # fmt: skip
def test_policies_fit_their_env_and_interval(kind, n_act, n_obs, dt):
    state = build(NATIVE, CPGConfig(), PPOConfig(env=kind, num_envs=2), seed=0)
    assert state.env.base_env.config.control_dt == pytest.approx(dt)
    td = state.env.reset()
    assert td["observation"].shape == (2, n_obs)
    with torch.no_grad():
        a = state.actor(td)["action"]
    assert a.shape == (2, n_act) and torch.isfinite(a).all()
    if kind != "cpg":
        assert state.env.action_spec.is_in(a)


def test_the_control_interval_is_the_ppo_setting():
    for n, dt in ((5, 0.005), (10, 0.010), (30, 0.030)):
        cfg = env_config("torque", NATIVE, PPOConfig(env="torque", n_substeps=n))
        assert cfg.control_dt == pytest.approx(dt)


def test_mirrored_normal_is_the_cpg_actor_critics_exploration():
    """Extensor noise mirrors the flexor's; the density and entropy are the six flexor
    Normals' (closed form)."""
    g = torch.Generator().manual_seed(0)
    loc, scale = torch.randn(5, 12, generator=g), torch.rand(5, 6, generator=g) + 0.2
    d = MirroredNormal(loc, scale)
    u = d.sample((3,))
    eps = u - loc
    torch.testing.assert_close(eps[..., 1::2], -eps[..., 0::2])
    want = torch.distributions.Normal(loc[..., 0::2], scale).log_prob(u[..., 0::2]).sum(-1)
    torch.testing.assert_close(d.log_prob(u), want)
    torch.testing.assert_close(
        d.entropy(), (0.5 * math.log(2 * math.pi * math.e) + scale.log()).sum(-1)
    )
    assert torch.equal(d.deterministic_sample, loc)


def test_cpg_ppo_mean_is_the_feedback_actor():
    state = build(NATIVE, CPGConfig(), PPOConfig(env="cpg", num_envs=2, init_sigma=0.3), seed=0,
                  actor_cfg=ActorConfig(preset="taga"))  # fmt: skip
    td = state.env.reset()
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        a = state.actor(td)["action"]
    want = FeedbackActor(ActorConfig(preset="taga"))(td["sensors"], td["cpg", "y"])
    torch.testing.assert_close(a, want)
    torch.testing.assert_close(state.actor.module[0].module.log_scale.exp(), torch.full((6,), 0.3))


def test_frames_and_episodes_are_counted_per_slot():
    """0.1 s episodes at 5 ms are 20 steps: a batch is 3 x 20 frames, and a body that
    cannot fall in 0.1 s ends exactly one episode per sub-env per batch."""
    cfg = PPOConfig(env="torque", num_envs=3, frames=120, epochs=1, minibatch_size=30,
                    eval_every_frames=60)  # fmt: skip
    state = build(NATIVE, CPGConfig(), cfg, seed=0)
    assert frames_per_batch(state, cfg) == 60
    out = run_ppo(state, NATIVE, CPGConfig(), cfg, CRIT)
    assert [h["frames"] for h in out["history"]] == [60, 120]
    assert [h["episodes"] for h in out["history"]] == [3, 6]
    assert all("eval_walks" in h for h in out["history"])  # a walk test every 60 frames
    for h in out["history"]:  # the diagnostics, finite; one episode per slot: the same return
        assert all(math.isfinite(h[k]) for k in DIAGNOSTICS) and h["sigma"] > 0
        assert h["return_per_episode"] == pytest.approx(h["mean_episode_return"], rel=1e-5)
    assert out["history"][1]["wall_s"] > out["history"][0]["wall_s"] > 0
    # a run whose budget is spent (resumed after a failure in its final evaluation)
    # trains no further batch
    again = run_ppo(state, NATIVE, CPGConfig(), cfg, CRIT)
    assert again["frames"] == 120 and len(again["history"]) == 2


def test_episode_returns_split_each_slot_at_its_dones():
    r = torch.tensor([[1.0, 2.0, 3.0, 4.0], [1.0, 1.0, 1.0, 1.0]])
    d = torch.tensor([[False, True, False, True], [False, False, False, False]])
    assert episode_returns(r, d).tolist() == [3.0, 7.0]  # the unfinished slot counts no episode


def test_horizons_set_the_discounts_and_refuse_a_second_setting():
    assert PPOConfig().discounts(0.005) == (0.99, 0.95)
    g, lam = PPOConfig(horizon_s=2.0, gae_horizon_s=0.5).discounts(0.005)
    assert g == pytest.approx(0.9975) and lam == pytest.approx(0.99)
    with pytest.raises(ValueError, match="ppo.horizon_s replaces ppo.gamma"):
        PPOConfig(horizon_s=2.0, gamma=0.995)
    with pytest.raises(ValueError, match="must exceed the control interval"):
        PPOConfig(horizon_s=0.004).discounts(0.005)


def test_the_policy_has_its_own_step_and_an_orthogonal_start():
    """``actor_lr``: the policy's group steps at its own rate (and anneals from it);
    ``orthogonal_init``: every hidden layer's rows orthonormal times sqrt 2, the mean
    head's times 0.01, so the initial mean torques are small."""
    cfg = PPOConfig(env="torque", num_envs=2, actor_lr=0.03, separate_clip=True,
                    orthogonal_init=True)  # fmt: skip
    state = build(NATIVE, CPGConfig(), cfg, seed=0)
    assert [g["lr"] for g in state.optim.param_groups] == [0.03, cfg.lr]
    layers = [m for m in state.actor.modules() if isinstance(m, torch.nn.Linear)]
    for k, layer in enumerate(layers):
        w = layer.weight.detach().double()
        gain = 0.01 if k == len(layers) - 1 else math.sqrt(2)
        rows_ = min(w.shape)
        gram = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
        torch.testing.assert_close(gram, gain**2 * torch.eye(rows_, dtype=torch.float64), atol=1e-5,
                                   rtol=0)  # float32 weights
        assert not layer.bias.any()
    td = state.env.reset()
    state.actor(td)
    assert td["loc"].abs().max() < 0.05  # of the +-1 pre-tanh range


def test_the_walk_test_interval_defaults_per_kind_in_simulated_time():
    """Left unset, the walk-test interval is 300 simulated seconds at the 30 ms frames of
    ``virtual`` and ``cpg`` and 1,250 simulated seconds at torque's 5 ms; set, it is what
    was set; a checkpoint interval below 1 is refused before a run starts."""
    for kind, dt, sim_s in (("torque", 0.005, 1250), ("virtual", 0.03, 300), ("cpg", 0.03, 300)):
        assert PPOConfig(env=kind).eval_interval * dt == pytest.approx(sim_s)
        assert PPOConfig(env=kind, eval_every_frames=80).eval_interval == 80
    with pytest.raises(ValueError, match="checkpoint_every"):
        PPOConfig(checkpoint_every=0)


def ppo(args, env=None, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "experiments" / "train_ppo.py"), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=env)  # fmt: skip


TINY = ["ppo.num_envs=2", "ppo.epochs=2", "ppo.minibatch_size=40", "ppo.eval_every_frames=80",
        "ppo.checkpoint_every=1", "env.episode_s=0.2", "criterion.duration_s=1",
        "criterion.window_s=0.5", "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]"]  # fmt: skip


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


# (the CPG policy's case was slow-marked for CI's time until the tests ran on both cores)
@pytest.mark.parametrize("kind", ["torque", "cpg"])
def test_a_killed_run_resumes_to_the_uninterrupted_one(tmp_path, kind):
    """SIGKILL after the third batch's row (before its checkpoint), then resume=true: the
    log, the counts and the final policy's evaluation are the uninterrupted run's."""
    args = [*TINY, f"ppo.env={kind}", "ppo.frames=400"]
    ref = ppo([*args, f"hydra.run.dir={tmp_path / 'ref'}"])
    assert ref.returncode == 0, ref.stderr[-3000:]
    killed = ppo([*args, f"hydra.run.dir={tmp_path / 'run'}"],
                 env={**os.environ, "CPGRL_FAULT": "episode:3"})  # fmt: skip
    assert killed.returncode == -9
    resumed = ppo(["resume=true", f"hydra.run.dir={tmp_path / 'run'}"])
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert rows(tmp_path / "run" / "episodes.csv") == rows(tmp_path / "ref" / "episodes.csv")
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("run", "ref"))
    for key in ("frames", "episodes", "final", "final_gains", "first_walk"):
        assert a[key] == b[key], key
    assert (tmp_path / "run" / "ppo_curves.png").stat().st_size > 0  # the diagnostics' figure
    # walk.py replays the saved final policy on the run's env: its metrics to the bit
    replay = subprocess.run([sys.executable, str(ROOT / "experiments" / "walk.py"),
                             f"from_run={tmp_path / 'ref'}", "controller=final", "video.enabled=false",
                             f"hydra.run.dir={tmp_path / 'replay'}"], capture_output=True, text=True,
                            timeout=300, cwd=ROOT)  # fmt: skip
    assert replay.returncode == 0, replay.stderr[-3000:]
    assert ((tmp_path / "replay" / "metrics.json").read_text()
            == (tmp_path / "ref" / "final" / "metrics.json").read_text())  # fmt: skip
    # whole batches of 2 slots: 2 x 40 steps of 5 ms (torque), 2 x 7 of 30 ms (cpg)
    assert a["frames"] == {"torque": 400, "cpg": 406}[kind]
    assert a["method"] == ("cpg_ppo" if kind == "cpg" else "ppo_torque")


def test_tiny_multirun_over_the_three_policies(tmp_path):
    proc = ppo(["-m", "ppo.env=torque,virtual,cpg", *TINY, "ppo.frames=80",
                f"hydra.sweep.dir={tmp_path}"], timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    methods = sorted(json.loads(p.read_text())["method"] for p in tmp_path.glob("*/summary.json"))
    assert methods == ["cpg_ppo", "ppo_torque", "ppo_virtual"]
