"""The linear actor: presets, the structured feedback, W_act, and bad input."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from cpgrl.cpg import matsuoka
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, initial_gains, make_actor_module


def test_presets():
    assert initial_gains(ActorConfig(preset="taga")).tolist() == list(matsuoka.TAGA_GAINS)
    assert initial_gains(ActorConfig(preset="zero")).abs().sum() == 0
    a = initial_gains(ActorConfig(preset="random_small", seed=3, random_scale=0.5))
    b = initial_gains(ActorConfig(preset="random_small", seed=3, random_scale=0.5))
    c = initial_gains(ActorConfig(preset="random_small", seed=4, random_scale=0.5))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.abs().max() <= 0.5 and a.abs().min() > 0
    assert initial_gains(ActorConfig(gains=[1, 2, 3, 4, 5, 6, 7, 8])).tolist() == [
        1,
        2,
        3,
        4,
        5,
        6,
        7,
        8,
    ]


def test_actor_output_is_feedback_plus_w_act():
    actor = FeedbackActor(ActorConfig(preset="taga", learn_w_act=True))
    with torch.no_grad():
        actor.w_act.copy_(torch.randn(12, 12, generator=torch.Generator().manual_seed(0)))
    s, y = torch.randn(5, 8), torch.rand(5, 12)
    want = (
        torch.as_tensor(
            matsuoka.structured_feedback(s.double().numpy(), matsuoka.np.array(matsuoka.TAGA_GAINS))
        ).float()
        + y @ actor.w_act.T
    )
    torch.testing.assert_close(actor(s, y), want, rtol=1e-5, atol=1e-5)
    # du/da by autograd equals the basis contracted with S (u is linear in a)
    out = actor(s[:1], y[:1])
    (grad,) = torch.autograd.grad(out[0, 0], actor.gains)
    basis = torch.as_tensor(matsuoka.FEEDBACK_BASIS, dtype=torch.float32)
    torch.testing.assert_close(grad, basis[:, 0, :] @ s[0])


def test_module_reads_and_writes_tensordict_keys():
    module = make_actor_module(FeedbackActor(ActorConfig(preset="taga")))
    td = TensorDict({"sensors": torch.randn(3, 8), ("cpg", "y"): torch.rand(3, 12)}, [3])
    assert module(td)["action"].shape == (3, 12)


def test_w_act_is_a_buffer_unless_learned():
    assert [n for n, _ in FeedbackActor().named_parameters()] == ["gains"]
    learned = FeedbackActor(ActorConfig(learn_w_act=True))
    assert sorted(n for n, _ in learned.named_parameters()) == ["gains", "w_act"]


def test_clip_projects_onto_the_box():
    actor = FeedbackActor(ActorConfig(gains=[20, -20, 1, 2, 3, 4, 5, 6], gain_box=10))
    actor.clip_()
    assert actor.gains.tolist()[:3] == [10, -10, 1]


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="8 numbers"):
        initial_gains(ActorConfig(gains=[1.0, 2.0]))
    with pytest.raises(ValueError, match="non-finite"):
        initial_gains(ActorConfig(gains=[1, 2, 3, math.nan, 5, 6, 7, 8]))
    with pytest.raises(ValueError, match="actor.preset must be one of .*'tagga'"):
        ActorConfig(preset="tagga")
    with pytest.raises(ValueError, match=r"sensors \(\.\.\., 8\)"):
        FeedbackActor()(torch.zeros(7), torch.zeros(12))


def test_the_actor_is_bitwise_the_same_at_any_batch_size():
    """A batch of rollouts (the push runs of the evaluation) must act exactly as the same
    rollouts one by one: every row's float32 arithmetic is the same at any batch size."""
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=4, learn_w_act=True))
    with torch.no_grad():
        actor.w_act.copy_(torch.randn(12, 12) * 0.1)
    g = torch.Generator().manual_seed(0)
    s, y = torch.randn(37, 8, generator=g) * 3, torch.randn(37, 12, generator=g).abs()
    batched = actor(s, y)
    for i in range(37):
        assert torch.equal(actor(s[i], y[i]), batched[i])
        assert torch.equal(actor(s[i : i + 1], y[i : i + 1])[0], batched[i])


def test_couplings_only_keeps_each_oscillators_own_weights_and_the_bound():
    """w_act_entries=couplings: a step on every entry of W_act changes only those between
    neurons of different oscillators (neurons 2i, 2i+1 are oscillator i); w_act_bound
    keeps each change within the bound of the initial value."""
    w0 = [[0.1 * (i - j) for j in range(12)] for i in range(12)]
    actor = FeedbackActor(ActorConfig(learn_w_act=True, w_act=w0, w_act_entries="couplings",
                                      w_act_bound=0.3))  # fmt: skip
    with torch.no_grad():
        actor.w_act.add_(torch.full((12, 12), 0.5))
        actor.w_act[0, 5] -= 1.0  # a change of -0.5, beyond the bound the other way
    actor.clip_()
    w, init = actor.w_act.detach(), torch.tensor(w0)
    for i in range(12):
        for j in range(12):
            if i // 2 == j // 2:  # inside an oscillator: untouched
                assert w[i, j] == pytest.approx(float(init[i, j]), abs=1e-6)
            else:  # a coupling: moved, clipped to the bound
                want = 0.3 if (i, j) != (0, 5) else -0.3
                assert w[i, j] - init[i, j] == pytest.approx(want, abs=1e-6)
    assert "w_act_init" not in actor.state_dict()  # rebuilt from the config, not saved
    with pytest.raises(ValueError, match="actor.w_act_entries"):
        ActorConfig(w_act_entries="diagonal")


def test_w_act_gets_its_own_step_size():
    """algo.update.w_act_lr_scale: the optimiser's W_act group steps at lr x the scale (SGD:
    the change is exactly lr x scale x the gradient)."""
    from cpgrl.algos.cpg_ac import AlgoConfig, build
    from cpgrl.algos.critics import CriticConfig
    from cpgrl.cpg.network import CPGConfig
    from cpgrl.envs.virtual import VirtualEnvConfig

    algo = AlgoConfig(
        update={"kind": "dq_du", "optimizer": "sgd", "lr": 0.1, "w_act_lr_scale": 0.01}
    )
    state = build(VirtualEnvConfig(backend="native"), CPGConfig(), ActorConfig(learn_w_act=True),
                  CriticConfig(), algo, seed=0)  # fmt: skip
    a = state.actor
    g0 = a.gains.detach().clone()
    a.gains.grad = torch.ones(8)
    a.w_act.grad = torch.ones(12, 12)
    state.update.optimizer.step()
    torch.testing.assert_close(a.gains.detach(), g0 - 0.1)
    torch.testing.assert_close(a.w_act.detach(), torch.full((12, 12), -0.001))
