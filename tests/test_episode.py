"""The compiled episode path (cpgrl.envs.episode) against the step-by-step rollout it
replaces: the same trajectory tensordict to the bit, for every exploration kind, one env
and a batch, with a push, a load, a drive change and on a slope; and the generators left
where the step-by-step path leaves them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cpgrl.algos.cpg_ac import FlexorNoise, GainNoise, exploration_policy
from cpgrl.cpg import matsuoka
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, FeedbackPopulation, make_actor_module
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.perturbations import Perturbation, push
from cpgrl.envs.terrain import TerrainConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig

TAGA = ActorConfig(preset="taga")


def _same(a, b):
    assert set(map(str, a.keys(True, True))) == set(map(str, b.keys(True, True)))
    assert a.shape == b.shape
    for k in a.keys(True, True):
        assert a[k].dtype == b[k].dtype, k
        assert torch.equal(a[k], b[k]), k


def _pair(cfg: VirtualEnvConfig, batch=(), seed=3, cpg=None, per_env=None):
    """Two identical envs: compiled and step by step."""
    envs = []
    for mode in ("compiled", "stepwise"):
        env = VirtualBipedEnv(dataclasses.replace(cfg, rollout=mode), cpg, batch_size=batch,
                              seed=seed)  # fmt: skip
        if per_env is not None:
            env.set_perturbations(per_env)
        envs.append(env)
    return envs


def _both(envs, policies, steps, until="any"):
    with torch.no_grad():
        out = [e.fast_rollout(p, steps, until=until) for e, p in zip(envs, policies)]
    assert [e.last_rollout for e in envs] == ["compiled", "stepwise"]
    _same(*out)
    return out[0]


def test_torch_sums_the_eight_feedback_products_in_order():
    """The kernel's assumption about torch (module docstring): the structured feedback's
    sum over the eight sensors is the left-to-right float32 sum, at every batch shape."""
    g = torch.Generator().manual_seed(0)
    basis = torch.as_tensor(matsuoka.FEEDBACK_BASIS, dtype=torch.float32)
    for shape in [(), (1,), (2,), (28,), (56,), (167,)]:
        s = torch.randn(*shape, 8, generator=g) * torch.exp(3 * torch.randn(*shape, 8, generator=g))
        gains = torch.randn(8, generator=g)
        a = matsuoka.feedback_matrix(gains, basis).numpy()
        prod = s.numpy()[..., None, :] * a
        acc = prod[..., 0]
        for k in range(1, 8):
            acc = (acc + prod[..., k]).astype(np.float32)
        assert np.array_equal(matsuoka.structured_feedback(s, gains, basis).numpy(), acc), shape


@pytest.mark.parametrize("batch", [(), (2,), (5,)])
def test_the_actor_alone_is_the_step_by_step_rollout(batch):
    """Taga's actor (noise-free, the walk test's policy) and a weak one that falls: the
    batch runs until every sub-env is done (a fallen one frozen by partial steps)."""
    cfg = VirtualEnvConfig(backend="native", episode_s=1.5)
    for actor in (FeedbackActor(TAGA), FeedbackActor(ActorConfig(gains=[0.3] * 8))):
        envs = _pair(cfg, batch)
        td = _both(envs, [make_actor_module(actor)] * 2, 50, until="all" if batch else "any")
        assert td["next", "done"][..., -1, 0].all()


@pytest.mark.parametrize("sigma", [0.0, 0.8, 1.5])
@pytest.mark.parametrize("corr", [0.0, 0.6])
@pytest.mark.parametrize("batch", [(), (4,)])
def test_noise_on_u_is_the_step_by_step_rollout(sigma, corr, batch):
    """The paper's exploration (white and AR(1) noise, mirrored pairs in a batch): the
    same rollout, and the noise generator left where the step-by-step path leaves it
    (the kernel draws for all 40 steps asked and rewinds to the steps taken: 34 at the
    time limit, or a fall: the weak actor with sigma 1.5 falls before the time limit)."""
    cfg = VirtualEnvConfig(backend="native", episode_s=1.0)
    antithetic = bool(batch)
    noises = [FlexorNoise(sigma, 11, corr=corr, antithetic=antithetic) for _ in range(2)]
    actor = FeedbackActor(TAGA if sigma < 1 else ActorConfig(gains=[0.3] * 8))
    pols = [exploration_policy(actor, nz) for nz in noises]
    envs = _pair(cfg, batch)
    for _ in range(2):  # two episodes in a row: the second starts from the first's generator
        for nz in noises:
            nz.restart()
        td = _both(envs, pols, 40, until="all" if batch else "any")
        assert td.shape[-1] == (34 if sigma < 1 else td.shape[-1]) and td.shape[-1] <= 34
        if sigma > 1:
            assert td["next", "fall"].any(-2).all() and td.shape[-1] < 34
        assert torch.equal(noises[0].generator.get_state(), noises[1].generator.get_state())
        z0, z1 = noises[0]._z, noises[1]._z
        assert (z0 is None) == (z1 is None) and (z0 is None or torch.equal(z0, z1))


@pytest.mark.parametrize("batch", [(), (4,)])
def test_perturbed_gains_are_the_step_by_step_rollout(batch):
    """Parameter-space exploration: each rollout's held gains ``a + delta`` (mirrored in a
    batch) and its "gain_noise" output."""
    cfg = VirtualEnvConfig(backend="native", episode_s=1.0)
    noises = [GainNoise(0.6, 5, antithetic=bool(batch)) for _ in range(2)]
    actor = FeedbackActor(TAGA)
    envs = _pair(cfg, batch)
    for nz in noises:
        nz.restart()
    td = _both(envs, [exploration_policy(actor, nz) for nz in noises], 40,
               until="all" if batch else "any")  # fmt: skip
    assert td["gain_noise"].abs().sum() > 0


def test_a_population_with_a_push_a_load_a_drive_change_on_a_slope():
    """CMA-ES's population (one gain vector per sub-env) on a slope, each sub-env its
    own perturbations: a forward and a backward push, a load, a change of u0."""
    cfg = VirtualEnvConfig(backend="native", episode_s=2.0,
                           terrain=TerrainConfig(kind="slope", slope_deg=2.0))  # fmt: skip
    per_env = [[push(40.0, 0.6)], [push(-60.0, 0.5)],
               [Perturbation("load", time_s=0.3, value=10.0)],
               [Perturbation("u0", time_s=0.45, value=6.0)], []]  # fmt: skip
    gains = torch.tensor(matsuoka.TAGA_GAINS).repeat(5, 1) + 0.2 * torch.randn(
        5, 8, generator=torch.Generator().manual_seed(1)
    )
    envs = _pair(cfg, (5,), per_env=per_env)
    pol = make_actor_module(FeedbackPopulation(gains))
    td = _both(envs, [pol, pol], 70, until="all")
    plain = _both(_pair(cfg, (5,)), [pol, pol], 70, until="all")
    # each perturbation changed its own sub-env's trajectory and no other's
    moved = [
        not torch.equal(td[i]["next", "hip_pos"], plain[i]["next", "hip_pos"]) for i in range(5)
    ]
    assert moved == [True, True, True, True, False]


def test_start_states_init_noise_and_rk4():
    """Per-sub-env start states, the env's own start noise (its generator) and the RK4
    CPG: the kernel starts from the env's reset."""
    from cpgrl.envs.body import perturbed_start

    cfg = VirtualEnvConfig(backend="native", episode_s=1.0, init_noise=0.02)
    envs = _pair(cfg, (3,), cpg=CPGConfig(integrator="rk4"))
    starts = [perturbed_start([0.05, -0.05, 0.0, 0.02], [0.5] * 4), None, None]
    from cpgrl.envs.body import REFERENCE_Q0

    for e in envs:
        e.set_start_states([s if s is not None else (REFERENCE_Q0, (0.0,) * 6) for s in starts])
    _both(envs, [make_actor_module(FeedbackActor(TAGA))] * 2, 40, until="all")


def test_the_compiled_path_declines_what_it_does_not_cover():
    """A learned W_act, PyBullet, the locomotion reward or a custom policy: the
    step-by-step path runs (and says so)."""
    from tensordict.nn import TensorDictModule

    w = np.zeros((12, 12))
    w[0, 1] = 0.1
    cases = [
        (VirtualEnvConfig(backend="native", episode_s=0.3),
         make_actor_module(FeedbackActor(ActorConfig(preset="taga", w_act=w.tolist())))),
        (VirtualEnvConfig(backend="bullet", episode_s=0.3), make_actor_module(FeedbackActor(TAGA))),
        (VirtualEnvConfig(backend="native", episode_s=0.3, reward={"preset": "locomotion"}),
         make_actor_module(FeedbackActor(TAGA))),
        (VirtualEnvConfig(backend="native", episode_s=0.3, thigh_limit=1.5),
         make_actor_module(FeedbackActor(TAGA))),
        (VirtualEnvConfig(backend="native", episode_s=0.3),
         TensorDictModule(lambda s, y: torch.zeros(12), in_keys=["sensors", ("cpg", "y")],
                          out_keys=["action"])),
    ]  # fmt: skip
    for cfg, pol in cases:
        env = VirtualBipedEnv(cfg)
        with torch.no_grad():
            env.fast_rollout(pol, 5)
        assert env.last_rollout == "stepwise"


def test_a_non_finite_action_raises_as_the_env_step_does():
    """Gains that overflow float32 make a non-finite action: the same ValueError."""
    actor = FeedbackActor(ActorConfig(gains=[3e38] * 8))
    for mode in ("compiled", "stepwise"):
        env = VirtualBipedEnv(VirtualEnvConfig(backend="native", episode_s=0.3, rollout=mode))
        with pytest.raises(ValueError, match="non-finite entries"), torch.no_grad():
            env.fast_rollout(make_actor_module(actor), 5)


def test_an_unknown_rollout_mode_is_refused():
    with pytest.raises(ValueError, match="env.rollout"):
        VirtualEnvConfig(rollout="fast")
