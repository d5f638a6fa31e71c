"""The torch CPG module: batching, integrators and gradients (BPTT)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpgrl.cpg import matsuoka
from cpgrl.cpg.network import CPG_PARAMS, CPGConfig, MatsuokaCPG


def drive(n_steps, batch, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n_steps, *batch, 12, generator=g, dtype=torch.float64)


def test_batched_equals_looped():
    cpg = MatsuokaCPG(dtype=torch.float64)
    d = drive(300, (4,))
    u, v = cpg.initial_state((4,), dtype=torch.float64)
    us, _ = cpg.rollout(u, v, d, 1e-3, 300)
    for i in range(4):
        ui, vi = cpg.initial_state((), dtype=torch.float64)
        usi, _ = cpg.rollout(ui, vi, d[:, i], 1e-3, 300)
        torch.testing.assert_close(us[:, i], usi, rtol=0, atol=1e-12)


def test_the_compiled_interval_equals_the_pure_functions():
    """cpgrl.envs.kernels.cpg_interval (the env's CPG) against matsuoka.euler_step on
    numpy arrays (the pure functions, an independent path): the state after each
    interval and the torques relu(u) @ TORQUE_MATRIX written before each physics step."""
    from cpgrl.envs import kernels
    from cpgrl.envs.reference import TORQUE_MATRIX

    w, tau, tau_adapt, beta, u0 = CPGConfig().arrays()
    n, steps = 3, 30
    u, v = np.zeros((n, 12)), np.zeros((n, 12))
    u_ref, v_ref = u.copy(), v.copy()
    torques = np.zeros((steps, n, 6))
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        d = (torch.randn(n, 12, generator=g, dtype=torch.float64) * 2).numpy()
        kernels.cpg_interval(u, v, d, np.ones(n, dtype=bool), 1e-3, steps, w, tau, tau_adapt,
                             beta, np.full(n, u0), TORQUE_MATRIX, False, torques)  # fmt: skip
        for k in range(steps):
            np.testing.assert_allclose(torques[k], matsuoka.relu(u_ref) @ TORQUE_MATRIX,
                                       rtol=1e-12, atol=1e-12)  # fmt: skip
            u_ref, v_ref = matsuoka.euler_step(u_ref, v_ref, d, 1e-3, w, tau, tau_adapt, beta, u0)
        np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(v, v_ref, rtol=1e-12, atol=1e-12)


def euler_vs_fine_rk4(dt: float, seconds: float = 1.0) -> torch.Tensor:
    """|y_euler - y_rk4| of the free-running network (Taga's constants, no feedback):
    Euler at ``dt`` against RK4 at 0.1 ms, sampled at the same instants."""
    cpg = MatsuokaCPG(dtype=torch.float64)
    u, v = cpg.initial_state((), dtype=torch.float64)
    zero = torch.zeros(12, dtype=torch.float64)
    n, m = int(round(seconds / dt)), int(round(dt / 1e-4))
    ue, _ = cpg.rollout(u, v, zero, dt, n)
    rk4 = MatsuokaCPG(CPGConfig(integrator="rk4"), dtype=torch.float64)
    ur, _ = rk4.rollout(u, v, zero, 1e-4, n * m)
    return (matsuoka.relu(ue) - matsuoka.relu(ur[m - 1 :: m])).abs()


def test_euler_at_physics_step_agrees_with_fine_rk4():
    """Euler at 1 ms (the default physics step) against RK4 at a 10x smaller step over 1 s.
    Measured: max 0.090, mean 0.0052, on outputs that range over [0, 4.1]; and the error
    halves with the step (first order)."""
    err = euler_vs_fine_rk4(1e-3)
    assert err.max() < 0.12 and err.mean() < 0.008
    ratio = err.max() / euler_vs_fine_rk4(0.5e-3).max()
    assert 1.7 < ratio < 2.3


def test_free_network_oscillates_in_antiphase():
    cpg = MatsuokaCPG(dtype=torch.float64)
    u, v = cpg.initial_state((), dtype=torch.float64)
    u0 = u.clone()
    u0[0] = 0.1  # break the symmetry
    us, _ = cpg.rollout(u0, v, torch.zeros(12, dtype=torch.float64), 1e-3, 4000)
    y = matsuoka.relu(us[2000:]).numpy()
    assert np.corrcoef(y[:, 0], y[:, 1])[0, 1] < -0.5  # right hip flexor vs extensor
    assert np.corrcoef(y[:, 0], y[:, 2])[0, 1] < -0.5  # right vs left hip flexor
    assert y[:, 0].std() > 0.1


def test_gradients_through_two_seconds_are_finite():
    cpg = MatsuokaCPG(CPGConfig(learnable=list(CPG_PARAMS)))
    u, v = cpg.initial_state(())
    u = u + 0.1 * torch.arange(12) / 12
    d = torch.zeros(12, requires_grad=True)
    us, vs = cpg.rollout(u, v, d, 1e-3, 2000)
    loss = matsuoka.relu(us).pow(2).mean() + vs.mean()
    loss.backward()
    for name, p in cpg.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    assert torch.isfinite(d.grad).all() and d.grad.abs().sum() > 0
    assert {n for n, _ in cpg.named_parameters()} == set(CPG_PARAMS)


def test_module_holds_no_state():
    cpg = MatsuokaCPG()
    before = {k: v.clone() for k, v in cpg.state_dict().items()}
    u, v = cpg.initial_state((2,))
    cpg.rollout(u, v, torch.ones(2, 12), 1e-3, 50)
    for k, val in cpg.state_dict().items():
        assert torch.equal(before[k], val), k


def test_bad_config():
    with pytest.raises(ValueError, match="integrator"):
        CPGConfig(integrator="midpoint")
    with pytest.raises(ValueError, match="learnable"):
        CPGConfig(learnable=["gamma"])


def test_free_oscillation_follows_matsuokas_condition():
    """Taga's CPG alone oscillates (each pair meets 1 + tau/tau' < |w| < 1 + beta); a
    W_act that cancels each pair's mutual inhibition (|w| = 0 fails the condition) stops
    it, as it would break the CPG a learned W_act must keep."""
    import numpy as np

    from cpgrl.cpg import matsuoka
    from cpgrl.cpg.network import free_oscillation

    cfg = CPGConfig()
    w, tau, tau_adapt, beta, _ = (np.asarray(a) for a in cfg.arrays())
    assert all(matsuoka.pair_oscillates(tau[2 * i], tau_adapt[2 * i], float(beta), w[2 * i, 2 * i + 1])
               for i in range(6))  # fmt: skip
    free = free_oscillation(cfg)
    assert free["oscillates"] and 0.5 < free["period_s"] < 5.0 and free["amplitude"] > 1.0
    cancel = np.zeros((12, 12))
    for i in range(6):
        f, e = 2 * i, 2 * i + 1
        cancel[f, e], cancel[e, f] = -w[f, e], -w[e, f]
    assert not matsuoka.pair_oscillates(tau[0], tau_adapt[0], float(beta), 0.0)
    dead = free_oscillation(cfg, w_act=cancel)
    assert not dead["oscillates"] and dead["amplitude"] < 1e-3
