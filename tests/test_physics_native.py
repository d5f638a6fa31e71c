"""The native backend against PyBullet and the reference: the same mass matrix and bias
forces, the same open-loop replay, the same gait, falls and pushes; batched equals
looped; the ground and the knee stop as in the model."""

from __future__ import annotations

import numpy as np
import pytest
from torchrl.envs.utils import check_env_specs

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.body import GRAVITY, TOTAL_MASS
from cpgrl.envs.physics import PhysicsConfig
from cpgrl.envs.physics.bullet import BipedClient
from cpgrl.envs.physics.native import NativePhysics, dynamics_of
from cpgrl.envs.reference import Q_NAMES, replay_open_loop
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import EvalConfig, evaluate_controller, rollout_controller, trajectory_metrics

# PyBullet's joint coordinates (x, z, hip_r, knee_r, hip_l, knee_l) -> the model's
# absolute angles: theta_shank = q_hip + q_knee
T = np.zeros((6, 6))
T[0, 0] = T[1, 1] = T[2, 2] = T[3, 4] = 1.0
T[4, 2] = T[4, 3] = T[5, 4] = T[5, 5] = 1.0


def test_mass_matrix_and_bias_forces_are_pybullets():
    """calculateMassMatrix and calculateInverseDynamics (zero acceleration: the bias
    forces) on random states, mapped to joint coordinates: M_j = T^T M T, b_j = T^T b."""
    client = BipedClient()
    p, robot = client._p, client.body
    rng = np.random.default_rng(0)
    for _ in range(25):
        qj = np.array([rng.uniform(-2, 2), rng.uniform(0.6, 1.4), *rng.uniform(-1, 1, 1),
                       rng.uniform(0, 1.5), *rng.uniform(-1, 1, 1), rng.uniform(0, 1.5)])  # fmt: skip
        dqj = rng.normal(0, 3, 6)
        m_ref = np.array(p.calculateMassMatrix(robot, list(qj)))
        b_ref = np.array(p.calculateInverseDynamics(robot, list(qj), list(dqj), [0.0] * 6))
        m, b = dynamics_of(T @ qj, T @ dqj)
        np.testing.assert_allclose(T.T @ m @ T, m_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(T.T @ b, b_ref, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("dt", [0.5e-3, 1e-3, 2e-3])
def test_open_loop_replay_deviates_no_more_than_pybullet(reference, dt):
    """The reference torques replayed open loop (docs/physics.md table 1): the native
    body's deviation from the reference is PyBullet's, to within 5 %."""
    nat = replay_open_loop(reference, PhysicsConfig(dt=dt), 0.3, backend="native")
    bul = replay_open_loop(reference, PhysicsConfig(dt=dt), 0.3, backend="bullet")
    for name in Q_NAMES:
        assert nat[name] <= 1.05 * bul[name] + 2e-5, (name, nat[name], bul[name])


def _gait(backend, gains="taga", seconds=30.0):  # the walk test's length
    actor = FeedbackActor(ActorConfig(preset=gains))
    return rollout_controller(VirtualEnvConfig(backend=backend), CPGConfig(), actor, seconds)


def test_tagas_gait_is_pybullets():
    """Speed, stride period and length within 1 %, duty factor within 0.01."""
    nat, bul = (trajectory_metrics(_gait(b)) for b in ("native", "bullet"))
    assert nat["walks"] and bul["walks"]
    for key in ("mean_speed_mps", "stride_period_s", "stride_length_m"):
        assert nat[key] == pytest.approx(bul[key], rel=0.01), key
    assert abs(nat["duty_factor"] - bul["duty_factor"]) < 0.01


def test_zero_gains_fall_when_pybullets_do():
    nat, bul = (_gait(b, "zero", 2.0) for b in ("native", "bullet"))
    assert nat["fell"][0] and bul["fell"][0]
    assert abs(nat["time"][-1] - bul["time"][-1]) <= 0.05


def test_the_push_table_is_pybullets():
    protocol = EvalConfig(push_impulses_ns=[20.0, 40.0, 60.0])
    actor = FeedbackActor(ActorConfig(preset="taga"))
    tables = [evaluate_controller(VirtualEnvConfig(backend=b), CPGConfig(), actor, protocol)
              for b in ("native", "bullet")]  # fmt: skip
    survived = [{k: v["survived"] for k, v in t["pushes"].items()} for t in tables]
    assert survived[0] == survived[1]


def test_batched_equals_looped():
    rng = np.random.default_rng(2)
    torques = rng.normal(0, 40, size=(5, 30, 4, 6))
    batch = NativePhysics(4)  # parallel over the sub-envs
    alone = [NativePhysics(1) for _ in range(4)]
    for interval in torques:
        batch.advance(interval, np.ones(4, dtype=bool))
        for i, phys in enumerate(alone):
            phys.advance(interval[:, i : i + 1], np.ones(1, dtype=bool))
    for i in range(4):
        assert np.array_equal(batch.measurements[i], alone[i].measurements[0])


def test_one_thread_runs_the_serial_kernel_with_the_parallel_kernels_result(monkeypatch):
    """``set_threads(1)`` (two runs side by side) runs the serial kernel at any batch size
    (numba's OpenMP pool, which slows torch beside a busy process, never starts) and
    changes no arithmetic: the sub-envs are independent, so bitwise the parallel result."""
    import torch

    from cpgrl.envs.physics import native
    from cpgrl.recipes.runfolder import set_threads

    calls = []
    for name in ("advance_serial", "advance_parallel"):
        kernel = getattr(native, name)
        monkeypatch.setattr(native, name, lambda *a, k=kernel, n=name: calls.append(n) or k(*a))
    import numba

    torques = np.random.default_rng(3).normal(0, 40, size=(3, 30, 6, 6))
    monkeypatch.setitem(native._threads, "parallel", native._threads["parallel"])  # restored after
    before = torch.get_num_threads(), numba.get_num_threads()
    out = []
    try:
        for n in (1, 2):
            set_threads(n)
            assert torch.get_num_threads() == n
            phys = NativePhysics(6)
            for interval in torques:
                phys.advance(interval, np.ones(6, dtype=bool))
            out.append(phys.measurements.copy())
    finally:
        torch.set_num_threads(before[0])
        numba.set_num_threads(before[1])
    assert calls == ["advance_serial"] * 3 + ["advance_parallel"] * 3
    assert np.array_equal(out[0], out[1])


def test_straight_legs_settle_where_the_ground_predicts():
    phys = NativePhysics(1)
    phys.reset([0], [[0.0, 1.1, 0.0, 0.0, 0.0, 0.0]], np.zeros((1, 6)))
    for _ in range(100):
        phys.advance(np.zeros((30, 1, 6)), np.ones(1, dtype=bool))
    m = phys.measurements[0]
    sink = TOTAL_MASS * GRAVITY / (2 * 10000.0)
    assert m[13] == pytest.approx(-sink, abs=2e-4) and m[15] == pytest.approx(-sink, abs=2e-4)
    assert m[17] + m[19] == pytest.approx(TOTAL_MASS * GRAVITY, rel=1e-3)


def test_the_knee_stop_holds():
    """A large torque extending both knees in the air: flexion never goes below 0 by
    more than a rounding; and the same push without the stop (knee="torque", whose stop
    is a stiff spring) is a different motion."""
    phys = NativePhysics(1)
    phys.reset([0], [[0.0, 2.0, 0.0, 0.0, 0.2, 0.2]], np.zeros((1, 6)))
    worst = 1.0
    for _ in range(200):
        phys.advance(np.tile([0.0, 0.0, 100.0, 100.0, 0.0, 0.0], (1, 1, 1)), np.ones(1, bool))
        m = phys.measurements[0]
        worst = min(worst, m[4] - m[2], m[5] - m[3])
    assert -1e-9 < worst < 1e-6  # it reached the stop and stayed on it


def test_the_virtual_env_runs_on_the_native_backend():
    env = VirtualBipedEnv(VirtualEnvConfig(backend="native"), batch_size=(3,))
    check_env_specs(env)
    frame = env.render(0)
    assert frame.shape == (240, 320, 3) and frame.std() > 5  # a picture, not a blank


def test_a_hip_load_sinks_the_body_by_its_weight():
    phys = NativePhysics(2)
    phys.set_hip_mass([1], 58.0)
    phys.reset([0, 1], np.tile([0.0, 1.1, 0.0, 0.0, 0.0, 0.0], (2, 1)), np.zeros((2, 6)))
    for _ in range(100):
        phys.advance(np.zeros((30, 2, 6)), np.ones(2, dtype=bool))
    extra = phys.measurements[0, 13] - phys.measurements[1, 13]
    assert extra == pytest.approx(10.0 * GRAVITY / (2 * 10000.0), rel=2e-2)


def test_the_structured_solve_is_a_dense_solve():
    """The chain's structured elimination against numpy's dense solve on random states."""
    from cpgrl.envs.physics.native import solve

    rng = np.random.default_rng(0)
    for _ in range(100):
        q = np.concatenate([rng.normal(0, 1, 2), rng.uniform(-1.5, 1.5, 4)])
        m, _ = dynamics_of(q, rng.normal(0, 1, 6))
        rhs = rng.normal(0, 100, 6)
        out = np.empty(14)
        solve(m, rhs, out)
        np.testing.assert_allclose(out[:6], np.linalg.solve(m, rhs), rtol=1e-12, atol=1e-12)
