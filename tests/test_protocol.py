"""The benchmark protocol (cpgrl.protocol, docs/protocol.md): the walk test against gaits
built by hand and Taga's gait, the trial sets, the perturbed starts, the ledger."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, make_actor_module
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs import body
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import controller_env_factory, rollout_policy, trajectory_metrics
from cpgrl.gait import WalkCriterion, debounce, gait_metrics, walks
from cpgrl.protocol import (
    Ledger,
    ProtocolConfig,
    TrialSetConfig,
    controller_trials,
    controller_walk_test,
    largest_every_phase,
    trial_set,
)

NATIVE = VirtualEnvConfig(backend="native")
DT = 0.03  # the control interval: contact flags are sampled at it


def gait(seconds=30.0, period=1.12, duty=0.56, speed=1.3, fall_at=None):
    """Both feet in stance for ``duty`` of each ``period``, the left half a period after
    the right, the hip moving at ``speed``; sampled every 30 ms like an env's outputs."""
    t = np.arange(0, seconds + DT / 2, DT)
    right = ((t % period) / period) < duty
    left = (((t + period / 2) % period) / period) < duty
    c = np.stack([right, left], -1).astype(float)
    return {"t": t, "x": speed * t, "z": np.full(len(t), 1.02), "theta": np.zeros((len(t), 4)),
            "c": c, "fell": fall_at is not None}  # fmt: skip


def judge(g, criterion=None):
    m = gait_metrics(g["t"], g["x"], g["z"], g["theta"], g["c"], g["fell"], window_s=10.0,
                     criterion=criterion)  # fmt: skip
    return m, walks(m, criterion)


def test_a_hand_made_walk_passes_with_the_numbers_it_was_built_with():
    m, (ok, why) = judge(gait())
    assert ok and why == []
    assert m["alternation"] == 1.0
    assert m["stance_r"] == pytest.approx(0.56, abs=0.03)  # sampled at 30 ms
    assert m["touchdowns_r"] in (8, 9) and m["touchdowns_l"] in (8, 9)  # 10 s / 1.12 s


def test_a_stand_fails():
    g = gait(speed=0.0)
    g["c"][:] = 1.0  # both feet planted throughout
    m, (ok, why) = judge(g)
    assert not ok
    assert m["touchdowns_r"] == 0 and m["stance_r"] == 1.0
    assert any("speed 0.0" in w for w in why) and any("stance fraction 1.00" in w for w in why)


def test_a_one_legged_hop_fails():
    g = gait(duty=0.4)
    g["c"][:, 1] = 0.0  # the left foot never lands: the right one hops
    m, (ok, why) = judge(g)
    assert not ok
    assert m["touchdowns_l"] == 0 and m["alternation"] == 0.0
    assert any("alternate at 0.00" in w for w in why)
    assert any("0 touchdowns of the l foot" in w for w in why)


def test_a_foot_chattering_in_place_makes_no_touchdown():
    """Both feet toggling contact every sample: a raw touchdown every other sample; once
    debounced the one-sample lift-offs are filled (one long stance: no touchdown, the
    stance fraction of a stand). Touching one sample in four: the gaps are too long to
    fill and the one-sample stances are dropped (no stance at all)."""
    g = gait(speed=0.5)
    g["c"][:] = (np.arange(len(g["t"])) % 2)[:, None]
    raw = gait_metrics(g["t"], g["x"], g["z"], g["theta"], g["c"], False, 10.0,
                       WalkCriterion(min_contact_s=0.0, min_gap_s=0.0))  # fmt: skip
    assert raw["touchdowns_r"] >= 160  # every other sample of 10 s
    m, (ok, why) = judge(g)
    assert not ok and m["touchdowns_r"] == 0 and m["touchdowns_l"] == 0
    assert m["stance_r"] > 0.99  # (the window's first sample may be a lift-off)
    g["c"][:] = (np.arange(len(g["t"])) % 4 == 0)[:, None]
    m, (ok, why) = judge(g)
    assert not ok and m["touchdowns_r"] == 0 and m["stance_r"] == 0.0


def test_a_walk_that_falls_or_stops_at_25_s_fails():
    """A fall at 25 s fails (the old 20 s test passed it); so does a run that ends at
    25 s without a fall, a walk in every other respect."""
    g = gait(seconds=25.0, fall_at=25.0)
    m, (ok, why) = judge(g)
    assert g["t"][-1] == pytest.approx(25.0, abs=DT)
    assert not ok and why == [f"fell at {g['t'][-1]:.2f} s"]
    g = gait(seconds=25.0)
    m, (ok, why) = judge(g)
    assert not ok and why == [f"ran {g['t'][-1]:.2f} s of 30.0 s"]


def test_a_foot_that_bounces_at_touchdown_is_one_stance():
    """One sample off 60 ms after each touchdown (a bounce, under min_gap_s): the same
    touchdowns as the clean gait, where the raw flags count two per stance."""
    g = gait()
    clean = judge(g)[0]
    for leg in (0, 1):
        td = np.flatnonzero(np.diff(g["c"][:, leg]) > 0) + 1
        g["c"][td + 2, leg] = 0.0
    m, (ok, _) = judge(g)
    assert ok and m["touchdowns_r"] == clean["touchdowns_r"]
    raw = gait_metrics(g["t"], g["x"], g["z"], g["theta"], g["c"], False, 10.0,
                       WalkCriterion(min_contact_s=0.0, min_gap_s=0.0))  # fmt: skip
    assert raw["touchdowns_r"] == 2 * clean["touchdowns_r"]


def test_debounce_by_hand():
    t = np.arange(12) * DT
    c = np.array([0, 1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1])  # a 1-sample gap; a 1-sample stance at the end
    out = debounce(t, c, min_contact_s=0.09, min_gap_s=0.09)
    assert out.astype(int).tolist() == [0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0]


def test_taga_gait_passes_the_walk_test():
    """The spec's gait (section 6: 1.32 m/s, stride 1.122 s, duty factor 0.56) passes the
    30 s walk test on the native backend, with strict alternation."""
    m, traj = controller_walk_test(NATIVE, CPGConfig(), FeedbackActor(ActorConfig(preset="taga")))
    assert m["walks"], m["walk_failures"]
    assert m["mean_speed_mps"] == pytest.approx(1.32, abs=0.05)
    assert m["stride_period_s"] == pytest.approx(1.122, abs=0.03)
    assert m["alternation"] == 1.0
    assert 0.5 < m["stance_r"] < 0.6 and 0.5 < m["stance_l"] < 0.6
    assert m["sim_s"] == pytest.approx(30.0)
    assert 10.0 <= m["push_reference_s"] < 10.0 + m["stride_period_s"]


# ---------------------------------------------------------------- trial sets
def test_the_two_sets_are_disjoint_reproducible_and_sized():
    p = ProtocolConfig()
    sel, rep = trial_set(p, "selection"), trial_set(p, "report")
    again = trial_set(ProtocolConfig(), "report")
    np.testing.assert_array_equal(rep.starts, again.starts)
    np.testing.assert_array_equal(rep.phases, again.phases)
    # the same draws on every machine (numpy's PCG64 from a SeedSequence is specified):
    # the values the tables were made with
    np.testing.assert_allclose(rep.starts[0], [-0.044774467359, 0.025801225093, 0.032319681495,
                                               -0.032906519764, -0.06961033601, -0.424954606014,
                                               -0.448218833273, -0.05531221319], atol=1e-11)  # fmt: skip
    np.testing.assert_allclose(rep.phases[:2], [0.060399919137, 0.185399919137], atol=1e-11)
    np.testing.assert_allclose(sel.phases[0], 0.116343635695, atol=1e-11)
    assert sel.size == 4 + 4 * 6 and rep.size == 8 + 8 * 6
    assert not set(np.round(sel.phases, 12)) & set(np.round(rep.phases, 12))
    assert not {tuple(s) for s in np.round(sel.starts, 12)} & {tuple(s) for s in np.round(rep.starts, 12)}
    assert np.all((rep.phases >= 0) & (rep.phases < 1))
    assert np.all(np.abs(rep.starts[:, :4]) <= p.start_angle_rad)
    assert np.all(np.abs(rep.starts[:, 4:]) <= p.start_rate_radps)
    # the phases are spread over the stride: one in each 1/P of it
    assert sorted(np.floor(rep.phases * 8).astype(int).tolist()) == list(range(8))
    with pytest.raises(ValueError, match="must differ"):
        ProtocolConfig(selection=TrialSetConfig(4, 4, 2), report=TrialSetConfig(8, 8, 2))


def test_a_perturbed_start_keeps_the_lower_foot_at_the_reference_clearance():
    q0 = list(body.REFERENCE_Q0)
    clearance = min(body.foot_heights(q0))
    assert clearance == pytest.approx(0.0035, abs=2e-4)  # the spec's 3.5 mm
    q, dq = body.perturbed_start([0.05, -0.04, 0.03, -0.02], [0.1, -0.2, 0.3, -0.4])
    assert min(body.foot_heights(q)) == pytest.approx(clearance, abs=1e-12)
    assert q[2:] == pytest.approx([q0[2] + 0.05, q0[3] - 0.04, q0[4] + 0.03, q0[5] - 0.02])
    assert dq == [0.0, 0.0, 0.1, -0.2, 0.3, -0.4]


def test_start_states_batched_equal_one_at_a_time():
    starts = [body.perturbed_start(s[:4], s[4:]) for s in trial_set(ProtocolConfig(), "selection").starts[:2]]
    policy = make_actor_module(FeedbackActor(ActorConfig(preset="taga")))
    cfg = dataclasses.replace(NATIVE, episode_s=1.0)
    env = VirtualBipedEnv(cfg, CPGConfig(), batch_size=(2,))
    env.set_start_states(starts)
    batched = rollout_policy(env, policy, 1.0)
    for i, s in enumerate(starts):
        one = VirtualBipedEnv(cfg, CPGConfig())
        one.set_start_states([s])
        (alone,) = rollout_policy(one, policy, 1.0)
        np.testing.assert_allclose(alone["theta"][0], s[0][2:], atol=1e-6)  # it starts there
        np.testing.assert_array_equal(alone["hip_pos"], batched[i]["hip_pos"])
    with pytest.raises(ValueError, match="six finite q"):
        env.set_start_states([([0.0] * 6, [math.nan] * 6)] * 2)


def test_a_trial_in_the_batch_equals_the_trial_alone():
    """Trials of the report set (a perturbed start and pushes at two phases) pass or fail
    in the batch exactly as each perturbation run alone, falling at the same time
    (batched equals looped); each push falls at its phase of the stride."""
    small = ProtocolConfig(selection=TrialSetConfig(1, 1, 1), report=TrialSetConfig(1, 2, 2))
    actor = FeedbackActor(ActorConfig(preset="taga"))
    res = controller_trials(NATIVE, CPGConfig(), actor, small, WalkCriterion(), "report")
    assert res["trials"] == 1 + 2 * 6 == len(res["per_trial"])
    walk, _ = controller_walk_test(NATIVE, CPGConfig(), actor, WalkCriterion(), small)
    make_env = controller_env_factory(NATIVE, CPGConfig())
    policy = make_actor_module(actor)
    from cpgrl.envs.perturbations import push

    for trial in (res["per_trial"][1], res["per_trial"][6], res["per_trial"][-1]):  # two phases
        t = walk["push_reference_s"] + trial["phase"] * walk["stride_period_s"]
        assert trial["push_time_s"] == pytest.approx(t)
        (traj,) = rollout_policy(make_env([[push(trial["impulse_ns"], t, 0.1)]], 30.0), policy, 30.0)
        alone = trajectory_metrics(traj, WalkCriterion())
        assert alone["walks"] == trial["passed"]
        assert (alone["time_survived_s"] if alone["fell"] else None) == trial["fell_at_s"]
    start = res["per_trial"][0]
    assert start["kind"] == "start"
    s = trial_set(small, "report").starts[0]
    (traj,) = rollout_policy(make_env([[]], 30.0, [body.perturbed_start(s[:4], s[4:])]), policy, 30.0)
    alone = trajectory_metrics(traj, WalkCriterion())
    assert alone["walks"] == start["passed"]
    assert (alone["time_survived_s"] if alone["fell"] else None) == start["fell_at_s"]
    assert res["sim_s"] == pytest.approx(30.0 + sum(30.0 if r["fell_at_s"] is None else r["fell_at_s"]
                                                    for r in res["per_trial"]), abs=0.1)  # fmt: skip


def test_a_controller_that_does_not_walk_runs_no_trial():
    res = controller_trials(NATIVE, CPGConfig(), FeedbackActor(ActorConfig(preset="zero")),
                            name="report")  # fmt: skip
    assert not res["walks"] and res["per_trial"] == [] and res["fraction"] == 0.0
    assert not res["robust"] and 0 < res["sim_s"] < 30.0  # only its walk test, which fell


def test_largest_push_every_phase_by_hand():
    ts = trial_set(ProtocolConfig(report=TrialSetConfig(0, 2, 2)), "report")
    ok = {(0, 20.0): True, (0, 40.0): True, (0, 60.0): False, (1, 20.0): True, (1, 40.0): False,
          (1, 60.0): True, (0, -20.0): False, (0, -40.0): True, (0, -60.0): True,
          (1, -20.0): True, (1, -40.0): True, (1, -60.0): True}  # fmt: skip
    rows = [{"kind": "push", "index": k, "impulse_ns": j, "passed": v} for (k, j), v in ok.items()]
    assert largest_every_phase(rows, 1.0, ts) == 20.0  # phase 1 fails at 40 (60 does not count)
    assert largest_every_phase(rows, -1.0, ts) == 0.0  # phase 0 fails at -20


# ---------------------------------------------------------------- the budget
def test_the_ledger_records_the_result_before_the_spending_that_crosses_a_mark():
    ledger = Ledger([10.0, 20.0, 40.0])
    result = {"r": None}
    cur = lambda: result["r"]  # noqa: E731
    ledger.spend("train", 6.0, cur, episodes=1)
    result["r"] = "A"
    ledger.spend("eval", 6.0, cur)  # crosses 10: A is recorded, with 6 s spent
    assert ledger.anytime == [{"budget_s": 10.0, "train_s": 6.0, "eval_s": 0.0, "episodes": 1,
                               "controller": "A"}]  # fmt: skip
    result["r"] = "B"
    ledger.spend("train", 30.0, cur, episodes=1)  # crosses 20 and 40 at once: B at both
    assert [a["controller"] for a in ledger.anytime] == ["A", "B", "B"] and ledger.exhausted
    assert ledger.total_s == 42.0 and ledger.summary()["eval_sim_s"] == 6.0
    short = Ledger([10.0, 20.0])
    short.spend("train", 4.0, lambda: "C")
    short.finish(lambda: "C")  # a run that ends early keeps its result at the later marks
    assert [(a["budget_s"], a["train_s"], a["controller"]) for a in short.anytime] == [
        (10.0, 4.0, "C"), (20.0, 4.0, "C")]
    with pytest.raises(ValueError, match="budget kind"):
        short.spend("push", 1.0, lambda: None)


def test_the_protocol_config_refuses_bad_values():
    with pytest.raises(ValueError, match="budgets_episodes must be increasing"):
        ProtocolConfig(budgets_episodes=[500, 250])
    with pytest.raises(ValueError, match="protocol.robust_fraction"):
        ProtocolConfig(robust_fraction=1.5)
    assert ProtocolConfig().budgets_s() == [1250.0, 2500.0, 5000.0, 10000.0, 15000.0]
