"""The ground's height profile against heights worked by hand, and the contact model on
terrain against the flat ground and the ground's equilibrium."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpgrl.envs.body import GRAVITY, TOTAL_MASS
from cpgrl.envs.physics.bullet import BulletPhysics
from cpgrl.envs.terrain import Terrain, TerrainConfig


def test_flat_kinds_have_no_knots():
    for cfg in (TerrainConfig(), TerrainConfig(kind="slope", slope_deg=0.0),
                TerrainConfig(kind="steps", steps=[])):  # fmt: skip
        t = Terrain(cfg)
        assert t.flat and len(t.xs) == 0
        assert np.array_equal(t.height(np.array([-3.0, 0.0, 7.5])), np.zeros(3))


def test_slope_heights_by_hand():
    t = Terrain(TerrainConfig(kind="slope", slope_deg=6.0, start_x_m=1.0, length_m=100.0))
    x = np.array([-5.0, 0.99, 1.0, 2.0, 11.0, 101.0, 150.0])
    tan6 = math.tan(math.radians(6.0))
    want = [0.0, 0.0, 0.0, tan6, 10 * tan6, 100 * tan6, 100 * tan6]
    np.testing.assert_allclose(t.height(x), want, rtol=1e-12, atol=1e-15)


def test_steps_change_the_level_from_their_x_on():
    t = Terrain(TerrainConfig(kind="steps", steps=[[3.0, -0.03], [2.0, 0.05]]))
    x = np.array([0.0, 1.999, 2.0, 2.5, 3.0, 10.0])
    np.testing.assert_allclose(t.height(x), [0.0, 0.0, 0.05, 0.05, 0.02, 0.02], atol=1e-15)
    xs, hs = t.profile(0.0, 5.0, n=50)  # the picture draws both heights at each riser
    at2 = hs[xs == 2.0]
    assert 0.0 in at2 and 0.05 in at2


def test_uneven_ground_is_seeded_and_bounded():
    cfg = TerrainConfig(kind="uneven", amplitude_m=0.02, wavelength_m=0.5, seed=3)
    a, b = Terrain(cfg), Terrain(cfg)
    other = Terrain(TerrainConfig(kind="uneven", amplitude_m=0.02, wavelength_m=0.5, seed=4))
    x = np.linspace(-1, 50, 1000)
    assert np.array_equal(a.height(x), b.height(x))
    assert not np.array_equal(a.height(x), other.height(x))
    assert np.abs(a.height(x)).max() <= 0.02 and a.height(np.array([0.5]))[0] == 0.0
    # linear between knots: the midpoint of two knots is their mean
    mid = (a.xs[3] + a.xs[4]) / 2
    assert a.height(np.array([mid]))[0] == pytest.approx((a.hs[3] + a.hs[4]) / 2, abs=1e-15)


def test_bad_terrain_is_refused():
    with pytest.raises(ValueError, match="env.terrain.kind"):
        TerrainConfig(kind="hills")
    with pytest.raises(ValueError, match=r"env.terrain.steps\[0\]"):
        TerrainConfig(kind="steps", steps=[[1.0]])


def test_zero_height_terrain_is_bitwise_the_flat_ground():
    """Knots at height 0 take the terrain path of the contact model (a lookup per foot
    per step) and give, to the bit, the flat ground's motion: z - 0.0 is z."""
    rng = np.random.default_rng(0)
    torques = rng.normal(0, 30, size=(40, 20, 1, 6))
    flat = BulletPhysics(1)
    zero = BulletPhysics(1, terrain=Terrain(TerrainConfig(kind="steps", steps=[[-1.0, 0.0],
                                                                              [0.5, 0.0]])))  # fmt: skip
    assert not zero.terrain.flat
    for interval in torques:
        flat.advance(interval, np.ones(1, dtype=bool))
        zero.advance(interval, np.ones(1, dtype=bool))
        assert np.array_equal(flat.measurements, zero.measurements)


def test_raised_ground_holds_the_body_where_the_ground_predicts():
    """The whole ground 0.1 m up: legs straight and vertical settle with the feet
    total weight / (2 kg) below the ground's new level, the hip 0.1 m higher than on
    flat ground; the heights above ground equal those of the flat ground."""
    raised = Terrain(TerrainConfig(kind="steps", steps=[[-5.0, 0.1]]))
    up, flat = BulletPhysics(1, terrain=raised), BulletPhysics(1)
    for phys, z in ((up, 1.2), (flat, 1.1)):
        phys.reset(np.array([0]), np.array([[0.0, z, 0.0, 0.0, 0.0, 0.0]]), np.zeros((1, 6)))
        for _ in range(3):
            phys.advance(np.zeros((1000, 1, 6)), np.ones(1, dtype=bool))
    sink = TOTAL_MASS * GRAVITY / (2 * 10000.0)
    assert up.foot_pos[0, 1] == pytest.approx(0.1 - sink, abs=2e-4)
    np.testing.assert_allclose(up.foot_height, flat.foot_height, atol=1e-9)
    assert up.hip_height[0] == pytest.approx(flat.hip_height[0], abs=1e-9)
