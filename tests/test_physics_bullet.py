"""The PyBullet backend against the model: the spec's reference run, the ground's
equilibrium, and PyBullet's own kinematics as oracles; the batch equals its clients."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from cpgrl.envs.body import GRAVITY, SHANK_LENGTH, TOTAL_MASS
from cpgrl.envs.physics import PhysicsConfig
from cpgrl.envs.physics.bullet import BipedClient, BulletPhysics
from cpgrl.envs.reference import Q_NAMES
from cpgrl.envs.reference import replay_open_loop as replay


def test_initial_condition_matches_spec(reference):
    phys = BipedClient()
    o = phys.measurements
    # spec section 5: right foot 3.5 mm and left foot 16 mm above ground
    assert o[13] == pytest.approx(0.0035, abs=1e-4)
    assert o[15] == pytest.approx(0.0165, abs=1e-4)
    for i, name in enumerate(Q_NAMES):
        assert o[i] == pytest.approx(reference[name][0], abs=1e-7)


def test_foot_kinematics_agree_with_pybullet():
    """The foot point computed in the theta convention equals PyBullet's own shank pose."""
    phys = BipedClient()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = [0.3, 1.2, *rng.uniform(-0.6, 0.6, 4)]
        q[4] = q[2] + abs(q[4])  # knees flexed
        q[5] = q[3] + abs(q[5])
        o = phys.reset(q)
        for leg, link in ((0, phys.joints[3]), (1, phys.joints[5])):
            com, orn = pybullet.getLinkState(phys.body, link, physicsClientId=phys._p._client)[:2]
            rot = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
            foot = np.array(com) + rot @ np.array([0, 0, -SHANK_LENGTH / 2])
            assert o[12 + 2 * leg] == pytest.approx(foot[0], abs=1e-9)
            assert o[13 + 2 * leg] == pytest.approx(foot[2], abs=1e-9)


def test_straight_legs_settle_where_ground_predicts():
    """Both legs straight and vertical, no torques: an equilibrium; the feet sink by
    total weight / (2 kg) = 3.43 cm."""
    phys = BipedClient()
    phys.reset((0.0, 1.1, 0.0, 0.0, 0.0, 0.0))
    for _ in range(3000):
        phys.step([0.0] * 6)
    assert phys.refresh()
    o = phys.measurements
    sink = TOTAL_MASS * GRAVITY / (2 * phys.config.kg)
    assert sink == pytest.approx(0.0343, abs=1e-4)
    assert o[13] == pytest.approx(-sink, abs=2e-4)
    assert o[15] == pytest.approx(-sink, abs=2e-4)
    assert o[17] + o[19] == pytest.approx(TOTAL_MASS * GRAVITY, rel=1e-3)
    assert abs(o[0]) < 1e-6 and np.abs(o[2:6]).max() < 1e-6


@pytest.mark.parametrize("dt", [0.5e-3, 1e-3, 2e-3])
def test_open_loop_replay_tracks_reference(reference, dt):
    """The reference's torques, replayed open loop, reproduce the hip path and the
    angles over 0.3 s. Measured (docs/physics.md): hip <= 0.8 mm, angles <= 28 mrad."""
    dev = replay(reference, PhysicsConfig(dt=dt), 0.3)
    assert dev["hip_x"] < 1.5e-3 and dev["hip_z"] < 1.5e-3, dev
    assert max(dev[n] for n in Q_NAMES[2:]) < 0.035, dev


def test_external_force_and_jacobian_ground_agree(reference):
    """A ground force applied at the foot point (applyExternalForce) and the same force
    mapped onto the joints through the leg's Jacobian give the same motion."""
    a = replay(reference, PhysicsConfig(ground_force="joint"), 0.2)
    b = replay(reference, PhysicsConfig(ground_force="external"), 0.2)
    for name in Q_NAMES:
        assert a[name] == pytest.approx(b[name], abs=2e-3), name


def test_knee_limit_blocks_hyperextension():
    """Pushing the knee into hyper-extension with a large torque: flexion stays >= 0."""
    phys = BipedClient()
    phys.reset((0.0, 2.0, 0.0, 0.0, 0.0, 0.0))
    worst = 0.0
    for _ in range(200):
        phys.step([0.0, 0.0, 100.0, 100.0, 0.0, 0.0])  # +Tr3 extends the knee
        phys.refresh()
        o = phys.measurements
        worst = min(worst, o[4] - o[2], o[5] - o[3])
    assert worst > -2e-3


def test_ankle_torque_only_in_stance():
    a, b = BipedClient(), BipedClient()
    a.reset((0.0, 2.0, 0.1, -0.1, 0.2, 0.0))  # airborne: no contact
    b.reset((0.0, 2.0, 0.1, -0.1, 0.2, 0.0))
    for _ in range(50):
        a.step([0, 0, 0, 0, 300.0, -300.0])
        b.step([0, 0, 0, 0, 0, 0])
    a.refresh(), b.refresh()
    np.testing.assert_allclose(a.measurements, b.measurements, atol=1e-12)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="dt"):
        PhysicsConfig(dt=-1.0)
    with pytest.raises(ValueError, match="knee"):
        PhysicsConfig(knee="spring")
    with pytest.raises(ValueError, match="6 entries"):
        BipedClient().reset((0.0, 1.0))
    assert math.isfinite(BipedClient().measurements.sum())


def test_the_batch_equals_its_clients_one_by_one():
    """BulletPhysics over 3 sub-envs (one advance call per interval) gives, bitwise, the
    measurements of 3 clients stepped by hand; an inactive sub-env does not move."""
    rng = np.random.default_rng(1)
    torques = rng.normal(0, 40, size=(4, 10, 3, 6))  # 4 intervals of 10 steps
    batch = BulletPhysics(3)
    clients = [BipedClient() for _ in range(3)]
    active = np.array([True, True, False])
    for interval in torques:
        assert batch.advance(interval, active).all()
        for i, c in enumerate(clients):
            if active[i]:
                for tau in interval:
                    c.step(tau[i])
                c.refresh()
    for i in range(2):
        assert np.array_equal(batch.measurements[i], clients[i].measurements)
    assert np.array_equal(batch.measurements[2], BipedClient().measurements)  # never stepped
    assert np.allclose(batch.time, [0.04, 0.04, 0.0])


def test_a_hip_load_is_the_hip_mass():
    """set_hip_mass changes PyBullet's hip link mass (the oracle: getDynamicsInfo), and a
    heavier hip sinks the legs-straight equilibrium by the added weight over 2 kg."""
    batch = BulletPhysics(2)
    batch.set_hip_mass([1], 48.0 + 10.0)
    c = batch.clients[1]
    assert pybullet.getDynamicsInfo(c.body, 1, physicsClientId=c._p._client)[0] == 58.0
    batch.reset(np.arange(2), np.tile([0.0, 1.1, 0.0, 0.0, 0.0, 0.0], (2, 1)), np.zeros((2, 6)))
    for _ in range(3):
        batch.advance(np.zeros((1000, 2, 6)), np.ones(2, dtype=bool))
    extra_sink = batch.measurements[0, 13] - batch.measurements[1, 13]
    assert extra_sink == pytest.approx(10.0 * GRAVITY / (2 * 10000.0), rel=2e-2)
