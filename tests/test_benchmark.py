"""The benchmark's report and statistics (cpgrl.benchmark): intervals against their closed
forms and degenerate samples, the report of a real run folder against the protocol run
directly on the same controller."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from cpgrl.benchmark import budget_to_robust, method_stats, report_run, versus, wilson
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import ProtocolConfig, TrialSetConfig

MARKS = [1250.0, 2500.0, 5000.0, 10000.0, 15000.0]


def test_wilson_is_the_closed_form():
    z = 1.959963984540054
    for k, n in ((9, 10), (0, 20), (20, 20), (7, 13)):
        p = k / n
        mid, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        lo, hi = (mid - half) / (1 + z * z / n), (mid + half) / (1 + z * z / n)
        assert wilson(k, n) == pytest.approx((lo, hi), abs=1e-9)


def test_budget_to_robust_is_the_first_robust_mark():
    rep = {"marks": [{"budget_s": b, "robust": r} for b, r in zip(MARKS, [False, True, False, True, True])]}
    assert budget_to_robust(rep) == 2500.0  # the first, even though the next mark lost it
    rep = {"marks": [{"budget_s": b, "robust": False} for b in MARKS]}
    assert budget_to_robust(rep) == math.inf


def test_a_sample_without_spread_has_intervals_without_width():
    s = method_stats([2500.0] * 10, MARKS)
    assert s["robust"] == 10 and s["success"] == 1.0
    assert s["median_budget_s"] == 2500.0 and s["median_budget_ci"] == [2500.0, 2500.0]
    assert [c["success"] for c in s["curve"]] == [0.0, 1.0, 1.0, 1.0, 1.0]
    assert s["curve"][1]["ci"] == [1.0, 1.0]
    assert s["success_ci"] == pytest.approx(list(wilson(10, 10)))


def test_runs_that_never_succeed_read_beyond_the_budget():
    s = method_stats([math.inf] * 6 + [1250.0] * 4, MARKS)
    assert s["robust"] == 4 and s["median_budget_s"] is None  # the median lies past the last mark
    assert s["median_budget_ci"][1] is None
    assert s["curve"][0]["success"] == pytest.approx(0.4)


def test_versus_on_separated_samples():
    fast, slow = [1250.0] * 8, [5000.0] * 8
    v = versus(fast, slow, MARKS)
    assert v["median_ratio"] == 0.25 and v["median_ratio_ci"] == pytest.approx([0.25, 0.25])
    assert v["p_less_budget"] == 1.0 and v["p_less_budget_ci"] == [1.0, 1.0]
    v = versus([math.inf] * 5, slow[:5], MARKS)
    assert v["median_ratio"] is None and v["p_less_budget"] == 0.0
    same = versus([2500.0, math.inf] * 4, [2500.0, math.inf] * 4, MARKS)
    assert same["p_less_budget"] == 0.5  # ties count one half
    with pytest.raises(ValueError, match="at least two runs"):
        versus([1250.0], slow, MARKS)


def test_report_of_a_run_is_the_protocol_on_its_recorded_results(tmp_path):
    """A real train.py run from Taga's gains records its result at three marks; the
    report set on each is what the protocol gives on those gains run directly; the report
    is read back while nothing changed and run again when the protocol does."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from identity import BASE, run_train

    run = tmp_path / "run"
    run.mkdir()
    run_train([*BASE, "actor=taga", "algo.episodes=4", "algo.stop_when_settled=false"], run)
    summary = json.loads((run / "summary.json").read_text())
    # the run's own selection set and marks (tests/identity.py's BASE), a report set of 3
    small = ProtocolConfig(selection=TrialSetConfig(1, 1, 1), report=TrialSetConfig(1, 1, 2),
                           push_after_s=2.0, push_impulses_ns=[40.0], budgets_episodes=[2, 6, 1000],
                           budget_episode_s=1.5)  # fmt: skip
    crit = WalkCriterion(duration_s=8.0, window_s=4.0, min_touchdowns=2)
    rep = report_run(run, small, crit)
    assert [m["budget_s"] for m in rep["marks"]] == [3.0, 9.0, 1500.0]
    last = rep["marks"][-1]
    assert last["controller_episode"] == summary["anytime"][-1]["controller"]["episode"]
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
    from cpgrl.cpg.network import CPGConfig
    from cpgrl.envs.virtual import VirtualEnvConfig
    from cpgrl.protocol import controller_trials

    direct = controller_trials(VirtualEnvConfig(backend="native", episode_s=1.5), CPGConfig(),
                               FeedbackActor(ActorConfig(gains=summary["anytime"][-1]["controller"]["gains"])),
                               small, crit, "report")  # fmt: skip
    assert last["fraction"] == direct["fraction"] and last["walks"] == direct["walks"]
    assert last["report"]["trials"] == 1 + 2 and last["robust"] == direct["robust"]
    stamp = (run / "report.json").stat().st_mtime_ns
    assert report_run(run, small, crit) == rep and (run / "report.json").stat().st_mtime_ns == stamp
    # a tuning screen's judging: the selection set (its own file), as the protocol gives it
    sel = report_run(run, small, crit, trial_set="selection")
    on_sel = controller_trials(VirtualEnvConfig(backend="native", episode_s=1.5), CPGConfig(),
                               FeedbackActor(ActorConfig(gains=summary["anytime"][-1]["controller"]["gains"])),
                               small, crit, "selection")  # fmt: skip
    assert sel["marks"][-1]["report"]["set"] == "selection" and (run / "selection.json").is_file()
    assert sel["marks"][-1]["fraction"] == on_sel["fraction"]
    assert report_run(run, small, crit) == rep  # the report's own file untouched
    other = report_run(run, ProtocolConfig(**{**small.__dict__, "robust_fraction": 0.1}), crit)
    assert other["key"]["protocol"]["robust_fraction"] == 0.1
    # a benchmark whose marks are the first of the run's (the run went on past them, as
    # algo=paper at the paper's budget does) reads the run at those marks only
    short = report_run(run, ProtocolConfig(**{**small.__dict__, "budgets_episodes": [2, 6]}), crit)
    assert [m["budget_s"] for m in short["marks"]] == [3.0, 9.0]
    assert [m["fraction"] for m in short["marks"]] == [m["fraction"] for m in rep["marks"][:2]]
    from cpgrl.runs import RunFolderError

    # a run that picked its result on another selection set, or on the report set's
    # stream, or recorded it at other marks, is not reported
    for bad, why in ((dict(selection=TrialSetConfig(4, 4, 1)), "is not the benchmark's"),
                     (dict(report=TrialSetConfig(1, 1, 1), selection=TrialSetConfig(1, 1, 3)),
                      "drawn from the report set's stream"),
                     (dict(budgets_episodes=[2, 6, 999]), "do not begin with"),
                     (dict(budgets_episodes=[2, 6, 1000, 2000]), "do not begin with")):  # fmt: skip
        with pytest.raises(RunFolderError, match=why):
            report_run(run, ProtocolConfig(**{**small.__dict__, **bad}), crit)
    # the paper's course of learning on the same run: its figures, and the gains before
    # learning are the run's own start (Taga's)
    from cpgrl.cpg.matsuoka import TAGA_GAINS
    from cpgrl.recipes import paper_report

    paper_report.main([str(run), "--out", str(tmp_path / "paper"), "--window", "2"])
    got = json.loads((tmp_path / "paper" / "paper_report.json").read_text())
    assert got["fig5_gains"]["before"] == pytest.approx(list(TAGA_GAINS))
    assert got["runs"][0]["seed"] == summary["seed"] and got["runs"][0]["episodes"] == 4
    assert (tmp_path / "paper" / "fig4_learning.png").is_file()
    assert (tmp_path / "paper" / "fig5_gait_after.png").is_file()
    del summary["anytime"]
    (run / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(RunFolderError, match="no budget marks"):
        report_run(run, small, crit)


def test_the_report_gives_each_marks_success_and_the_wall_per_run():
    """benchmark.md's second table: each mark's success fraction with its interval, and
    the median wall time per run, as the rows hold them (a hand-made result)."""
    from cpgrl.recipes.benchmark import markdown

    row = {"runs": 4, "seeds": [0, 1, 2, 3], "robust": 2, "success_ci": [0.15, 0.85],
           "robust_at_last_mark": 2, "median_budget_s": None, "median_budget_ci": [1250.0, None],
           "train_sim_s_median": 10.0, "eval_sim_s_median": 5.0, "total_sim_s_median": 15.0,
           "versus_baseline": None, "wall_s_median": 19.5,
           "curve": [{"budget_s": 1250.0, "success": 0.25, "ci": [0.0, 0.75]},
                     {"budget_s": 15000.0, "success": 0.5, "ci": [0.0, 1.0]}]}  # fmt: skip
    taga = {"passed": 3, "trials": 4, "set": "report", "fraction": 0.75, "robust": True,
            "largest_push_every_phase_forward_ns": 20.0, "largest_push_every_phase_backward_ns": 40.0}  # fmt: skip
    md = markdown({"baseline": "m", "methods": {"m": row}, "taga": taga, "backend": "native"})
    assert "| method | 1,250 s | 15,000 s | wall per run, s |" in md
    assert "| m | 0.25 [0.00, 0.75] | 0.50 [0.00, 1.00] | 20 |" in md


def test_the_paper_report_finds_its_milestones_in_hand_made_episodes():
    """paper_report.course on a hand-made run of 8 episodes (5 s each at most): the first
    whole episode under 1 m is the first run in place, the first passed walk test the first
    walk; after it one test of two passes, and the running mean distance (window 1) falls
    below half its best once (episode 6), then recovers (episode 7)."""
    import numpy as np

    from cpgrl.recipes.paper_report import PAPER_GAINS, course

    nan = np.nan
    ep = {"episode": np.arange(8.0),
          "episode_length_s": np.array([0.3, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]),
          "fell": np.array([1, 1, 0, 0, 0, 0, 0, 0.0]),  # episode 1 fell at its last step
          "distance_m": np.array([0.1, 0.5, 2.0, 0.4, 6.0, 6.0, 1.0, 5.0]),
          "eval_walks": np.array([nan, nan, nan, 0, 1, nan, 0, 1])}  # fmt: skip
    c = course(ep, episode_s=5.0, in_place_m=1.0, window=1)
    # counted as summary.json counts episodes_to_walk: the episodes trained, that one included
    assert c["first_whole_episode"] == 3 and c["first_in_place"] == 4 and c["first_walk"] == 5
    assert c["walk_tests_after_first_walk"] == {"passed": 1, "of": 2}
    assert c["collapses_after_first_walk"] == 1
    assert c["final_distance_mean_m"] == 5.0 and c["whole_episodes"] == 6
    assert c["whole_episode_distance_m"] == [0.4, 6.0]
    assert c["length_first_1000_s"] == pytest.approx((0.3 + 7 * 5.0) / 8)
    never = course({**ep, "eval_walks": np.full(8, nan)}, 5.0, 1.0, 1)
    assert never["first_walk"] is None and never["collapses_after_first_walk"] is None
    # the paper's scale to this model's: the paper quotes Taga's hand-tuned gains as
    # (0.15, 0.10, 0.15, 0.15, 0.30, 0.15, 0.30, 0.15) (docs/spec/taga_biped.md section 4)
    from cpgrl.cpg.matsuoka import TAGA_GAINS
    from cpgrl.recipes.paper_report import gains_run_by, model_scale

    assert model_scale((0.15, 0.10, 0.15, 0.15, 0.30, 0.15, 0.30, 0.15)) == TAGA_GAINS
    assert PAPER_GAINS == model_scale((1.00, -0.31, 1.00, 0.65, 0.11, 0.25, 1.00, 0.49))
    # a row's gains are after its episode's update: episode 4 (row 3) ran with row 2's
    gains = {f"a{i}": np.arange(8.0) * 10 + i for i in range(1, 9)}
    start = [-1.0] * 8
    assert gains_run_by(gains, 4, start) == [20.0 + i for i in range(1, 9)]
    assert gains_run_by(gains, 1, start) == start
