"""Gait measures and the walk criterion on trajectories built by hand."""

from __future__ import annotations

import numpy as np
import pytest

from cpgrl.gait import WalkCriterion, gait_metrics, touchdown_indices, walks


def synthetic(period=1.1, duty=0.6, speed=1.2, seconds=30.0, dt=0.01):
    """Both feet in stance for ``duty`` of each ``period``, the left half a period after
    the right; the hip moves at ``speed``."""
    t = np.arange(0, seconds + dt / 2, dt)
    phase_r = (t % period) / period
    phase_l = ((t + period / 2) % period) / period
    contact = np.stack([phase_r < duty, phase_l < duty], -1).astype(float)
    theta = np.zeros((len(t), 4))
    return t, speed * t, np.full(len(t), 1.02), theta, contact


def test_touchdowns_are_rising_edges():
    assert touchdown_indices(np.array([0, 1, 1, 0, 0, 1, 0, 1])).tolist() == [1, 5, 7]


def test_measures_of_a_hand_made_gait():
    t, x, z, th, c = synthetic()
    m = gait_metrics(t, x, z, th, c, fell=False, window_s=10.0)
    assert m["window_s"] == pytest.approx(10.0)
    assert m["mean_speed_mps"] == pytest.approx(1.2, rel=1e-9)
    assert m["stride_period_s"] == pytest.approx(1.1, abs=0.01)  # sampled at 10 ms
    assert m["stride_length_m"] == pytest.approx(1.2 * 1.1, abs=0.012)
    assert m["duty_factor"] == pytest.approx(0.6, abs=0.01)
    assert m["touchdowns_r"] in (9, 10) and m["touchdowns_l"] in (9, 10)  # 10 s / 1.1 s
    passed, why = walks(m, WalkCriterion())
    assert passed and why == []


def test_one_window_for_every_measure_and_every_reason():
    """Touchdowns only in the first half: the reported count and the reason's count are
    the same number, over the same window."""
    t, x, z, th, c = synthetic()
    c[t > 9.0] = 1.0  # both feet planted from 9 s on: no touchdown in the last 10 s
    m = gait_metrics(t, x, z, th, c, fell=False, window_s=10.0)
    assert m["touchdowns_r"] == 0 and m["touchdowns_l"] == 0
    passed, why = walks(m, WalkCriterion())
    assert not passed
    assert "0 touchdowns of the r foot in the last 10 s" in why


def test_a_fall_has_no_gait():
    """A run that fell at 0.36 s reports no speed (it used to report the speed of its
    last 0.18 s as a '30 s speed'), and the criterion says why in one reason."""
    t, x, z, th, c = synthetic(seconds=0.36)
    m = gait_metrics(t, x, z, th, c, fell=True, window_s=10.0)
    assert m["mean_speed_mps"] is None and m["stride_period_s"] is None
    assert m["touchdowns_r"] is None and m["time_survived_s"] == pytest.approx(0.36)
    assert walks(m, WalkCriterion()) == (False, ["fell at 0.36 s"])


def test_the_criterion_thresholds():
    t, x, z, th, c = synthetic(speed=0.2)
    m = gait_metrics(t, x, z, th, c, fell=False, window_s=10.0)
    passed, why = walks(m, WalkCriterion())
    assert not passed and any("speed 0.2 m/s" in w for w in why)
    th[:, 0] = 2.0  # a thigh past 90 degrees
    m = gait_metrics(t, 1.2 * t, z, th, c, fell=False, window_s=10.0)
    assert any("thigh reached 115 deg" in w for w in walks(m, WalkCriterion())[1])
