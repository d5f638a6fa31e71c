"""The evaluation protocol: the batched walk test and push runs against standalone
runs (batched equals looped), push tables built by hand, Taga's gait numbers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.perturbations import push
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.evaluate import (
    EvalConfig,
    cut,
    evaluate_controller,
    evaluate_walk,
    push_results,
    rollout_controller,
    summary,
)

TAGA = FeedbackActor(ActorConfig(preset="taga"))


def fake(fell: bool, t_end: float) -> dict:
    t = np.linspace(0.0, t_end, 11)
    return {"time": t, "fell": np.array([fell]), "action": np.zeros((10, 12))}


def test_push_table_by_hand():
    trajs = [fake(False, 20), fake(False, 20), fake(False, 20), fake(True, 6.0),
             fake(True, 7.0), fake(True, 3.0)]  # fmt: skip
    out = push_results(trajs, [20, -20, 40, -40, 60, -60], push_time_s=5.0, duration_s=20.0)
    p = out["pushes"]
    assert p["+20"]["survived"] and p["-20"]["survived"] and p["+40"]["survived"]
    assert p["-40"] == {"survived": False, "fell_at_s": 6.0, "fell_before_push": False}
    assert p["-60"] == {"survived": None, "fell_at_s": 3.0, "fell_before_push": True}
    assert out["largest_push_forward_ns"] == 40 and out["largest_push_backward_ns"] == 20


def test_cut_is_the_shorter_run():
    traj = rollout_controller(VirtualEnvConfig(), CPGConfig(), TAGA, 2.0)
    short = rollout_controller(VirtualEnvConfig(), CPGConfig(), TAGA, 1.0)
    part = cut(traj, 34)  # 1 s in 30 ms steps
    for k in ("time", "hip_pos", "theta", "cpg_u"):
        assert np.array_equal(part[k], short[k]), k
    assert not part["fell"][0]


def test_protocol_on_tagas_gains():
    """The protocol's walk test (the first 20 s of its 30 s run) is the standalone walk
    test; each batched push run equals the same push run alone; Taga's gait numbers."""
    protocol = EvalConfig(push_impulses_ns=[40.0])
    result = evaluate_controller(VirtualEnvConfig(), CPGConfig(), TAGA, protocol)
    assert result["walk"] == evaluate_walk(VirtualEnvConfig(), CPGConfig(), TAGA)
    s = summary(result)
    assert s["walks"] and s["speed_mps"] == pytest.approx(1.32, abs=0.02)
    assert s["stride_period_s"] == pytest.approx(1.14, abs=0.03)
    for j in (40.0, -40.0):
        alone = evaluate_walk(dataclasses.replace(VirtualEnvConfig(), perturbations=[push(j)]),
                              CPGConfig(), TAGA)  # fmt: skip
        row = result["pushes"][f"{j:+g}"]
        assert row["survived"] == (not alone["fell"])
        if alone["fell"]:
            assert row["fell_at_s"] == pytest.approx(alone["time_survived_s"])
