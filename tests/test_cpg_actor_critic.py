"""The learner: the actor step's sign and size, the critic's TD error, exact resume."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from cpgrl.algos.cpg_ac import (
    AlgoConfig,
    CPGActorLoss,
    FlexorNoise,
    build,
    exploration_policy,
    train,
)
from cpgrl.algos.cpg_ac.updates import compatible_step, fisher, natural_step, score
from cpgrl.algos.critics import CriticConfig, NGnetCritic
from cpgrl.cpg import matsuoka
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.ngnet import NGnetConfig
from cpgrl.protocol import result_score

REDUCED = ["hip_z", "hip_vel", "theta", "dtheta", "contact", "action_flexor"]
REDUCED_DELTA = [*REDUCED[:-1], "action_delta_flexor"]


def one_unit_critic(slope: float) -> NGnetCritic:
    """Q(z) = slope * sum(u_flex scaled): a hand-made critic that rewards larger u."""
    critic = NGnetCritic(CriticConfig(features=REDUCED, ngnet=NGnetConfig(max_units=1)))
    net = critic.net
    net.alive[0] = True
    net.w[0, 0, -7:-1] = slope  # the six action inputs, before the bias column
    net.s1[0] = 1.0
    return critic


def fake_batch(t=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return TensorDict({
        "sensors": r(t, 8), ("cpg", "y"): r(t, 12).abs(), "hip_height": r(t, 1), "hip_vel": r(t, 2),
        "theta": r(t, 4), "dtheta": r(t, 4), "contact": (r(t, 2) > 0).float(), "action": r(t, 12),
    }, [t])  # fmt: skip


@pytest.mark.parametrize("slope", [1.0, -1.0])
def test_actor_step_follows_dq_du(slope):
    """A Q that rewards a larger u gets u pushed up (and a Q that punishes it, down)."""
    critic = one_unit_critic(slope)
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=1))
    td = fake_batch()
    before = actor(td["sensors"], td["cpg", "y"])[..., 0::2].sum().item()
    loss = CPGActorLoss(actor, critic)
    out = loss(td)
    # the gradient is -(1/T) sum_t dQ/du . du/da, with dQ/du = slope in scaled units
    (grad,) = torch.autograd.grad(out["loss_actor"], actor.gains)
    basis = actor.basis[:, 0::2, :]  # (8 gains, 6 flexors, 8 sensors)
    want = -slope / 5.0 * torch.einsum("gis,ts->g", basis, td["sensors"]) / len(td)
    torch.testing.assert_close(grad, want)
    opt = torch.optim.SGD(actor.parameters(), lr=0.1)
    opt.zero_grad()
    loss(td)["loss_actor"].backward()
    opt.step()
    after = actor(td["sensors"], td["cpg", "y"])[..., 0::2].sum().item()
    assert (after - before) * slope > 0


def test_noise_mirrors_flexor_and_extensor():
    noise = FlexorNoise(0.5, seed=0)
    out = noise(torch.zeros(4, 12))
    torch.testing.assert_close(out[:, 0::2], -out[:, 1::2])
    assert out.std() > 0.2


NATURAL = ("natural", "compatible")  # algo=cpg_nac's updates: a step in the Fisher metric


def small_run(tmp_episodes, seed=0, update="dq_du", **kw):
    """A short run; ``update``: its kind, or ``{kind: ..., its keys}``; the updates with a
    torch optimiser step by Adam at 0.05."""
    update = {"kind": update} if isinstance(update, str) else dict(update)
    if update["kind"] not in NATURAL:
        update = {"optimizer": "adam", "lr": 0.05, **update}
    kw = {"episodes_per_update": 2 if update["kind"] in NATURAL else 1, **kw}
    algo = AlgoConfig(
        update=update, episodes=tmp_episodes, eval_every=4, eval_min_gap=100, **kw,
    )  # fmt: skip
    env = VirtualEnvConfig(episode_s=1.0)
    state = build(
        env, CPGConfig(), ActorConfig(seed=seed), CriticConfig(features=REDUCED_DELTA), algo, seed
    )
    return state, algo


def strip(history):
    return [{k: v for k, v in m.items() if k != "wall_s"} for m in history]


# exploring in the gains in mirrored pairs (algo=advantage_gains's structure)
MIRRORED_GAINS = {"update": "advantage", "exploration": {"kind": "gains", "antithetic": True},
                  "rollout_batch": 2, "episodes_per_update": 2}  # fmt: skip
PAIR = {**MIRRORED_GAINS, "update": "pair"}


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"update": "natural"},
        {"update": {"kind": "compatible", "window": 9}},
        {"update": "advantage", "step_after_walk": 0.3},
        {"update": "advantage", "exploration": {"kind": "gains"}},
        MIRRORED_GAINS,
        PAIR,
    ],
)
def test_resume_reproduces_the_uninterrupted_run(kw):
    """Interrupted after 11 of 14 episodes (for algo=cpg_nac's updates mid-update: its
    Fisher sum, and the compatible regression's episodes, are saved; with mirrored pairs
    after 10, the last whole batch)."""
    from cpgrl.gait import WalkCriterion

    kind = kw.get("update", "dq_du")
    kind = kind if isinstance(kind, str) else kind["kind"]
    crit = WalkCriterion(duration_s=1.0, window_s=0.5, min_touchdowns=0)
    full, algo = small_run(14, **kw)
    whole = train(full, algo, crit)
    part, algo3 = small_run(14, **kw)
    algo3.episodes = 11 - 11 % kw.get("rollout_batch", 1)
    train(part, algo3, crit)
    saved = part.state_dict()
    assert (saved["update"].get("fisher") is not None) == (kind in NATURAL)
    assert ("optimizer" in saved["update"]) == (kind not in NATURAL)
    assert len(saved["update"].get("scores", [])) == (9 if kind == "compatible" else 0)
    resumed, algo6 = small_run(14, seed=0, **kw)
    torch.manual_seed(123)  # the checkpoint, not the process, must fix the randomness
    resumed.load_state_dict(saved)
    out = train(resumed, algo6, crit)
    assert [m["episode"] for m in out["history"]] == list(range(14))
    assert strip(out["history"]) == strip(whole["history"])
    assert out["final_gains"] == whole["final_gains"]


def test_gains_stay_in_the_box():
    state, algo = small_run(3, update={"kind": "dq_du", "lr": 100.0, "optimizer": "sgd"})
    state.actor.config.gain_box = 0.7
    out = train(state, algo)
    assert max(abs(g) for g in out["final_gains"]) <= 0.7 + 1e-6
    assert all(math.isfinite(g) for g in out["final_gains"])


@pytest.mark.slow
def test_learns_to_walk_from_small_random_gains():
    """The defaults, seed 0: measured first pass after 560 episodes (docs/learning.md)."""
    algo = AlgoConfig(episodes=3000, stop_on_walk=True, eval_every=50)
    state = build(
        VirtualEnvConfig(), CPGConfig(), ActorConfig(seed=0), CriticConfig(), algo, seed=0
    )
    out = train(state, algo)
    assert out["walked"] and out["episodes_to_walk"] <= 3000


def _noise_free_run(rollout_batch: int, episodes_per_update: int = 3, episodes: int = 6):
    algo = AlgoConfig(
        episodes=episodes, update={"kind": "dq_du", "lr": 0.05}, eval_every=10**9,
        eval_min_gap=10**12, exploration={"kind": "action", "sigma": 0.0, "min": 0.0},
        rollout_batch=rollout_batch, episodes_per_update=episodes_per_update,
    )  # fmt: skip
    env = VirtualEnvConfig(episode_s=0.6)
    # the raw action as critic input: without noise u - pi(S) would be 0 and teach nothing
    state = build(env, CPGConfig(), ActorConfig(seed=1), CriticConfig(features=REDUCED), algo, 0)
    start = [float(g) for g in state.actor.gains.detach()]
    return state, train(state, algo), start


def test_batched_rollouts_equal_sequential_episodes():
    # Without noise every episode of a batch is the same rollout, so a batch of 3 side by
    # side must teach exactly what 3 sequential episodes per update teach.
    seq_state, seq, start = _noise_free_run(rollout_batch=1)
    bat_state, bat, _ = _noise_free_run(rollout_batch=3)
    assert len(bat["history"]) == len(seq["history"]) == 6
    for a, b in zip(strip(seq["history"]), strip(bat["history"])):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == pytest.approx(b[k], rel=1e-4, abs=1e-6, nan_ok=True), k
    assert bat["final_gains"] == pytest.approx(seq["final_gains"], rel=1e-4, abs=1e-6)
    assert max(abs(a - b) for a, b in zip(seq["final_gains"], start)) > 1e-3  # it learned
    assert torch.allclose(bat_state.critic.net.w, seq_state.critic.net.w, rtol=1e-4, atol=1e-6)


def test_rollout_batch_must_divide_episodes_per_update():
    with pytest.raises(ValueError, match="rollout_batch"):
        AlgoConfig(rollout_batch=4, episodes_per_update=6)
    AlgoConfig(rollout_batch=4, episodes_per_update=8)


def test_the_episode_log_keeps_falls_and_blowups_apart():
    """A fall (the hip below fall_height) and a simulator blow-up are different endings;
    the learner's per-episode row says which."""
    algo = AlgoConfig(episodes=1, eval_every=10**6, eval_min_gap=10**6)
    falls = build(VirtualEnvConfig(episode_s=2.0), CPGConfig(), ActorConfig(preset="zero"),
                  CriticConfig(), algo, 0)  # fmt: skip
    (m,) = train(falls, algo)["history"]
    assert m["fell"] and not m["blew_up"]
    # a velocity limit of 1 cm/s is passed within the first steps of the fall: a blow-up
    blows = build(VirtualEnvConfig(episode_s=2.0, blowup_velocity=0.01), CPGConfig(),
                  ActorConfig(preset="zero"), CriticConfig(), algo, 0)  # fmt: skip
    (m,) = train(blows, algo)["history"]
    assert m["blew_up"] and not m["fell"] and m["episode_length_s"] < 0.1


def test_a_critic_of_another_kind_slots_into_the_loss():
    """The loss needs only the critic protocol: a critic whose dQ/du is a fixed vector
    (no NGnet, no feature names) gives the gradient -(1/T) sum_t g . du/da."""

    class FixedGradient:
        def __init__(self, g):
            self.g = g

        def q(self, td):
            return torch.zeros(len(td), dtype=torch.float64)

        def action_gradient(self, td, at="executed"):
            return self.g.expand(len(td), 12)

    g = torch.linspace(-1, 1, 12)
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=3))
    td = fake_batch()
    (grad,) = torch.autograd.grad(CPGActorLoss(actor, FixedGradient(g))(td)["loss_actor"],
                                  actor.gains)  # fmt: skip
    want = -torch.einsum("i,gis,ts->g", g, actor.basis, td["sensors"]) / len(td)
    torch.testing.assert_close(grad, want)


def test_result_score_orders_walkers_by_the_selection_set_then_the_distance():
    """Hand-ranked: a walker passing 0.5 of the selection set beats one passing 0.25 even
    if it walked less far; equal fractions go to the distance; any walker beats a run that
    fell, whatever it survived."""
    a, b, c = result_score(True, 0.5, 20.0), result_score(True, 0.25, 40.0), result_score(True, 0.5, 30.0)
    fell = result_score(False, 0.0, 29.0)
    assert sorted([a, b, c, fell], key=tuple, reverse=True) == [c, a, b, fell]
    assert a == [1, 0.5, 20.0]


def test_the_result_is_tracked_and_the_run_ends_when_it_settles():
    """From Taga's gains the first walk test passes: that controller is put through the
    selection set and becomes the result; three more passing tests that do not beat it
    settle it, and the run stops there. Every simulated second is on the ledger: the
    episodes, each walk test, the selection trials."""
    from cpgrl.gait import WalkCriterion
    from cpgrl.protocol import ProtocolConfig, TrialSetConfig

    algo = AlgoConfig(episodes=200, eval_every=2, eval_min_gap=10**6, result_every=1000,
                      settle_after=3, exploration={"kind": "action", "sigma": 0.05},
                      update={"kind": "dq_du", "lr": 1e-4})  # fmt: skip
    small = ProtocolConfig(selection=TrialSetConfig(1, 1, 1), push_after_s=1.0,
                           push_impulses_ns=[20.0], budgets_episodes=[1, 4, 1000],
                           budget_episode_s=0.5)  # fmt: skip
    state = build(VirtualEnvConfig(episode_s=0.5, backend="native"), CPGConfig(),
                  ActorConfig(preset="taga"), CriticConfig(), algo, seed=0, protocol=small)  # fmt: skip
    crit = WalkCriterion(duration_s=4.0, window_s=2.0, min_touchdowns=1)
    out = train(state, algo, crit, small)
    # the first episode reaches its time limit: a walk test right after it
    assert out["episodes_to_walk"] == 1
    res = out["result"]
    assert res["episode"] == 1 and res["score"][0] == 1
    sel = res["evaluation"]
    assert sel["set"] == "selection" and sel["trials"] == 1 + 2
    assert res["score"] == result_score(True, sel["fraction"], res["score"][-1])
    assert res["gains"] == state.first_walk_gains
    # then a test every 2 episodes (after episodes 2, 4, 6) holds it
    assert out["settled"]["episode"] == 6 and out["settled"]["result_episode"] == 1
    assert out["stopped_early"] and out["episodes"] == 6
    # the ledger: six 0.5 s episodes, four 4 s walk tests and the selection's trials, each
    # a whole number of 30 ms intervals (17 and 134)
    b = out["budget"]
    assert b["train_sim_s"] == pytest.approx(6 * 17 * 0.03, abs=1e-4) and b["episodes"] == 6
    assert b["eval_sim_s"] == pytest.approx(4 * 134 * 0.03 + sel["sim_s"], abs=1e-3)
    # the first mark (0.5 s) is reached by the first episode and the second (2 s) by the
    # walk test that found the first walk: each records the result before that spending,
    # none yet; the run stopped before the last, which keeps the result at what it spent
    marks = out["anytime"]
    assert [m["budget_s"] for m in marks] == [0.5, 2.0, 500.0]
    assert marks[0]["controller"] is None and marks[1]["controller"] is None
    assert marks[1]["train_s"] == pytest.approx(0.51, abs=1e-6) and marks[1]["eval_s"] == 0.0
    assert marks[2]["controller"]["gains"] == res["gains"] and marks[2]["episodes"] == 6
    # without the early stop the run goes on and still records where it settled
    algo2 = AlgoConfig(**{**algo.__dict__, "stop_when_settled": False, "episodes": 12})
    state2 = build(VirtualEnvConfig(episode_s=0.5, backend="native"), CPGConfig(),
                   ActorConfig(preset="taga"), CriticConfig(), algo2, seed=0, protocol=small)  # fmt: skip
    out2 = train(state2, algo2, crit, small)
    assert out2["episodes"] == 12 and not out2["stopped_early"]
    assert out2["settled"]["episode"] == 6


@pytest.mark.parametrize("learn_w_act", [False, True])
def test_fisher_is_the_closed_form_of_the_linear_actor(learn_w_act):
    """u_flexor_i = sum_gs basis[g, 2i, s] S_s a_g + sum_m W_act[2i, m] y_m is linear in
    psi = (a, W_act): J_t is the basis contracted with S_t (and y_t in W_act's flexor rows),
    and F = (1/T) sum_t J_t^T J_t."""
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=2, learn_w_act=learn_w_act))
    td = fake_batch(t=9, seed=3)
    s, y = td["sensors"].double(), td["cpg", "y"].double()
    basis = actor.basis.double()[:, 0::2, :]  # (8, 6, 8)
    j = torch.einsum("gis,ts->tig", basis, s)  # (T, 6, 8)
    if learn_w_act:
        jw = torch.zeros(len(td), 6, 12, 12, dtype=torch.float64)
        for i in range(6):
            jw[:, i, 2 * i, :] = y
        j = torch.cat([j, jw.reshape(len(td), 6, 144)], dim=-1)
    want = torch.einsum("tip,tiq->pq", j, j) / len(td)
    torch.testing.assert_close(fisher(actor, td), want, rtol=1e-5, atol=1e-6)


def test_the_natural_step_has_its_length_in_the_fisher_metric():
    """dpsi = c F^-1 g with sqrt(dpsi^T F dpsi) = algo.update.step (no damping)."""
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=2))
    td = fake_batch(t=40, seed=4)
    f = fisher(actor, td)
    g = torch.randn(8, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    actor.gains.grad = (-g).float()  # the loss gradient is minus the ascent direction
    before = actor.gains.detach().double().clone()
    algo = AlgoConfig(update={"kind": "natural", "step": 0.07, "fisher_damping": 0.0})
    natural_step(actor, f, algo.update.step, algo.update.fisher_damping)
    d = actor.gains.detach().double() - before
    assert float(torch.sqrt(d @ f @ d)) == pytest.approx(0.07, rel=1e-4)
    nat = torch.linalg.solve(f, g)
    assert float(torch.nn.functional.cosine_similarity(d, nat, dim=0)) > 1 - 1e-5
    # the natural step has no torch optimiser: an lr for it is refused, not ignored
    with pytest.raises(ValueError, match="algo.update.lr does not apply to algo.update=natural"):
        AlgoConfig(update={"kind": "natural", "lr": 0.05})


def explored_batch(actor, t, seed, noise_seed, sigma):
    """A fake trajectory whose action is the actor's mean plus mirrored flexor noise
    ``eps`` (returned with it)."""
    td = fake_batch(t=t, seed=seed)
    mean = actor(td["sensors"], td["cpg", "y"]).detach()
    eps = torch.randn(t, 6, generator=torch.Generator().manual_seed(noise_seed)) * sigma
    td["action_mean"] = mean
    td["action"] = mean + torch.stack([eps, -eps], -1).reshape(t, 12)
    return td, eps


def test_compatible_features_are_the_score_of_the_gaussian_exploration():
    """sum_t J_t^T eps_t / sigma^2 with J_t the basis contracted with S_t (closed form)."""
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=2))
    td, eps = explored_batch(actor, 11, seed=6, noise_seed=7, sigma=0.3)
    j = torch.einsum("gis,ts->tig", actor.basis.double()[:, 0::2, :], td["sensors"].double())
    want = torch.einsum("tig,ti->g", j, eps.double()) / 0.3**2
    torch.testing.assert_close(score(actor, td, 0.3), want, rtol=1e-5, atol=1e-5)


def test_the_compatible_regression_recovers_a_linear_return():
    """Returns exactly linear in the features: the step is along the true weights, with
    the configured length in the Fisher metric."""
    actor = FeedbackActor(ActorConfig(preset="random_small", seed=2))
    g = torch.Generator().manual_seed(8)
    w_true = torch.randn(8, dtype=torch.float64, generator=g)
    feats = torch.randn(20, 8, dtype=torch.float64, generator=g)
    scores = [(a, float(a @ w_true + 3.0)) for a in feats]
    f = fisher(actor, fake_batch(t=30, seed=9))
    before = actor.gains.detach().double().clone()
    algo = AlgoConfig(update={"kind": "compatible", "step": 0.05, "window": 9})
    compatible_step(actor, scores, f, algo.update.step)
    d = actor.gains.detach().double() - before
    assert float(torch.nn.functional.cosine_similarity(d, w_true, dim=0)) > 1 - 1e-5
    assert float(torch.sqrt(d @ f @ d)) == pytest.approx(0.05, rel=1e-4)
    with pytest.raises(ValueError, match="algo.update.window"):
        compatible_step(actor, scores[:8], f, 0.1)
    with pytest.raises(ValueError, match="algo.update.window"):  # 2 episodes, 8 gains
        small_run(4, update="compatible")


def test_correlated_noise_is_ar1_with_the_same_sigma():
    """rho = 0.9: lag-1 autocorrelation 0.9 and marginal sigma 0.5 (20000 steps of 64
    sub-envs); rho = 0 draws exactly the white noise; restart begins a new process."""
    noise = FlexorNoise(0.5, seed=3, corr=0.9)
    eps = torch.stack([noise(torch.zeros(64, 12))[:, 0::2] for _ in range(400)])  # (T, 64, 6)
    e = eps[50:].reshape(350, -1).double()
    assert float(e.std()) == pytest.approx(0.5, rel=0.03)
    lag1 = float((e[1:] * e[:-1]).mean() / (e * e).mean())
    assert lag1 == pytest.approx(0.9, abs=0.01)
    white, ref = FlexorNoise(0.5, seed=3), torch.Generator().manual_seed(3)
    torch.testing.assert_close(
        white(torch.zeros(4, 12))[:, 0::2], 0.5 * torch.randn(4, 6, generator=ref)
    )
    noise.restart()
    g = torch.Generator()
    g.set_state(noise.generator.get_state())
    torch.testing.assert_close(
        noise(torch.zeros(64, 12))[:, 0::2], 0.5 * torch.randn(64, 6, generator=g)
    )


def test_antithetic_noise_mirrors_the_first_half_of_the_batch():
    """A batch of 4: rollouts 2, 3 get exactly minus rollouts 0, 1's noise, drawn as
    sigma * randn(2, 6) from the generator (so each rollout's marginal is N(0, sigma^2));
    with corr the AR(1) state stays mirrored; a single step or an odd batch draws plain
    noise; algo.exploration.antithetic with an odd rollout_batch, or 1, is refused."""
    noise, ref = FlexorNoise(0.5, seed=5, antithetic=True), torch.Generator().manual_seed(5)
    eps = noise(torch.zeros(4, 12))[:, 0::2]
    half = 0.5 * torch.randn(2, 6, generator=ref)
    torch.testing.assert_close(eps, torch.cat([half, -half]))
    ar = FlexorNoise(0.5, seed=5, corr=0.9, antithetic=True)
    for _ in range(20):
        e = ar(torch.zeros(6, 12))[:, 0::2]
        torch.testing.assert_close(e[3:], -e[:3])
    # a single step (the bootstrap's) or an odd batch: plain draws from the same generator
    g = torch.Generator()
    g.set_state(noise.generator.get_state())
    torch.testing.assert_close(noise(torch.zeros(12))[0::2], 0.5 * torch.randn(6, generator=g))
    torch.testing.assert_close(
        noise(torch.zeros(3, 12))[:, 0::2], 0.5 * torch.randn(3, 6, generator=g)
    )
    with pytest.raises(ValueError, match="algo.rollout_batch"):
        AlgoConfig(exploration={"antithetic": True}, rollout_batch=3, episodes_per_update=3)
    with pytest.raises(ValueError, match="algo.rollout_batch"):
        AlgoConfig(exploration={"antithetic": True})
    with pytest.raises(ValueError, match="critic_warmup"):
        AlgoConfig(exploration={"antithetic": True}, rollout_batch=2, episodes_per_update=2,
                   critic_warmup=3)  # fmt: skip
    # the recipe's wiring: build() gives the batched rollout mirrored exploration
    algo = AlgoConfig(update={"kind": "advantage"}, exploration={"antithetic": True},
                      rollout_batch=2, episodes_per_update=2)  # fmt: skip
    state = build(VirtualEnvConfig(backend="native", episode_s=0.2), CPGConfig(), ActorConfig(),
                  CriticConfig(), algo, seed=0)  # fmt: skip
    td = state.env.fast_rollout(exploration_policy(state.actor, state.noise), 10, until="all")
    eps = td["action"] - td["action_mean"]  # (2, T, 12)
    assert float(eps.abs().max()) > 0
    torch.testing.assert_close(eps[1], -eps[0])


def test_the_advantage_is_the_critics_nstep_target_minus_its_value_at_the_mean():
    """A_t = sum_{k<n} gamma^k r_{t+k} + gamma^n Q(z_{t+n}) - Q(S_t, pi(S_t)), written out
    for a critic that is a known function (Q = 2 x the first scaled feature plus the sum
    of the exploration), bootstrapped past the end, and not past a terminal end."""
    from cpgrl.algos.cpg_ac import nstep_advantage

    class KnownQ:
        def q(self, td):
            delta = (td["action"] - td["action_mean"])[..., 0::2].sum(-1)
            return (2.0 * td["hip_vel"][..., 0] + delta).double()

    t, n, gamma = 6, 3, 0.9
    td = fake_batch(t=t, seed=4)
    td["action_mean"] = td["action"] - 0.1 * torch.arange(12.0)
    td["next", "reward"] = torch.arange(1.0, t + 1)[:, None]
    td["next", "terminated"] = torch.zeros(t, 1, dtype=torch.bool)
    boot = td[-1].clone()
    boot["hip_vel"] = torch.tensor([0.5, 0.0])
    q_exec = 2.0 * td["hip_vel"][:, 0] + 0.1 * torch.arange(0.0, 12.0, 2.0).sum()
    want = []
    for s in range(t):
        end = min(s + n, t)
        g = sum(gamma ** (k - s) * float(k + 1) for k in range(s, end))
        nxt = float(q_exec[s + n]) if s + n < t else 2.0 * 0.5 + 0.1 * 30.0
        want.append(g + gamma ** (end - s) * nxt - 2.0 * float(td["hip_vel"][s, 0]))
    nstep_advantage(KnownQ(), td, boot, gamma, n)
    torch.testing.assert_close(td["advantage"], torch.tensor(want), rtol=1e-5, atol=1e-5)
    td["next", "terminated"][-1] = True  # no bootstrap past a terminal step
    nstep_advantage(KnownQ(), td, boot, gamma, n)
    cut = [want[s] - (gamma ** (t - s) * (2.0 * 0.5 + 3.0) if s + n >= t else 0.0)
           for s in range(t)]  # fmt: skip
    torch.testing.assert_close(td["advantage"], torch.tensor(cut), rtol=1e-5, atol=1e-5)


def test_the_advantage_actor_ascends_the_score_weighted_by_the_advantage():
    """Gradient of CPGAdvantageLoss = -(1/T) sum_t A_t J_t^T eps_t / sigma^2 (closed form
    of the linear actor), so a positive advantage pulls the mean towards its noise."""
    from cpgrl.algos.cpg_ac import CPGAdvantageLoss

    actor = FeedbackActor(ActorConfig(preset="random_small", seed=2))
    td, eps = explored_batch(actor, 9, seed=8, noise_seed=3, sigma=0.4)
    adv = torch.linspace(-1.0, 2.0, 9)
    td["advantage"], td["value"] = adv, torch.zeros(9)
    (grad,) = torch.autograd.grad(
        CPGAdvantageLoss(actor, FlexorNoise(0.4, seed=0))(td)["loss_actor"], actor.gains
    )
    j = torch.einsum("gis,ts->tig", actor.basis[:, 0::2, :], td["sensors"])
    want = -torch.einsum("t,tig,ti->g", adv, j, eps) / 0.4**2 / 9
    torch.testing.assert_close(grad, want, rtol=1e-4, atol=1e-5)


def test_a_run_that_stopped_learns_nothing_more_when_resumed():
    """A run that stopped at its first walk (or settled), resumed with the same budget,
    runs no further episode: its history and actor stay as they were (a resume once
    trained one extra episode)."""
    state, algo = small_run(6, stop_on_walk=True)
    train(state, algo)
    state.first_walk = 2  # as if the walk test had passed at episode 2
    algo.episodes = 9  # budget left: only the stop rule holds it
    before = (state.episode, len(state.history), state.actor.gains.detach().clone())
    out = train(state, algo)
    assert (state.episode, len(state.history)) == before[:2]
    torch.testing.assert_close(state.actor.gains.detach(), before[2])
    assert out["episodes"] == before[0]
    state.first_walk, algo.stop_on_walk = None, False  # nothing stops it: it runs on
    algo.episodes = before[0] + 2
    train(state, algo)
    assert state.episode == before[0] + 2


def test_the_step_shrinks_once_the_first_walk_test_passes():
    """algo.step_after_walk and algo.exploration.after_walk: from Taga's gains the walk test
    passes after episode 1; from then on the optimiser's lr is 0.01 x 0.25 and the noise's
    sigma 0.05 x 0.5, both in the saved state (a resumed run keeps them)."""
    from cpgrl.gait import WalkCriterion
    from cpgrl.protocol import ProtocolConfig, TrialSetConfig

    algo = AlgoConfig(episodes=3, eval_every=2, eval_min_gap=10**6, result_every=1000,
                      exploration={"sigma": 0.05, "after_walk": 0.5, "min": 0.0},
                      update={"lr": 0.01}, step_after_walk=0.25,
                      stop_when_settled=False)  # fmt: skip
    env = VirtualEnvConfig(episode_s=0.5, backend="native")
    state = build(env, CPGConfig(), ActorConfig(preset="taga"), CriticConfig(), algo, seed=0)
    crit = WalkCriterion(duration_s=4.0, window_s=2.0, min_touchdowns=1)
    small = ProtocolConfig(selection=TrialSetConfig(1, 1, 1), push_after_s=1.0, push_impulses_ns=[20.0])
    out = train(state, algo, crit, small)
    assert out["episodes_to_walk"] == 1
    assert state.update.optimizer.param_groups[0]["lr"] == pytest.approx(0.0025)
    assert state.noise.sigma == pytest.approx(0.025)  # algo.exploration.after_walk, once
    fresh = build(env, CPGConfig(), ActorConfig(preset="taga"), CriticConfig(), algo, seed=0)
    fresh.load_state_dict(state.state_dict())
    assert fresh.noise.sigma == pytest.approx(0.025)
    assert fresh.update.optimizer.param_groups[0]["lr"] == pytest.approx(0.0025)


def test_training_episodes_lengthen_once_the_first_walk_test_passes():
    """algo.episode_s_after_walk: from Taga's gains the walk test passes after episode 1;
    that episode lasts env.episode_s (0.5 s = 17 steps of 30 ms), every later one 0.8 s
    (27 steps; Taga's gait does not fall), while the walk test keeps its own 4 s. A run
    stopped after two episodes and resumed from its state repeats the uninterrupted one
    (the length comes back from the state's first walk)."""
    from cpgrl.gait import WalkCriterion
    from cpgrl.protocol import ProtocolConfig, TrialSetConfig

    def run(episodes, saved=None):
        algo = AlgoConfig(episodes=episodes, eval_every=1, eval_min_gap=0, result_every=1000,
                          episode_s_after_walk=0.8, stop_when_settled=False)  # fmt: skip
        env = VirtualEnvConfig(episode_s=0.5, backend="native")
        state = build(env, CPGConfig(), ActorConfig(preset="taga"), CriticConfig(), algo, seed=0)
        if saved is not None:
            state.load_state_dict(saved)
        # (a 2 s window of the gait's transient: no stance rule)
        crit = WalkCriterion(duration_s=4.0, window_s=2.0, min_touchdowns=1, min_stance=0.0)
        small = ProtocolConfig(selection=TrialSetConfig(1, 1, 1), push_after_s=1.0,
                               push_impulses_ns=[20.0])  # fmt: skip
        out = train(state, algo, crit, small)
        return state, out

    whole_state, whole = run(4)
    assert whole["episodes_to_walk"] == 1
    lengths = [m["episode_length_s"] for m in whole["history"]]
    assert lengths == pytest.approx([17 * 0.03, 27 * 0.03, 27 * 0.03, 27 * 0.03])
    assert all(m["eval_time_s"] == pytest.approx(4.0, abs=0.031) for m in whole["history"])
    part, _ = run(2)
    _, resumed = run(4, saved=part.state_dict())
    assert strip(resumed["history"]) == strip(whole["history"])
    assert resumed["final_gains"] == whole["final_gains"]
    with pytest.raises(ValueError, match="algo.episode_s_after_walk"):
        AlgoConfig(episode_s_after_walk=-1.0)
    with pytest.raises(ValueError, match="above env.episode_s=0.5"):  # it would shorten them
        build(VirtualEnvConfig(episode_s=0.5), CPGConfig(), ActorConfig(), CriticConfig(),
              AlgoConfig(episode_s_after_walk=0.3), seed=0)  # fmt: skip


def test_the_advantage_actor_trains_and_its_bad_combinations_are_refused():
    """A short run with algo/update=advantage logs |A| and moves the gains; white noise
    only (its score is that of white noise), and cpg_nac's natural step is not combined
    with a projected W_act."""
    state, algo = small_run(3, update="advantage")
    g0 = state.actor.gains.detach().clone()
    out = train(state, algo)
    assert all(m["advantage_mean"] > 0 for m in out["history"])
    assert not torch.equal(state.actor.gains.detach(), g0)
    with pytest.raises(ValueError, match="algo.exploration.corr"):
        AlgoConfig(update={"kind": "advantage"}, exploration={"corr": 0.9})
    with pytest.raises(ValueError, match="algo.exploration.sigma"):
        AlgoConfig(update={"kind": "advantage"}, exploration={"sigma": 0.0})
    with pytest.raises(ValueError, match="w_act_entries=couplings"):
        build(VirtualEnvConfig(), CPGConfig(), ActorConfig(learn_w_act=True, w_act_entries="couplings"),
              CriticConfig(), AlgoConfig(update={"kind": "natural"}), seed=0)  # fmt: skip


def test_gain_exploration_runs_each_rollout_with_its_own_perturbed_gains():
    """algo/exploration=gains: rollout j of a batch acts, step for step, exactly as the
    noise-free actor with the gains a + delta_j (batched-equals-looped: each perturbed
    rollout re-run alone with those gains); delta_j is held for the episode, drawn as
    sigma * randn(B, 8) from the noise's generator, mirrored across the batch's halves
    with algo.exploration.antithetic; the critic's exploration input u - pi(S) is J_t delta_j; the
    bootstrap step after episode j acts with a + delta_j too."""
    from cpgrl.algos.cpg_ac import GainNoise
    from cpgrl.cpg.feedback import make_actor_module

    algo = AlgoConfig(update={"kind": "advantage"},
                      exploration={"kind": "gains", "sigma": 0.3, "antithetic": True},
                      rollout_batch=4, episodes_per_update=4)  # fmt: skip
    env_cfg = VirtualEnvConfig(backend="native", episode_s=0.3)
    state = build(env_cfg, CPGConfig(), ActorConfig(preset="taga"), CriticConfig(), algo, seed=3)
    assert isinstance(state.noise, GainNoise)
    ref = torch.Generator()
    ref.set_state(state.noise.generator.get_state())
    half = 0.3 * torch.randn(2, 8, generator=ref)
    state.noise.restart()
    td = state.env.fast_rollout(exploration_policy(state.actor, state.noise), 10, until="all")
    delta = td["gain_noise"]  # (4, T, 8)
    torch.testing.assert_close(delta[:, 0], torch.cat([half, -half]))
    assert torch.equal(delta, delta[:, :1].expand_as(delta))  # held for the whole episode
    for j in range(4):
        alone = FeedbackActor(ActorConfig(gains=(state.actor.gains + delta[j, 0]).tolist()))
        env = VirtualBipedEnv(env_cfg, CPGConfig(), seed=0)
        solo = env.fast_rollout(make_actor_module(alone), 10)
        torch.testing.assert_close(td["action"][j], solo["action"], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(
            td["next", "theta"][j], solo["next", "theta"], rtol=1e-5, atol=1e-5
        )
        basis = torch.as_tensor(matsuoka.FEEDBACK_BASIS, dtype=torch.float32)
        j_delta = matsuoka.structured_feedback(td["sensors"][j], delta[j, 0], basis)
        torch.testing.assert_close(
            td["action"][j] - td["action_mean"][j], j_delta, rtol=1e-4, atol=1e-5
        )
    # the bootstrap step after episode j acts with a + delta_j, as its rollout did, and
    # draws nothing (the run's noise sequence does not depend on the batch size)
    from cpgrl.algos.cpg_ac.loop import _bootstrap

    policy = exploration_policy(state.actor, state.noise)
    before = state.noise.generator.get_state()
    for j in range(4):
        boot = _bootstrap(state, policy, td[j])
        torch.testing.assert_close(boot["gain_noise"], delta[j, 0])
        alone = FeedbackActor(ActorConfig(gains=(state.actor.gains + delta[j, 0]).tolist()))
        torch.testing.assert_close(boot["action"], alone(boot["sensors"], boot["cpg", "y"]))
    assert torch.equal(state.noise.generator.get_state(), before)


def test_the_gain_exploration_score_is_delta_over_sigma_squared():
    """With a trajectory's "gain_noise" delta, CPGAdvantageLoss's gradient in the gains is
    -(1/T) sum_t A_t delta / sigma^2 (the score of N(a, sigma^2 I) at a + delta); the
    combinations whose score would be wrong are refused up front."""
    from cpgrl.algos.cpg_ac import CPGAdvantageLoss, GainNoise

    actor = FeedbackActor(ActorConfig(preset="random_small", seed=2))
    td = fake_batch(t=9, seed=8)
    td["action_mean"] = td["action"]
    delta = 0.4 * torch.randn(8, generator=torch.Generator().manual_seed(1))
    td["gain_noise"] = delta.expand(9, 8)
    adv = torch.linspace(-1.0, 2.0, 9)
    td["advantage"], td["value"] = adv, torch.zeros(9)
    loss = CPGAdvantageLoss(actor, GainNoise(0.4, seed=0))(td)["loss_actor"]
    (grad,) = torch.autograd.grad(loss, actor.gains)
    torch.testing.assert_close(grad, -adv.mean() * delta / 0.4**2, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="algo.exploration.corr"):
        AlgoConfig(exploration={"kind": "gains", "corr": 0.5})
    with pytest.raises(ValueError, match="algo/update=natural"):
        AlgoConfig(update={"kind": "natural"}, exploration={"kind": "gains"})
    with pytest.raises(ValueError, match="algo.exploration"):
        AlgoConfig(exploration={"kind": "weights"})
    with pytest.raises(ValueError, match="W_act"):
        build(VirtualEnvConfig(), CPGConfig(), ActorConfig(learn_w_act=True), CriticConfig(),
              AlgoConfig(update={"kind": "advantage"}, exploration={"kind": "gains"}),
              seed=0)  # fmt: skip


def test_the_pair_baseline_steps_by_the_pairs_return_difference():
    """algo/update=pair: a mirrored pair (a + delta, a - delta) gives the gains the
    gradient -mean_t (G+_t - G-_t) delta / sigma^2 / k, G_t the discounted n-step reward
    sum (an untrained critic is 0: no bootstrap), the shorter (fallen) episode's G zero
    past its end and the mean over the longer; a pair that is not mirrored, and the
    combinations without mirrored gain noise, are refused."""
    from cpgrl.algos.cpg_ac import pair_backward

    algo = AlgoConfig(update={"kind": "pair"}, nstep=4,
                      exploration={"kind": "gains", "sigma": 0.3, "antithetic": True},
                      rollout_batch=2, episodes_per_update=2)  # fmt: skip
    state = build(VirtualEnvConfig(backend="native", episode_s=0.3), CPGConfig(),
                  ActorConfig(preset="taga"), CriticConfig(), algo, seed=1)  # fmt: skip
    state.noise.restart()
    tds = state.env.fast_rollout(exploration_policy(state.actor, state.noise), 10, until="all")
    plus, minus = tds[0], tds[1][:6].clone()
    minus["next", "terminated"][-1] = True  # as if it fell at its 6th step
    delta = plus[0]["gain_noise"]

    def g(td):  # sum_{k<4} gamma^k r_{t+k}, cut at the end
        r = td["next", "reward"].double().reshape(-1).tolist()
        return [sum(algo.gamma**k * r[t + k] for k in range(4) if t + k < len(r))
                for t in range(len(r))]  # fmt: skip

    gp, gm = g(plus), g(minus) + [0.0] * 4
    d_mean = sum(a - b for a, b in zip(gp, gm)) / 10
    state.actor.gains.grad = None
    size = pair_backward([(plus, None), (minus, None)], state.actor, state.critic,
                         state.noise.sigma, algo.gamma, algo.nstep, k=2)  # fmt: skip
    want = -d_mean * delta / 0.3**2 / 2
    torch.testing.assert_close(state.actor.gains.grad, want.float(), rtol=1e-4, atol=1e-6)
    assert size == pytest.approx(sum(abs(a - b) for a, b in zip(gp, gm)) / 10 / 2, rel=1e-5)
    with pytest.raises(RuntimeError, match="-delta"):
        pair_backward([(plus, None), (plus, None)], state.actor, state.critic,
                      state.noise.sigma, algo.gamma, algo.nstep, k=2)  # fmt: skip
    for bad in ({"kind": "gains", "antithetic": False}, {"kind": "action", "antithetic": True}):
        with pytest.raises(ValueError, match="algo/update=pair"):
            AlgoConfig(**{**PAIR, "update": {"kind": "pair"}, "exploration": bad})
    # the pair baseline is its own update: the advantage update has no baseline to choose
    with pytest.raises(ValueError, match="algo.update.baseline does not apply"):
        AlgoConfig(**{**MIRRORED_GAINS, "update": {"kind": "advantage", "baseline": "pair"}})
    state2, algo2 = small_run(4, **PAIR)
    g0 = state2.actor.gains.detach().clone()
    out = train(state2, algo2)  # the whole loop: one step per pair, |A| on the pair's last
    assert [("advantage_mean" in m) for m in out["history"]] == [False, True, False, True]
    assert not torch.equal(state2.actor.gains.detach(), g0)
