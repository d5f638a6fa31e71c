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
    ReturnScale,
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


def test_return_scale_divides_by_the_discounted_returns_running_std():
    """Hand-computed: the discounted returns of each slot, restarted after a done; the
    running variance over two batches is the variance of all their returns (Chan's
    update, against numpy on the concatenation, from gymnasium's start count 1e-4)."""
    import numpy as np

    gamma = 0.5
    r1 = torch.tensor([[1.0, 1.0, 1.0, 1.0], [2.0, 0.0, 0.0, 4.0]])
    d1 = torch.tensor([[False, True, False, False], [False, False, False, False]])
    g1 = np.array([[1.0, 1.5, 1.0, 1.5], [2.0, 1.0, 0.5, 4.25]])  # G_t = r_t + gamma G_{t-1}
    r2 = torch.tensor([[3.0, 1.0], [0.0, 1.0]])
    d2 = torch.zeros(2, 2, dtype=torch.bool)
    g2 = np.array([[3.0, 2.5], [0.0, 1.0]])
    sc = ReturnScale(gamma)
    out1 = sc(r1, d1)
    # the start (count 1e-4, mean 0, var 1) weighs 1e-4 against the batch's 8 returns
    w = 1e-4
    allg = g1.ravel()
    mean = allg.mean() * len(allg) / (len(allg) + w)
    var = (w * 1.0 + allg.var() * len(allg) + allg.mean() ** 2 * w * len(allg) / (len(allg) + w)) / (len(allg) + w)
    assert sc.mean == pytest.approx(mean) and sc.var == pytest.approx(var)
    assert out1.numpy() == pytest.approx(r1.numpy() / np.sqrt(var + 1e-8))
    sc(r2, d2)
    both = np.concatenate([g1.ravel(), g2.ravel()])
    assert sc.count == pytest.approx(len(both) + w)
    assert sc.var == pytest.approx(both.var(), rel=1e-4)  # the start's weight is 1e-4 of 12
    again = ReturnScale(gamma)
    again.load_state_dict(sc.state_dict())
    assert again(r2, d2).numpy() == pytest.approx(sc(r2, d2).numpy(), rel=1e-4)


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
    """Left unset, the walk-test interval is 300 simulated seconds for ``virtual`` and
    ``cpg`` and 1,250 for torque, at any control interval (250,000 frames at torque's
    5 ms, as before; 62,500 at 20 ms); set, it is what was set; a checkpoint interval
    below 1 is refused before a run starts."""
    for kind, dt, frames in (("torque", 0.005, 250_000), ("torque", 0.02, 62_500),
                             ("virtual", 0.03, 10_000), ("cpg", 0.03, 10_000)):  # fmt: skip
        assert PPOConfig(env=kind).eval_interval(dt) == frames
        assert PPOConfig(env=kind, eval_every_frames=80).eval_interval(dt) == 80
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
    # marks (1, 3, 6 and 50 simulated s) before and after the kill; the reward scaled
    args = [*TINY, f"ppo.env={kind}", "ppo.frames=400", "protocol.budget_episode_s=0.5",
            "protocol.budgets_episodes=[2,6,12,100]", "ppo.normalize_reward=true"]  # fmt: skip
    ref = ppo([*args, f"hydra.run.dir={tmp_path / 'ref'}"])
    assert ref.returncode == 0, ref.stderr[-3000:]
    killed = ppo([*args, f"hydra.run.dir={tmp_path / 'run'}"],
                 env={**os.environ, "CPGRL_FAULT": "episode:3"})  # fmt: skip
    assert killed.returncode == -9
    resumed = ppo(["resume=true", f"hydra.run.dir={tmp_path / 'run'}"])
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert rows(tmp_path / "run" / "episodes.csv") == rows(tmp_path / "ref" / "episodes.csv")
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("run", "ref"))
    for key in ("frames", "episodes", "final", "final_gains", "first_walk", "result", "budget",
                "anytime"):  # the ledger and the result resume exactly too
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


def test_cpg_ppo_under_the_benchmark_protocol(tmp_path):
    """CPG-PPO from Taga's gains (its step near zero, so the policy walks from the
    first walk test): the ledger counts every batch's frames x 30 ms as training and the
    walk tests and selection set as evaluation (hand-computed below); the walking result
    is recorded at the marks; and the report set on the saved snapshot (through
    policy.pt and the benchmark's reader) equals the report set run on the feedback
    actor with the snapshot's gains (CPG-PPO's mean is that actor)."""
    from cpgrl.baselines.ppo import load_result_policies
    from cpgrl.benchmark import report_run
    from cpgrl.protocol import ProtocolConfig, TrialSetConfig, controller_trials

    proto = ["protocol.budget_episode_s=5", "protocol.budgets_episodes=[30,40]",
             "protocol.selection.starts=1", "protocol.selection.phases=1",
             "protocol.report.starts=2", "protocol.report.phases=1", "protocol.push_impulses_ns=[20]"]  # fmt: skip
    args = ["ppo.env=cpg", "actor=taga", "ppo.num_envs=2", "ppo.epochs=1", "ppo.minibatch_size=334",
            "ppo.lr=1e-9", "ppo.eval_every_frames=300", "ppo.result_every=1", "ppo.frames=100000",
            "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]", *proto,
            f"hydra.run.dir={tmp_path}"]  # fmt: skip
    proc = ppo(args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    hist = rows(tmp_path / "episodes.csv")
    # each batch: 2 slots x 167 steps of 30 ms = 10.02 s of training
    for k, h in enumerate(hist):
        assert float(h["train_sim_s"]) == pytest.approx(10.02 * (k + 1))
    # the first walk test (30 s) and the selection set (1 start, +-20 N s at one phase: 3
    # trials of 30 s, all passed by Taga's gait) after batch 0
    assert hist[0]["eval_walks"] == "True" and float(hist[0]["select_fraction"]) == 1.0
    assert float(hist[0]["eval_sim_s"]) == pytest.approx(30 + 3 * 30, abs=0.1)
    marks = s["anytime"]
    assert [m["budget_s"] for m in marks] == [150.0, 200.0]
    assert all(m["controller"] == {"episode": 2, "walks": True, "policy": "batch0"} for m in marks)
    # batch 1's walk test crosses 150 s, its selection set (the result held, walking, is
    # ranked again: ppo.result_every=1) crosses 200 s: the run ends there, after 2 batches
    assert len(hist) == 2 and s["budget"]["total_sim_s"] == pytest.approx(2 * 10.02 + 2 * 30 + 2 * 90, abs=0.1)
    protocol = ProtocolConfig(budget_episode_s=5, budgets_episodes=[30, 40], push_impulses_ns=[20.0],
                              selection=TrialSetConfig(1, 1, 1), report=TrialSetConfig(2, 1, 2))  # fmt: skip
    rep = report_run(tmp_path, protocol)
    gains = load_result_policies(tmp_path)["batch0"].gains
    direct = controller_trials(VirtualEnvConfig(backend="native"), CPGConfig(),
                               FeedbackActor(ActorConfig(gains=gains)), protocol, WalkCriterion())  # fmt: skip
    assert direct["trials"] == 4 and direct["walks"]
    for m in rep["marks"]:
        assert m["walks"] and m["fraction"] == direct["fraction"]
        assert m["report"]["passed"] == direct["passed"]


def test_every_result_a_mark_records_is_kept_for_the_report():
    """A mark crossed while a selection set is paid for records the result held before it
    (here a policy that fell); its snapshot must reach ``kept`` as much as one recorded
    at a batch, or the report cannot run it."""
    from torchrl.envs import VecNorm

    from cpgrl.baselines.ppo import PolicyTracker
    from cpgrl.protocol import Ledger, ProtocolConfig, ResultState

    kept, batch = {}, [0]
    tracker = PolicyTracker(ProtocolConfig(), CRIT, None, lambda: VecNorm(in_keys=["observation"]),
                            lambda: batch[0], settle_after=10**9, kept=kept)  # fmt: skip
    tracker.select = lambda actor, ev: {"sim_s": 150.0, "fraction": 1.0}  # a selection's cost
    ledger, track, actor = Ledger([100.0, 200.0, 300.0]), ResultState(), torch.nn.Linear(1, 1)
    fell = {"walks": False, "time_survived_s": 3.0}
    tracker.track(track, actor, fell, False, 9, {}, ledger)
    ledger.spend("eval", 30.0, lambda: tracker.current(track))
    batch[0] = 1
    walks = {"walks": True, "distance_m": 30.0}
    tracker.track(track, actor, walks, True, 19, {}, ledger)  # its selection crosses 100 s
    ledger.finish(lambda: tracker.current(track))
    named = [m["controller"]["policy"] for m in ledger.anytime]
    assert named == ["batch0", "batch1", "batch1"] and set(named) == set(kept)
    assert ledger.anytime[0]["controller"]["walks"] is False


def test_a_policy_snapshot_keeps_the_statistics_of_its_moment():
    """VecNorm's state_dict is its live buffers: a snapshot (a result, the first walk)
    must hold the observation statistics as they were, not as training left them."""
    from torchrl.envs import VecNorm

    from cpgrl.baselines.ppo import make_env, policy_snapshot

    norm = VecNorm(in_keys=["observation"], decay=0.99999, eps=1e-2)
    cfg = PPOConfig(env="torque")
    env = make_env("torque", env_config("torque", NATIVE, cfg), CPGConfig(), 2, seed=0, norm=norm)
    env.rollout(3)
    count = float(norm.state_dict()["_extra_state"]["observation_count"])
    snap = policy_snapshot(torch.nn.Linear(1, 1), norm)
    env.rollout(5)
    assert float(snap["norm"]["_extra_state"]["observation_count"]) == count
    assert float(norm.state_dict()["_extra_state"]["observation_count"]) > count


def test_the_diagnostics_table_reads_a_run_as_written(tmp_path):
    """benchmarks/ppo_diagnostics.py on a hand-written run: the first batch whose slots
    last the whole 5 s, and the last batch's numbers, as the files give them."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import ppo_diagnostics

    run = tmp_path / "seed7"
    run.mkdir()
    cols = ["batch", "frames", "mean_episode_length_s", "train_sim_s", "return_per_episode",
            "reward_per_step", "kl_approx", "clip_fraction", "explained_variance", "sigma"]  # fmt: skip
    table = [[0, 64000, 0.5, 320, 96, 0.9, 0.005, 0.05, 0.4, 0.2],
             [1, 128000, 4.95, 640, 900, 0.95, 0.004, 0.04, 0.8, 0.19],
             [2, 192000, 5.0, 960, 998, 0.998, 0.003, 0.03, -0.5, 0.18]]  # fmt: skip
    with open(run / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(table)
    (run / "summary.json").write_text(json.dumps({"seed": 7, "wall_s": 1.0, "final": {
        "walks": False, "walk_distance_m": 0.01, "long_run_fell_at_s": None}}))  # fmt: skip
    (d,) = ppo_diagnostics.main([str(tmp_path)])
    assert d["full_slots_from_frames"] == 128000 and d["full_slots_from_train_s"] == 640.0
    assert (d["return_per_episode"], d["explained_variance"], d["sigma"]) == (998.0, -0.5, 0.18)
    assert d["seed"] == 7 and d["final_walks"] is False
