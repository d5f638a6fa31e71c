"""The critic interface and the NGnet Q-critic: features, dQ/du in action units, the
n-step target worked by hand, learning with a fixed actor."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from cpgrl.algos.cpg_ac import AlgoConfig, build, exploration_policy
from cpgrl.algos.critics import (
    Critic,
    CriticConfig,
    NGnetCritic,
    features,
    make_critic,
    nstep_target,
)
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


def test_nstep_targets_worked_by_hand():
    """r = (1, 2, 3, 4), gamma = 0.5, n = 2, Q = 10: t = 0: 1 + 0.5 * 2 + 0.25 * 10 = 4.5;
    t = 2, the window cut at the end: 3 + 0.5 * 4 + 0.25 * Q(after) = 7.5, or 5.0 when
    the episode ended terminal; t = 3: 4 + 0.5 * 10 = 9.0 (or 4.0). The default 10-step
    window of r = 1 with gamma = 0.9: (1 - 0.9^10) / 0.1 + 0.9^10 Q."""
    r = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float64)
    powers = 0.5 ** torch.arange(2, dtype=torch.float64)
    q = torch.tensor(10.0, dtype=torch.float64)
    assert [float(nstep_target(r, t, 2, 0.5, powers, q)) for t in range(4)] == [4.5, 6.0, 7.5, 9.0]
    assert float(nstep_target(r, 2, 2, 0.5, powers, None)) == 5.0
    assert float(nstep_target(r, 3, 2, 0.5, powers, None)) == 4.0
    ones = torch.ones(15, dtype=torch.float64)
    p10 = 0.9 ** torch.arange(10, dtype=torch.float64)
    got = float(nstep_target(ones, 0, 10, 0.9, p10, torch.tensor(2.0, dtype=torch.float64)))
    assert got == pytest.approx((1 - 0.9**10) / 0.1 + 0.9**10 * 2.0, rel=1e-14)


@pytest.mark.parametrize("terminated", [False, True])
def test_the_compiled_pass_equals_the_step_by_step_reference(terminated):
    """The critic's pass (one compiled call) against the same pass written out: for each
    t, the target from nstep_target with the net's prediction just before, then
    net.update; the nets end the same and report the same errors."""
    import copy

    g = torch.Generator().manual_seed(0)
    td = batch(40, reward=torch.rand(40, generator=g).tolist(), terminated=terminated)
    boot = batch(1, seed=5)
    critic = NGnetCritic(CriticConfig(features=REDUCED_DELTA))
    critic.update(batch(60, seed=3, reward=[0.5] * 60), None, gamma=0.9, nstep=10)  # some units
    ref = copy.deepcopy(critic)
    out = critic.update(td, boot, gamma=0.9, nstep=10)
    z = ref.features(td).double()
    z_last = None if terminated else ref.features(boot).double()
    r = td["next", "reward"].double().reshape(-1)
    powers = 0.9 ** torch.arange(10, dtype=torch.float64)
    errs = []
    for t in range(len(z)):
        end = min(t + 10, len(z))
        nxt = z[end] if end < len(z) else z_last
        q = None if nxt is None else ref(nxt[None])[0, 0]
        errs.append(
            ref.net.update(z[t], nstep_target(r, t, 10, 0.9, powers, q).reshape(1))["error"]
        )
    assert out["td_error"] == pytest.approx(sum(errs) / len(errs), rel=1e-9)
    for name, buf in critic.net.named_buffers():
        torch.testing.assert_close(buf, dict(ref.net.named_buffers())[name], rtol=1e-9,
                                   atol=1e-10, msg=name)  # fmt: skip


def test_critic_td_error_falls_with_a_fixed_actor():
    """Taga's gains, the actor held fixed: the critic's TD error falls as it learns
    (measured: 0.09 in the first episodes, 0.035 after 25)."""
    algo = AlgoConfig(episodes=1, exploration={"kind": "action", "sigma": 0.3}, gamma=0.9)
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
