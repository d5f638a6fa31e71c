"""The virtual system (basic CPG + body) and Taga's gait: the spec's reference run and
its gait numbers are the oracles."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, make_actor_module
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.reference import max_deviation
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import evaluate_walk, rollout_controller, trajectory_metrics

TAGA = ActorConfig(preset="taga")


@pytest.mark.parametrize("batch", [(), (4,)])
def test_check_env_specs(batch):
    check_env_specs(VirtualBipedEnv(batch_size=batch, seed=0))


def test_collector_with_the_feedback_actor():
    env = VirtualBipedEnv(batch_size=(2,))
    policy = make_actor_module(FeedbackActor(TAGA))
    collector = Collector(env, policy=policy, frames_per_batch=20, total_frames=40)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and all(b.numel() == 20 for b in batches)
    # the policy's action is the structured feedback of the observed sensors
    b = batches[0]
    want = FeedbackActor(TAGA)(b["sensors"], b["cpg", "y"])
    torch.testing.assert_close(b["action"], want)


def test_closed_loop_tracks_reference_first_second(reference):
    """Feedback refreshed every physics step (control interval 1 ms): the exact model.
    Measured: hip x 2.2 mm, angles at most 25 mrad over 1 s."""
    env = VirtualEnvConfig(n_substeps=1)
    traj = rollout_controller(env, CPGConfig(), FeedbackActor(TAGA), 1.0)
    names = ["theta_thigh_r", "theta_thigh_l", "theta_shank_r", "theta_shank_l"]
    values = {
        "hip_x": traj["hip_pos"][:, 0],
        **{n: traj["theta"][:, i] for i, n in enumerate(names)},
    }
    dev = max_deviation(traj["time"], values, reference, 1.0)
    assert dev["hip_x"] < 4e-3, dev
    assert max(dev[n] for n in names) < 0.035, dev
    # the CPG too: the neurons' states follow the reference's (u spans 19 over this
    # second; measured: mean deviation 0.027, max 0.76 at a sharp switch)
    u_ref = np.stack(
        [np.interp(traj["time"], reference["t"], reference["u"][:, i]) for i in range(12)], -1
    )
    u_dev = np.abs(traj["cpg_u"] - u_ref)
    assert u_dev.mean() < 0.05 and u_dev.max() < 1.2


def test_taga_gait_matches_reference_numbers():
    """Spec section 6 at the default control interval (30 ms): walks 20 s, speed within
    5 % of 1.32 m/s, stride period within 5 % of 1.122 s, stride length within 10 % of
    1.48 m, hip height in [0.98, 1.07] m."""
    m = evaluate_walk(VirtualEnvConfig(), CPGConfig(), FeedbackActor(TAGA))
    assert m["walks"] and not m["fell"], m
    assert m["mean_speed_mps"] == pytest.approx(1.32, rel=0.05)
    assert m["stride_period_s"] == pytest.approx(1.122, rel=0.05)
    assert m["stride_length_m"] == pytest.approx(1.48, rel=0.10)
    assert 0.98 <= m["hip_height_min_m"] and m["hip_height_max_m"] <= 1.07
    assert 0.5 < m["duty_factor"] < 0.62


@pytest.mark.parametrize("u0,speed", [(5.0, 1.24), (6.0, 1.38)])
def test_tonic_drive_sets_speed(u0, speed):
    m = evaluate_walk(VirtualEnvConfig(), CPGConfig(u0=u0), FeedbackActor(TAGA))
    assert m["walks"], m
    assert m["mean_speed_mps"] == pytest.approx(speed, rel=0.05)


def test_zero_gains_fall_within_a_second():
    traj = rollout_controller(
        VirtualEnvConfig(), CPGConfig(), FeedbackActor(ActorConfig(preset="zero")), 5.0
    )
    m = trajectory_metrics(traj)
    assert m["fell"] and m["time_survived_s"] < 1.0


def test_batched_equals_looped():
    g = torch.Generator().manual_seed(0)
    acts = torch.randn(15, 3, 12, generator=g) * 3
    env = VirtualBipedEnv(batch_size=(3,))
    td = env.reset()
    batched = []
    for a in acts:
        td["action"] = a
        td = env.step(td)["next"]
        batched.append(td["cpg", "u"].clone())
    for i in range(3):
        single = VirtualBipedEnv()
        tdi = single.reset()
        for k, a in enumerate(acts[:, i]):
            tdi["action"] = a
            tdi = single.step(tdi)["next"]
            assert torch.equal(tdi["cpg", "u"], batched[k][i])


def test_cpg_state_resets_and_torques_follow_outputs():
    env = VirtualBipedEnv()
    td = env.reset()
    assert td["cpg", "u"].abs().sum() == 0 and td["cpg", "v"].abs().sum() == 0
    td["action"] = torch.zeros(12)
    td = env.step(td)["next"]
    y = td["cpg", "y"].double()
    assert torch.equal(y, td["cpg", "u"].clamp(min=0).double())
    assert td["cpg", "u"].abs().sum() > 0
    assert env.reset()["cpg", "u"].abs().sum() == 0


def test_bad_action_shape():
    env = VirtualBipedEnv()
    td = env.reset()
    td["action"] = torch.zeros(6)
    with pytest.raises(ValueError, match=r"\(12,\)"):
        env.step(td)


def test_partial_steps_freeze_finished_sub_envs():
    # torchrl's rollout(break_when_all_done=True) passes "_step": a finished sub-env is
    # not simulated, and its row until the end repeats its last transition.
    from cpgrl.cpg.matsuoka import TAGA_GAINS

    # env 0 walks, env 1 (zero gains) falls at 0.27 s
    env = VirtualBipedEnv(VirtualEnvConfig(episode_s=1.0), batch_size=(2,))
    actors = [FeedbackActor(ActorConfig(gains=list(g))) for g in (TAGA_GAINS, [0.0] * 8)]

    def policy(td):
        td["action"] = torch.stack([a(td["sensors"][i], td["cpg", "y"][i]) for i, a in
                                    enumerate(actors)])  # fmt: skip
        return td

    with torch.no_grad():
        tds = env.rollout(100, policy=policy, break_when_any_done=False,
                          break_when_all_done=True)  # fmt: skip
    done = tds["next", "done"][..., 0]
    end_fall = int(torch.nonzero(done[1])[0]) + 1
    assert bool(tds["next", "fall"][1, end_fall - 1]) and end_fall < tds.shape[1]
    assert tds.shape[1] == 34  # env 0 runs to its 1 s limit (34 steps of 30 ms)
    assert not bool(done[0, :-1].any()) and bool(tds["next", "truncated"][0, -1])
    # the fallen body was frozen: its physics clock stopped at the fall
    assert env.physics.time[1] == pytest.approx(end_fall * 0.03)
    assert env.physics.time[0] == pytest.approx(34 * 0.03)
    # and its part of the batch equals the same controller alone
    single = VirtualBipedEnv(VirtualEnvConfig(episode_s=1.0))
    alone = single.rollout(100, policy=make_actor_module(actors[1]))
    assert len(alone) == end_fall
    assert torch.equal(alone["next", "hip_pos"], tds["next", "hip_pos"][1, :end_fall])


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_env_cpg_equals_the_torch_module(integrator):
    # The env integrates the CPG with the compiled interval kernel; the differentiable
    # torch module (float64) must give the same states under the same held actions, and
    # the hip and knee torques applied must be y @ TORQUE_MATRIX (the ankles are gated
    # by the contact of the state before the step, not observed).
    from cpgrl.cpg.network import MatsuokaCPG
    from cpgrl.envs.reference import TORQUE_MATRIX

    cfg = CPGConfig(integrator=integrator)
    env = VirtualBipedEnv(VirtualEnvConfig(episode_s=100.0), cfg)
    cpg = MatsuokaCPG(cfg, dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    td = env.reset()
    u, v = cpg.initial_state(dtype=torch.float64)
    for _ in range(6):
        action = torch.randn(12, generator=g, dtype=torch.float64) * 2
        td["action"] = action.float()
        td = env.step(td)["next"]
        held = action.float().double()  # the env sees the float32 action
        us, vs = cpg.rollout(u, v, held, 1e-3, env.config.n_substeps)
        # torques of the last physics step come from the state before it
        y_last = us[-2].clamp(min=0) if len(us) > 1 else u.clamp(min=0)
        u, v = us[-1], vs[-1]
        torch.testing.assert_close(torch.as_tensor(env._u[0]), u, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(torch.as_tensor(env._v[0]), v, rtol=1e-12, atol=1e-12)
        tau = y_last @ torch.as_tensor(TORQUE_MATRIX)
        torch.testing.assert_close(td["torques"][:4].double(), tau[:4], rtol=1e-5, atol=1e-4)


def _all_finite(td) -> bool:
    return all(torch.isfinite(v).all() for v in td.values(True, True) if v.is_floating_point())


def test_a_cpg_blowup_ends_the_episode_flagged_with_finite_outputs():
    """The CPG's state is inside the blow-up check: time constants far below the physics
    step make Euler diverge in one interval; the step reports nonfinite=True, done=True,
    and every output (the CPG state and the torques included) is the last finite one.
    The config itself is refused up front (CPGConfig.check_step); here the constants are
    changed under a built env to reach the run-time check."""
    env = VirtualBipedEnv(batch_size=(2,))
    unstable = CPGConfig()
    unstable.tau_distal = 1e-5
    env._cpg_params = unstable.arrays()[:4]  # (w, tau, tau_adapt, beta)
    td = env.reset()
    td["action"] = torch.zeros(2, 12)
    out = env.step(td)["next"]
    assert out["nonfinite"].all() and out["terminated"].all() and out["done"].all()
    assert not out["fall"].any()
    assert _all_finite(out)
    torch.testing.assert_close(out["cpg", "u"], torch.zeros(2, 12))  # the state before it
    assert float(out["reward"].abs().sum()) == 0.0
    with pytest.raises(ValueError, match="cpg: euler at the physics step 0.001 s is unstable"):
        VirtualBipedEnv(cpg=unstable)


def test_an_absurd_drive_is_a_blowup_not_a_nan():
    env = VirtualBipedEnv(VirtualEnvConfig(action_limit=1e30))
    td = env.reset()
    td["action"] = torch.full((12,), 1e30)
    out = env.step(td)["next"]
    assert out["nonfinite"].item() and out["done"].item() and _all_finite(out)


def test_reset_never_returns_an_invalid_state_silently(monkeypatch):
    env = VirtualBipedEnv()
    bad = (np.array([0.0, 1.09, np.nan, 0.0, 0.0, 0.0]), np.zeros(6))
    monkeypatch.setattr(env, "_initial_state", lambda i: bad)
    with pytest.raises(RuntimeError, match="start state is invalid"):
        env.reset()


@pytest.mark.parametrize("field,value,key", [
    ("init_noise", float("inf"), "env.init_noise"), ("init_noise", float("nan"), "env.init_noise"),
    ("init_noise", -0.1, "env.init_noise"), ("blowup_velocity", 0.0, "env.blowup_velocity"),
    ("blowup_velocity", float("nan"), "env.blowup_velocity"),
    ("blowup_height", 1.0, "env.blowup_height"),
    ("perturbations", [{"kind": "push", "duration_s": 0.0}], "env.perturbations[].duration_s"),
    ("perturbations", [{"kind": "kick"}], "env.perturbations[].kind"),
    ("n_substeps", 30.0, "env.n_substeps"), ("fall_height", 1.2, "env.fall_height"),
])  # fmt: skip
def test_invalid_env_configs_are_refused_naming_the_key(field, value, key):
    with pytest.raises(ValueError, match=re.escape(key)):
        VirtualEnvConfig(**{field: value})


def _taga_rollout(cfg: VirtualEnvConfig, cpg: CPGConfig, steps: int):
    env = VirtualBipedEnv(cfg, cpg)
    with torch.no_grad():
        return env.rollout(steps, policy=make_actor_module(FeedbackActor(TAGA)))


def test_a_change_of_u0_acts_from_its_time():
    """A u0 perturbation at t = 0 is the CPG built with that u0, to the bit; one at
    0.3 s leaves the first 10 intervals (30 ms each) as they were and changes the rest."""
    from cpgrl.envs.perturbations import Perturbation

    change = lambda t: VirtualEnvConfig(perturbations=[Perturbation("u0", time_s=t, value=6.0)])  # noqa: E731
    from_start = _taga_rollout(change(0.0), CPGConfig(), 20)
    built = _taga_rollout(VirtualEnvConfig(), CPGConfig(u0=6.0), 20)
    assert torch.equal(from_start["next", "cpg", "u"], built["next", "cpg", "u"])
    later = _taga_rollout(change(0.3), CPGConfig(), 20)
    plain = _taga_rollout(VirtualEnvConfig(), CPGConfig(), 20)
    assert torch.equal(later["next", "hip_pos"][:10], plain["next", "hip_pos"][:10])
    assert not torch.equal(later["next", "cpg", "u"][10:], plain["next", "cpg", "u"][10:])


def test_the_env_sensors_are_tagas_sensor_vector():
    """The "sensors" output is matsuoka.sensors of the env's own theta, dtheta, contact."""
    from cpgrl.cpg import matsuoka

    td = _taga_rollout(VirtualEnvConfig(), CPGConfig(), 40)["next"]
    want = matsuoka.sensors(td["theta"], td["dtheta"], td["contact"])
    torch.testing.assert_close(td["sensors"], want)
    assert td["contact"].sum() > 0  # stance happened, so the gated entries were exercised


def _same(a, b):
    assert set(map(str, a.keys(True, True))) == set(map(str, b.keys(True, True)))
    assert a.shape == b.shape
    for k in a.keys(True, True):
        assert torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("backend", ["bullet", "native"])
def test_fast_rollout_is_torchrls_rollout(backend):
    """The learner's fast rollout equals env.rollout to the bit: one env with the noisy
    exploration policy until it falls or ends, and a batch of two (one falls at 0.27 s)
    run until both are done, the fallen one frozen by partial steps."""
    from cpgrl.algos.cpg_ac import FlexorNoise, exploration_policy
    from cpgrl.cpg.matsuoka import TAGA_GAINS

    cfg = VirtualEnvConfig(episode_s=1.0, backend=backend)
    for seed in (0, 1):
        pols = [exploration_policy(FeedbackActor(TAGA), FlexorNoise(0.8, seed)) for _ in range(2)]
        a, b = VirtualBipedEnv(cfg, seed=3), VirtualBipedEnv(cfg, seed=3)
        with torch.no_grad():
            _same(a.fast_rollout(pols[0], 100), b.rollout(100, policy=pols[1]))
    actor = FeedbackActor(ActorConfig(gains=[0.3] * 8))
    a, b = (VirtualBipedEnv(cfg, batch_size=(2,)) for _ in range(2))
    pols = [exploration_policy(actor, FlexorNoise(1.5, 7)) for _ in range(2)]
    with torch.no_grad():
        fast = a.fast_rollout(pols[0], 100, until="all")
        slow = b.rollout(100, policy=pols[1], break_when_any_done=False, break_when_all_done=True)
    _same(fast, slow)
    assert fast["next", "done"][:, -1].all() and not fast["next", "done"][:, 0].any()
    del TAGA_GAINS
