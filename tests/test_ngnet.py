"""NGnet and on-line EM against closed forms, batch statistics, direct algebra and
autograd (Sato & Ishii 2000)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cpgrl.ngnet import NGnet, NGnetConfig, online_em
from cpgrl.ngnet import functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ngnet_reference  # noqa: E402  (the kernels' torch twins)

D64 = torch.float64


def stream(n, dim, seed=0, fn=None):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, dim, generator=g, dtype=D64) * 2 - 1
    y = (fn or (lambda x: torch.sin(3 * x[:, :1])))(x)
    return x, y


def nmse(net, x, y):
    with torch.no_grad():
        return float(((net(x) - y) ** 2).mean() / y.var())


# ---------------------------------------------------------------- eta schedules
def test_eta_lambda_one_is_one_over_t():
    etas = online_em.eta_sequence(200, "constant", lam=1.0)
    assert etas == pytest.approx([1.0 / t for t in range(1, 201)], rel=1e-12)


def test_eta_inverse_linear_is_exact():
    a, c = 0.3, 2.0
    etas = online_em.eta_sequence(500, "inverse_linear", a=a, c=c)
    assert etas == pytest.approx([1.0 / (a * t + c) for t in range(1, 501)], rel=1e-12)


def test_eta_constant_lambda_tends_to_one_minus_lambda():
    etas = online_em.eta_sequence(20000, "constant", lam=0.999)
    assert etas[-1] == pytest.approx(1e-3, rel=1e-6)
    # closed form of the recursion: 1/eta(t) = sum_{k<t} lambda^k
    assert etas[99] == pytest.approx((1 - 0.999) / (1 - 0.999**100), rel=1e-12)


def test_annealed_schedule_reaches_its_memory():
    etas = online_em.eta_sequence(30000, "annealed", lam=0.999, lam_start=0.9, tau=500)
    assert etas[50] > 0.05 and etas[-1] == pytest.approx(1e-3, rel=1e-3)


# ---------------------------------------------------------------- statistics
def test_lambda_one_statistics_are_batch_means():
    """One unit (P = 1), lambda = 1, no ridge: the statistics are the batch means about
    the unit's origin (the first sample), plus the new unit's prior chi^2 I weighing 1/t."""
    x, y = stream(300, 3)
    cfg = NGnetConfig(max_units=1, alpha=0.0, init_width=0.5, produce_error=math.inf)
    net = NGnet(3, 1, cfg)
    net.update_many(x, y)
    t = len(x)
    torch.testing.assert_close(net.origin[0], x[0])
    xt = F.augment(x - x[0])
    prior = torch.zeros(4, 4, dtype=D64)
    prior[:3, :3] = 0.25 * torch.eye(3, dtype=D64)
    torch.testing.assert_close(net.s1[0], torch.tensor(1.0, dtype=D64))
    torch.testing.assert_close(net.mu[0], x.mean(0))
    torch.testing.assert_close(net.c[0], xt.T @ xt / t + prior / t)
    torch.testing.assert_close(net.b[0], (y.T @ xt) / t)
    # W~ solves the (prior-regularised) normal equations
    w = torch.linalg.solve(net.c[0], net.b[0].T).T
    torch.testing.assert_close(net.w[0], w, rtol=1e-7, atol=1e-9)


def test_recursive_inverse_equals_direct_inverse():
    x, y = stream(400, 4, fn=lambda x: torch.cos(2 * x[:, :1]) * x[:, 1:2])
    net = NGnet(4, 1, NGnetConfig(max_units=6, alpha=0.1, ridge_every=1, lam=0.995, init_width=0.4))
    net.update_many(x, y)
    live = net.alive
    assert net.n_units >= 2
    torch.testing.assert_close(net.l[live], torch.linalg.inv(net.c[live]), rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(
        net.logdet_c[live], torch.linalg.slogdet(net.c[live])[1], rtol=1e-8, atol=1e-8
    )
    torch.testing.assert_close(
        net.w[live], net.b[live] @ torch.linalg.inv(net.c[live]), rtol=1e-6, atol=1e-6
    )


def test_recursive_and_direct_solvers_agree():
    x, y = stream(300, 2)
    kw = dict(max_units=8, ridge_every=1, lam=0.998, init_width=0.3)
    a, b = (
        NGnet(2, 1, NGnetConfig(solver="recursive", **kw)),
        NGnet(2, 1, NGnetConfig(solver="direct", **kw)),
    )
    a.update_many(x, y)
    b.update_many(x, y)
    assert a.n_units == b.n_units
    grid = torch.linspace(-1, 1, 50, dtype=D64)[:, None].expand(50, 2).contiguous()
    torch.testing.assert_close(a(grid), b(grid), rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------- the module
def trained(dim=3, n=500, **kw):
    x, y = stream(n, dim, fn=lambda x: torch.sin(3 * x[:, :1]) + x[:, 1:2] ** 2)
    net = NGnet(dim, 1, NGnetConfig(init_width=0.3, **kw))
    net.update_many(x, y)
    return net, x, y


def test_analytic_gradient_equals_autograd():
    net, x, _ = trained()
    z = x[:20].clone().requires_grad_(True)
    (auto,) = torch.autograd.grad(net(z).sum(), z)
    torch.testing.assert_close(net.grad_input(z.detach()), auto, rtol=1e-7, atol=1e-9)


def test_one_unit_gradient_is_its_slope():
    net = NGnet(2, 1, NGnetConfig(max_units=1, produce_error=math.inf))
    x, y = stream(50, 2, fn=lambda x: 2 * x[:, :1] - x[:, 1:2])
    net.update_many(x, y)
    torch.testing.assert_close(net.grad_input(x[:3]), net.w[0, 0, :2].expand(3, 2))


def test_update_leaves_no_graph_and_forward_has_no_side_effect():
    net, x, y = trained()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    z = x[:5].clone().requires_grad_(True)
    net(z).sum().backward()
    for k, v in net.state_dict().items():
        assert torch.equal(before[k], v), k
    net.update(z[0], y[0])
    for name, buf in net.named_buffers():
        assert buf.grad_fn is None and not buf.requires_grad, name
    assert list(net.parameters()) == []


def test_state_dict_round_trip():
    net, x, _ = trained()
    clone = NGnet(3, 1, net.config)
    clone.load_state_dict(net.state_dict())
    assert torch.equal(clone(x), net(x))
    d1, d2 = net.update(x[0], torch.ones(1)), clone.update(x[0], torch.ones(1))
    assert d1 == d2


def test_bad_input_raises_and_leaves_state_unchanged():
    net, x, y = trained()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    bad = [
        (torch.zeros(4), torch.zeros(1), "3 entries"),
        (torch.zeros(3), torch.zeros(2), "1 entries"),
        (torch.tensor([0.0, math.nan, 0.0]), torch.zeros(1), "NaN or inf"),
        (torch.zeros(3), torch.tensor([math.inf]), "NaN or inf"),
    ]
    for xb, yb, msg in bad:
        with pytest.raises(ValueError, match=msg):
            net.update(xb, yb)
    with pytest.raises(ValueError, match="NaN or inf"):
        net.update_many(torch.cat([x[:3], torch.full((1, 3), math.nan, dtype=D64)]), y[:4])
    with pytest.raises(ValueError, match="last dimension 3"):
        net(torch.zeros(2, 5))
    for k, v in net.state_dict().items():
        assert torch.equal(before[k], v), k


# ---------------------------------------------------------------- production / deletion
def test_units_are_produced_capped_and_deleted():
    cfg = NGnetConfig(max_units=3, lam=0.99, init_width=0.1, produce_error=0.2, delete_patience=200)
    net = NGnet(1, 1, cfg)
    left = torch.linspace(-1, -0.5, 60, dtype=D64)[:, None]
    net.update_many(left.repeat(5, 1), torch.zeros(300, 1, dtype=D64))
    n0 = net.n_units
    d = net.update(torch.tensor([0.9], dtype=D64), torch.tensor([5.0], dtype=D64))  # far and wrong
    assert d["produced"] == 1 and net.n_units == n0 + 1 <= 3
    far = int(torch.nonzero(net.alive & (net.mu[:, 0] > 0.8))[0])
    deleted = 0
    for _ in range(4):  # only the left region from now on: the far unit's <<1>> decays
        deleted += net.update_many(left.repeat(5, 1), torch.zeros(300, 1, dtype=D64))["deleted"]
    assert deleted >= 1 and not net.alive[far]
    for k in range(50):  # the cap holds however many far samples arrive
        net.update(
            torch.tensor([-1 + 0.04 * k], dtype=D64), torch.tensor([10.0 * (k % 2)], dtype=D64)
        )
        assert net.n_units <= 3


# ---------------------------------------------------------------- regression
def target_2d(x):
    return torch.maximum(
        torch.maximum(torch.exp(-10 * x[:, 0] ** 2), torch.exp(-50 * x[:, 1] ** 2)),
        1.25 * torch.exp(-5 * (x[:, 0] ** 2 + x[:, 1] ** 2)),
    )[:, None]


def grid_2d():
    g = torch.linspace(-1, 1, 41, dtype=D64)
    return torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)


def noisy_2d(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 2, generator=g, dtype=D64) * 2 - 1
    return x, target_2d(x) + 0.1 * torch.randn(n, 1, generator=g, dtype=D64)


def test_sine_to_one_percent():
    net = NGnet(1, 1, NGnetConfig(init_width=0.1, produce_error=0.05))
    x, y = stream(4000, 1, fn=lambda x: torch.sin(math.pi * x))
    net.update_many(x, y)
    grid = torch.linspace(-1, 1, 201, dtype=D64)[:, None]
    assert nmse(net, grid, torch.sin(math.pi * grid)) < 0.01


def test_2d_function_10k_samples():
    """Measured (benchmarks/bench_ngnet.py): nMSE 0.021 after 10k samples."""
    net = NGnet(2, 1, NGnetConfig(init_width=0.1))
    net.update_many(*noisy_2d(10_000))
    grid = grid_2d()
    assert nmse(net, grid, target_2d(grid)) < 0.03


@pytest.mark.slow
def test_2d_function_50k_samples():
    net = NGnet(2, 1, NGnetConfig(init_width=0.1))
    net.update_many(*noisy_2d(50_000))
    grid = grid_2d()
    assert nmse(net, grid, target_2d(grid)) <= 0.03


def test_constant_lambda_tracks_a_switching_target():
    cfg = NGnetConfig(init_width=0.15, lam=0.995, produce_error=0.15)
    net = NGnet(1, 1, cfg)
    grid = torch.linspace(-1, 1, 101, dtype=D64)[:, None]
    first, second = (lambda x: torch.sin(math.pi * x)), (lambda x: -torch.sin(math.pi * x))
    net.update_many(*stream(3000, 1, seed=1, fn=first))
    before = nmse(net, grid, first(grid))
    at = nmse(net, grid, second(grid))
    net.update_many(*stream(3000, 1, seed=2, fn=second))
    after = nmse(net, grid, second(grid))
    assert before < 0.02 and at > 1.0 and after < 0.02, (before, at, after)


def test_compiled_e_step_equals_the_torch_formulas():
    # cpgrl.ngnet.kernels.estep (the update's hot path) against cpgrl.ngnet.functional
    import numpy as np

    from cpgrl.ngnet import kernels

    net, x, y = trained(dim=3, n=400, max_units=40)
    assert 2 <= net.n_units < net.capacity  # some dead units too
    args = (net.mu, net.prec, net.logdet_cov, net.w)
    xs, ys = stream(20, 3, seed=5, fn=lambda x: torch.cos(x[:, :1]))
    for xi, yi in zip(xs, ys):
        p = np.empty(net.capacity)
        maha = np.empty(net.capacity)
        log_px, p_max, err = kernels.estep(
            xi.numpy(), yi.numpy(), *(t.numpy() for t in args), net.origin.numpy(),
            net.sigma2.numpy(), net.alive.numpy(), p, maha,
        )  # fmt: skip
        p_ref, log_px_ref = F.posterior(xi[None], yi[None], *args, net.sigma2, net.alive,
                                        origin=net.origin)  # fmt: skip
        y_hat = F.predict(xi[None], *args, net.alive, net.origin)[0]
        maha_ref = F.mahalanobis_sq(xi[None], net.mu, net.prec)[0]
        np.testing.assert_allclose(p, p_ref[0].numpy(), rtol=1e-9, atol=1e-12)
        assert log_px == pytest.approx(float(log_px_ref[0]), rel=1e-10)
        assert p_max == pytest.approx(float(p_ref.max()), rel=1e-10)
        assert err == pytest.approx(float((yi - y_hat).norm()), rel=1e-9, abs=1e-12)
        live = net.alive.numpy()
        np.testing.assert_allclose(maha[live], maha_ref[net.alive].numpy(), rtol=1e-10)
        assert np.isinf(maha[~live]).all()
    # the compiled forward (no gradient wanted) against the torch one (autograd)
    xg = xs.clone().requires_grad_(True)
    with torch.no_grad():
        fast = net(xs)
    torch.testing.assert_close(fast, net(xg).detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(fast, F.predict(xs, *args, net.alive, net.origin), rtol=1e-10,
                               atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("solver", ["recursive", "direct"])
def test_compiled_statistics_step_equals_its_torch_twin(solver):
    """kernels.accumulate and kernels.derive against online_em's plain-torch twins
    (vectorised over units, written from the formulas, not from the loops)."""
    import numpy as np

    from cpgrl.ngnet import kernels

    net, x, y = trained(dim=3, n=300, max_units=40, solver=solver)
    xs, ys = stream(5, 3, seed=9, fn=lambda x: torch.cos(x[:, :1]))
    for xi, yi in zip(xs, ys):
        v = online_em._views(net)
        p = np.empty(net.capacity)
        maha = np.empty(net.capacity)
        kernels.estep(xi.numpy(), yi.numpy(), v["mu"], v["prec"], v["logdet_cov"], v["w"],
                      v["origin"], v["sigma2"], v["alive"], p, maha)  # fmt: skip
        eta = 0.01
        ref = ngnet_reference.accumulate_reference(net, xi, yi, p, eta)
        cfg = net.config
        kernels.accumulate(xi.numpy(), yi.numpy(), p, eta, cfg.alpha, cfg.var_floor,
                           solver == "recursive", v["alive"], v["mu"], v["origin"], v["s1"],
                           v["sx"], v["c"], v["b"], v["syy"], v["l"], v["w"], v["logdet_c"],
                           v["pending"])  # fmt: skip
        for k, want in ref.items():
            torch.testing.assert_close(getattr(net, k), want, rtol=1e-9, atol=1e-10, msg=k)
        online_em._derive(net)
        for k, want in ngnet_reference.derive_reference(net).items():
            torch.testing.assert_close(getattr(net, k)[net.alive], want, rtol=1e-9, atol=1e-10,
                                       msg=k)  # fmt: skip


# ---------------------------------------------------------------- numerical safety
def _buffers(net):
    return {k: v.clone() for k, v in net.state_dict().items()}


def _assert_bitwise(net, before):
    for k, v in net.state_dict().items():
        assert torch.equal(before[k], v), k


@pytest.mark.parametrize("where", ["failed_status", "nonfinite_state"])
def test_a_failed_update_is_rolled_back_bitwise(monkeypatch, where):
    """A step that fails after changing the statistics (a factorisation that is not
    positive definite), or that leaves a non-finite state, restores every buffer, the
    sample count and eta included; a whole pass too."""
    from cpgrl.ngnet import kernels

    net, x, y = trained(ridge_every=1)
    before = _buffers(net)
    real = kernels.em_step

    def failing(*args):
        real(*args)  # the state changes ...
        if where == "failed_status":
            return kernels.NOT_POSITIVE_DEFINITE  # ... then the step fails
        args[22][:] = math.nan  # ... or leaves sigma2 non-finite
        return kernels.OK

    monkeypatch.setattr(online_em.kernels, "em_step", failing)
    with pytest.raises(online_em.NGnetUpdateError, match="state is left unchanged"):
        net.update(x[0] + 0.01, y[0])
    _assert_bitwise(net, before)
    with pytest.raises(online_em.NGnetUpdateError):
        net.update_many(x[:5] + 0.01, y[:5])  # a sequence is all or nothing too
    _assert_bitwise(net, before)
    monkeypatch.undo()
    net.update(x[0] + 0.01, y[0])  # and the net still learns
    assert int(net.t) == int(before["t"]) + 1


def test_a_failed_pass_is_rolled_back_bitwise(monkeypatch):
    """A whole critic pass is one transaction: a pass that leaves a state the check
    refuses is undone, every buffer bitwise; an input that would overflow is refused
    before the pass starts."""
    net, x, y = trained(dim=3)
    before = _buffers(net)
    monkeypatch.setattr(online_em, "_state_ok", lambda net: False)
    with pytest.raises(online_em.NGnetUpdateError, match="no longer finite"):
        online_em.td_pass(net, x[:50], torch.ones(50, dtype=D64), None, 0.9, 10)
    _assert_bitwise(net, before)
    monkeypatch.undo()
    with pytest.raises(ValueError, match="overflowing"):
        online_em.td_pass(net, x[:50], torch.full((50,), 1e200, dtype=D64), None, 0.9, 10)
    _assert_bitwise(net, before)
    out = online_em.td_pass(net, x[:50], torch.ones(50, dtype=D64), None, 0.9, 10)
    assert int(net.t) == int(before["t"]) + 50 and np.isfinite(out["errors"]).all()


def test_a_sample_whose_square_overflows_is_refused():
    net, x, y = trained()
    before = _buffers(net)
    with pytest.raises(ValueError, match="square overflows"):
        net.update(torch.full((3,), 1e155, dtype=D64), torch.zeros(1, dtype=D64))
    with pytest.raises(ValueError, match="square overflows"):
        net.update(torch.zeros(3, dtype=D64), torch.tensor([1e200], dtype=D64))
    _assert_bitwise(net, before)


def test_inputs_far_from_the_origin_learn_as_well_as_inputs_near_it():
    """Each unit's statistics are about its own origin: the same problem shifted by 1e6
    (where raw second moments are singular in float64) learns to the same accuracy,
    without an error, and every buffer stays finite."""
    x, y = stream(3000, 2, seed=3, fn=lambda x: torch.sin(3 * x[:, :1]) * x[:, 1:2])
    cfg = NGnetConfig(init_width=0.3, lam=0.999)
    near, far = NGnet(2, 1, cfg), NGnet(2, 1, cfg)
    near.update_many(x, y)
    far.update_many(x + 1e6, y)
    assert all(torch.isfinite(b).all() for b in far.buffers())
    xt, yt = stream(500, 2, seed=4, fn=lambda x: torch.sin(3 * x[:, :1]) * x[:, 1:2])
    e_near, e_far = nmse(near, xt, yt), nmse(far, xt + 1e6, yt)
    assert e_near < 0.05 and e_far < 1.5 * e_near + 0.01, (e_near, e_far)


def test_the_same_sample_repeated_under_forgetting_keeps_its_target():
    """The training critic's settings (lambda < 1): one sample repeated 10,000 times
    collapses its unit's samples onto a point; the ridge's absolute floor keeps C regular
    and the prediction stays at the target (it drifted to 2.6 from 0.7 before)."""
    from cpgrl.algos.critics import CriticConfig

    net = NGnet(19, 1, CriticConfig().ngnet)
    g = torch.Generator().manual_seed(0)
    xs = torch.randn(300, 19, generator=g, dtype=D64) * 0.5
    net.update_many(xs, torch.sin(xs[:, :1]))
    x0, y0 = xs[7], torch.tensor([0.7], dtype=D64)
    worst = 0.0
    for k in range(10_000):
        net.update(x0, y0)
        if k >= 1000:
            worst = max(worst, abs(float(net(x0[None])[0, 0]) - 0.7) / 0.7)
    assert worst < 0.01
    assert float(torch.linalg.cond(net.c[net.alive]).max()) < 1e9


@pytest.mark.parametrize("production", ["fixed", "neighbour"])
def test_a_produced_unit_takes_the_configured_shape(production):
    """fixed: Sigma = diag(init_width^2); neighbour: the covariance of the unit most
    responsible for the sample, as it was before the update."""
    cfg = NGnetConfig(max_units=4, init_width=0.2, produce_error=0.2, production=production)
    net = NGnet(2, 1, cfg)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(400, 2, generator=g, dtype=D64) * torch.tensor([0.05, 0.6], dtype=D64)
    net.update_many(x, torch.zeros(400, 1, dtype=D64))  # one unit, wide along x_1
    assert net.n_units == 1
    j = int(torch.nonzero(net.alive)[0])
    cov_j = torch.linalg.inv(net.prec[j]).clone()
    assert cov_j[1, 1] > 4 * 0.2**2  # it has learned its own shape
    d = net.update(torch.tensor([0.5, 0.0], dtype=D64), torch.tensor([3.0], dtype=D64))
    assert d["produced"] == 1
    i = int(torch.nonzero(net.alive & (torch.arange(4) != j))[0])
    want = cov_j if production == "neighbour" else torch.diag(torch.tensor([0.04, 0.04], dtype=D64))
    # the production, then the sample's own EM step on the new unit, which moves little
    torch.testing.assert_close(torch.linalg.inv(net.prec[i]), want, rtol=0.05, atol=1e-4)
