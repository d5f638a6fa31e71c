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
    with pytest.raises(ValueError, match="unknown actor preset 'tagga'"):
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
