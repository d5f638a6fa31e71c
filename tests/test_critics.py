"""The critic interface and the NGnet Q-critic: features, dQ/du in action units, the
n-step target worked by hand, learning with a fixed actor."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from cpgrl.algos.cpg_actor_critic import AlgoConfig, build, exploration_policy
from cpgrl.algos.critics import Critic, CriticConfig, NGnetCritic, features, make_critic
from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.ngnet import NGnetConfig

REDUCED = ["hip_z", "hip_vel", "theta", "dtheta", "contact", "action_flexor"]
REDUCED_DELTA = [*REDUCED[:-1], "action_delta_flexor"]


def batch(t=7, seed=0, reward=None, terminated=False):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    td = TensorDict({
        "hip_height": r(t, 1), "hip_vel": r(t, 2), "theta": r(t, 4), "dtheta": r(t, 4),
        "contact": (r(t, 2) > 0).float(), "action": r(t, 12), "action_mean": r(t, 12),
    }, [t])  # fmt: skip
    rew = torch.zeros(t) if reward is None else torch.as_tensor(reward, dtype=torch.float32)
    term = torch.zeros(t, 1, dtype=torch.bool)
    term[-1] = terminated
    td["next"] = TensorDict({"reward": rew[:, None], "terminated": term}, [t])
    return td


def linear_critic(slopes, bias: float = 0.0, names=REDUCED) -> NGnetCritic:
    """One unit at the origin: Q(z) = sum(slopes * action block) + bias."""
    critic = NGnetCritic(CriticConfig(features=names, ngnet=NGnetConfig(max_units=1)))
    net = critic.net
    net.alive[0] = True
    net.w[0, 0, -7:-1] = torch.as_tensor(slopes, dtype=torch.float64)
    net.w[0, 0, -1] = bias
    net.s1[0] = 1.0
    return critic


def test_features_scale_and_order():
    td = batch(3)
    z = features(td, REDUCED)
    assert z.shape == (3, 19)
    torch.testing.assert_close(z[:, 0], (td["hip_height"][:, 0] - 1.0) / 0.05)
    torch.testing.assert_close(z[:, -6:], td["action"][:, 0::2] / 5.0)
    zd = features(td, REDUCED_DELTA)
    torch.testing.assert_close(zd[:, -6:], (td["action"] - td["action_mean"])[:, 0::2])


def test_the_ngnet_critic_is_a_critic():
    assert isinstance(make_critic(CriticConfig()), Critic)


def test_action_gradient_is_in_the_envs_action_units():
    """Q = sum(s_k u_flex,k / 5): dQ/du = s / 5 on the flexor entries, 0 on the extensors."""
    slopes = [1.0, -2.0, 0.5, 0.0, 3.0, -1.0]
    critic = linear_critic(slopes)
    g = critic.action_gradient(batch(4))
    assert g.shape == (4, 12)
    torch.testing.assert_close(g[:, 0::2], torch.tensor(slopes).expand(4, 6) / 5.0)
    assert torch.equal(g[:, 1::2], torch.zeros(4, 6))
    with pytest.raises(ValueError, match="u - pi"):
        critic.action_gradient(batch(4), at="policy")
    # with u - pi(S) as the action block, the policy's point is a zero block (one unit:
    # the same slope everywhere); its scale is 1
    delta = linear_critic(slopes, names=REDUCED_DELTA)
    torch.testing.assert_close(delta.action_gradient(batch(4), at="policy")[:, 0::2],
                               torch.tensor(slopes).expand(4, 6))  # fmt: skip


def record_targets(critic, monkeypatch):
    seen = []

    def update(x, y):  # the EM step replaced by a recorder: Q stays what it was
        seen.append(float(y[0]))
        return {"error": 0.0, "produced": 0, "deleted": 0}

    monkeypatch.setattr(critic.net, "update", update)
    return seen


@pytest.mark.parametrize("terminated", [False, True])
def test_two_step_targets_worked_by_hand(monkeypatch, terminated):
    """r = (1, 2, 3, 4), gamma = 0.5, n = 2, Q = 10 everywhere: t = 0: 1 + 0.5 * 2 + 0.25 * 10
    = 4.5; t = 1: 6.0; t = 2: 3 + 0.5 * 4 + 0.25 Q(bootstrap) = 7.5 (or 5.0 when the
    episode ended terminal); t = 3: 4 + 0.5 * 10 = 9.0 (or 4.0)."""
    critic = linear_critic([0.0] * 6, bias=10.0)
    seen = record_targets(critic, monkeypatch)
    td = batch(4, reward=[1.0, 2.0, 3.0, 4.0], terminated=terminated)
    critic.update(td, batch(1), gamma=0.5, nstep=2)
    want = [4.5, 6.0, 5.0, 4.0] if terminated else [4.5, 6.0, 7.5, 9.0]
    assert seen == pytest.approx(want, abs=1e-12)


def test_the_default_ten_step_target_worked_by_hand(monkeypatch):
    """r = 1 for 15 steps, gamma = 0.9, n = 10, Q = 2, not terminal: a full window gives
    (1 - 0.9^10) / 0.1 + 0.9^10 * 2; the window shrinks to the k steps left at the end,
    bootstrapped from Q of the step after the episode: (1 - 0.9^k) / 0.1 + 0.9^k * 2."""
    critic = linear_critic([0.0] * 6, bias=2.0)
    seen = record_targets(critic, monkeypatch)
    critic.update(batch(15, reward=[1.0] * 15), batch(1), gamma=0.9, nstep=10)
    k = [min(10, 15 - t) for t in range(15)]
    want = [(1 - 0.9**n) / 0.1 + 0.9**n * 2.0 for n in k]
    assert seen == pytest.approx(want, rel=1e-12)


def test_critic_td_error_falls_with_a_fixed_actor():
    """Taga's gains, the actor held fixed: the critic's TD error falls as it learns
    (measured: 0.09 in the first episodes, 0.035 after 25)."""
    algo = AlgoConfig(episodes=1, noise_sigma=0.3, gamma=0.9)
    state = build(VirtualEnvConfig(episode_s=2.0), CPGConfig(), ActorConfig(preset="taga"),
                  CriticConfig(features=REDUCED_DELTA), algo, seed=0)  # fmt: skip
    policy = exploration_policy(state.actor, state.noise)
    errs = []
    for _ in range(25):
        with torch.no_grad():
            td = state.env.rollout(1000, policy=policy)
        errs.append(state.critic.update(td, None, algo.gamma)["td_error"])
    first, last = sum(errs[:3]) / 3, sum(errs[-3:]) / 3
    assert last < 0.6 * first, errs
    assert all(math.isfinite(e) for e in errs)


def test_value_module_view_matches_the_critic():
    critic = linear_critic([1.0] * 6)
    td = batch(4)
    out = critic.value_module()(td.clone())
    want = critic(features(td, REDUCED).double()).float()
    torch.testing.assert_close(out["state_action_value"], want)
    torch.testing.assert_close(critic.q(td), want[:, 0].double())
