"""The oscillator's pure math against analytic facts (Matsuoka 1985) and the spec."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpgrl.cpg import matsuoka as m

TAU, TAU_ADAPT, BETA = 0.05, 0.6, 2.5  # Taga's hip neurons


def pair_run(w: float, seconds=10.0, dt=1e-3):
    """A lone flexor/extensor pair with unit tonic drive; outputs over the last half."""
    wm = np.array([[0.0, w], [w, 0.0]])
    tau, tau_a = np.full(2, TAU), np.full(2, TAU_ADAPT)
    u, v = np.array([0.1, 0.0]), np.zeros(2)
    ys = []
    for k in range(int(seconds / dt)):
        u, v = m.rk4_step(u, v, np.zeros(2), dt, wm, tau, tau_a, BETA, 1.0)
        if k * dt > seconds / 2:
            ys.append(m.relu(u))
    return np.array(ys)


@pytest.mark.parametrize("w", [-1.2, -2.0, -3.0])
def test_pair_oscillates_inside_matsuoka_region(w):
    assert m.pair_oscillates(TAU, TAU_ADAPT, BETA, w)
    ys = pair_run(w)
    d = ys[:, 0] - ys[:, 1]
    assert d.std() > 0.1
    assert (np.diff(np.sign(d)) != 0).sum() >= 3  # alternation keeps going
    # antiphase: when one neuron fires the other is quiet
    assert np.corrcoef(ys.T)[0, 1] < -0.5


@pytest.mark.parametrize("w", [-0.8, -4.0, -5.0])
def test_pair_does_not_oscillate_outside_region(w):
    assert not m.pair_oscillates(TAU, TAU_ADAPT, BETA, w)
    ys = pair_run(w)
    assert (ys[:, 0] - ys[:, 1]).std() < 0.01


def test_region_bounds():
    lo, hi = 1 + TAU / TAU_ADAPT, 1 + BETA
    assert m.pair_oscillates(TAU, TAU_ADAPT, BETA, -(lo + 1e-6))
    assert not m.pair_oscillates(TAU, TAU_ADAPT, BETA, -(lo - 1e-6))
    assert not m.pair_oscillates(TAU, TAU_ADAPT, BETA, -(hi + 1e-6))


def test_taga_weights_match_spec_table():
    w = m.taga_weights()
    one = {(i - 1, j - 1) for i, j in [(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12)]}
    mutual = one | {(j, i) for i, j in one}
    hips = {(0, 2), (2, 0), (1, 3), (3, 1)}
    distal = {(5, 0), (5, 1), (7, 2), (7, 3), (9, 0), (9, 1), (11, 2), (11, 3)}
    for i in range(12):
        for j in range(12):
            want = -2.0 if (i, j) in mutual else -1.0 if (i, j) in hips | distal else 0.0
            assert w[i, j] == want, (i, j)


def test_relu_numpy_and_torch():
    x = np.array([-2.0, 0.0, 3.0])
    np.testing.assert_array_equal(m.relu(x), [0.0, 0.0, 3.0])
    assert m.relu(torch.tensor(x)).tolist() == [0.0, 0.0, 3.0]


def test_feedback_matches_spec_equations():
    rng = np.random.default_rng(1)
    for _ in range(5):
        s, a = rng.normal(size=8), rng.normal(size=8)
        a1, a2, a3, a4, a5, a6, a7, a8 = a
        s1, s2, s3, s4, s5, s6, s7, s8 = s
        flex = [
            a1 * s1 - a2 * s2 + a3 * s3 + a4 * s6,
            a1 * s2 - a2 * s1 + a3 * s4 + a4 * s5,
            a5 * s4,
            a5 * s3,
            -a6 * s3 - a7 * s4 - a8 * s7,
            -a6 * s4 - a7 * s3 - a8 * s8,
        ]
        want = np.array([x for f in flex for x in (f, -f)])
        np.testing.assert_allclose(m.structured_feedback(s, a), want, atol=1e-12)


def test_sensors_match_spec():
    theta = np.array([0.1, -0.2, 0.3, -0.4])
    dtheta = np.array([1.0, 2.0, 3.0, 4.0])
    s = m.sensors(theta, dtheta, np.array([1.0, 0.0]))
    np.testing.assert_allclose(s, [0.1, -0.2, 0.3, 0.0, 1.0, 0.0, 3.0, 0.0])
