"""The TorchRL env: specs first, then determinism, independence, batching, rewards and
bad input (torchrl test/libs/test_mujoco.py, dm_control suite_test.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cpgrl.envs import body
from cpgrl.envs.biped_env import BipedEnvConfig, PhysicsConfig, TagaBipedEnv
from cpgrl.envs.perturbations import Perturbation, push
from cpgrl.envs.physics import PhysicsBase
from cpgrl.envs.terrain import Terrain


def make(batch=(), seed=0, **kw):
    return TagaBipedEnv(BipedEnvConfig(**kw), batch_size=batch, seed=seed)


def torque_sequence(n, batch=(), seed=0, scale=30.0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, *batch, 6, generator=g) * scale


def run(env, actions):
    """Step ``env`` through ``actions`` from a reset; stack the next-observations."""
    td = env.reset()
    outs = []
    for a in actions:
        td["action"] = a
        td = env.step(td)
        outs.append(td["next"].clone())
        td = td["next"].clone()
    return torch.stack(outs)


@pytest.mark.parametrize("batch", [(), (1,), (4,)])
def test_check_env_specs(batch):
    check_env_specs(make(batch))


def test_check_env_specs_with_transforms():
    env = TransformedEnv(make((4,)), StepCounter())
    env.append_transform(RewardSum())
    check_env_specs(env)
    td = env.rollout(30, break_when_any_done=False)
    assert td["next", "step_count"][:, -1].squeeze(-1).tolist() == [30] * 4
    np.testing.assert_allclose(
        td["next", "episode_reward"][:, -1], td["next", "reward"].sum(1), rtol=1e-5
    )


def test_collector_runs_random_policy():
    collector = Collector(make((2,)), policy=None, frames_per_batch=40, total_frames=80)
    n = 0
    for batch in collector:
        assert batch.numel() == 40
        assert torch.isfinite(batch["next", "hip_pos"]).all()
        n += batch.numel()
    collector.shutdown()
    assert n == 80


def test_same_seed_same_rollout_and_resets_differ():
    a = run(make(seed=3, init_noise=0.02), torque_sequence(20))
    b = run(make(seed=3, init_noise=0.02), torque_sequence(20))
    c = run(make(seed=4, init_noise=0.02), torque_sequence(20))
    assert (a == b).all()
    assert not torch.equal(a["theta"], c["theta"])
    env = make(seed=0, init_noise=0.02)
    assert not torch.equal(env.reset()["theta"], env.reset()["theta"])


def test_reset_noise_on_angles_then_angular_velocities():
    """``init_noise`` draws the four angles' noise, then ``init_noise_rate`` their rates',
    from the env's generator in that order (the oracle: the same generator by hand)."""
    from cpgrl.envs import body

    td = make(seed=3, init_noise=0.02, init_noise_rate=0.5).reset()
    rng = np.random.default_rng(3)
    theta = np.array(body.REFERENCE_Q0[2:]) + rng.normal(0.0, 0.02, size=4)
    dtheta = rng.normal(0.0, 0.5, size=4)
    np.testing.assert_allclose(td["theta"].numpy(), theta, rtol=0, atol=1e-6)
    np.testing.assert_allclose(td["dtheta"].numpy(), dtheta, rtol=0, atol=1e-6)
    assert not make(seed=3, init_noise=0.02).reset()["dtheta"].any()  # 0: no rate noise


def test_the_protocols_env_judges_by_its_own_fall_rule():
    """protocol_env: what a walk test or trial runs: no reset noise, the default fall
    rule (hip below 0.7 m, no thigh limit), whatever rule a method trained under."""
    from cpgrl.envs.biped_env import protocol_env

    trained = BipedEnvConfig(fall_height=0.9, thigh_limit=1.5, init_noise=0.05,
                             init_noise_rate=0.5, episode_s=5.0)  # fmt: skip
    judged = protocol_env(trained, episode_s=30.0)
    assert (judged.fall_height, judged.thigh_limit) == (0.7, float("inf"))
    assert (judged.init_noise, judged.init_noise_rate, judged.episode_s) == (0.0, 0.0, 30.0)


def test_two_envs_in_one_process_are_independent():
    acts_a, acts_b = torque_sequence(15, seed=1), torque_sequence(15, seed=2)
    alone = run(make(), acts_a)
    ea, eb = make(), make()
    ta, tb = ea.reset(), eb.reset()
    outs = []
    for a, b in zip(acts_a, acts_b):
        ta["action"], tb["action"] = a, b
        ta, tb = ea.step(ta)["next"].clone(), eb.step(tb)["next"].clone()
        outs.append(ta.clone())
    assert (torch.stack(outs) == alone).all()


def test_batched_equals_looped():
    acts = torque_sequence(20, batch=(3,))
    batched = run(make((3,)), acts)
    for i in range(3):
        looped = run(make(()), acts[:, i])
        for key in ("hip_pos", "theta", "dtheta", "grf", "reward", "terminated"):
            assert torch.equal(batched[key][:, i], looped[key]), key


def test_reward_is_sum_of_terms_and_matches_formula():
    td = run(make(), torque_sequence(40))
    torch.testing.assert_close(td["reward"], td["reward_height"] + td["reward_speed"])
    h = 0.5 * (td["hip_pos"][:, 1] - 0.8 - td["foot_height"].min(-1).values)
    s = 0.02 * td["hip_vel"][:, 0].clamp(-1, 1)
    torch.testing.assert_close(td["reward_height"][:, 0], h)
    torch.testing.assert_close(td["reward_speed"][:, 0], s)


def test_fall_terminates_and_time_limit_truncates():
    fall = make(n_substeps=5).rollout(1000)  # no torques worth the name: it falls
    last = fall["next"][-1]
    assert last["terminated"].item() and last["fall"].item() and not last["truncated"].item()
    assert last["hip_pos"][1] < 0.7 <= fall["next", "hip_pos"][-2, 1]
    short = make(n_substeps=5, episode_s=0.1)
    zero = TensorDictModule(lambda hip: torch.zeros(6), in_keys=["hip_pos"], out_keys=["action"])
    td = short.rollout(1000, policy=zero)
    assert td.shape[0] == 20
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"][-1].item()
    assert td["next", "time"][-1].item() == pytest.approx(0.1)


def test_partial_reset():
    env = make((2,))
    td = env.reset()
    for _ in range(10):
        td["action"] = torch.full((2, 6), 20.0)
        td = env.step(td)["next"]
    before = td["hip_pos"].clone()
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    torch.testing.assert_close(out["hip_pos"][0], torch.tensor([0.0, 1.09]))
    torch.testing.assert_close(out["hip_pos"][1], before[1])
    assert out["time"][:, 0].tolist() == pytest.approx([0.0, 0.05])


def test_bad_actions_raise_clear_errors():
    env = make()
    td = env.reset()
    td["action"] = torch.zeros(5)
    with pytest.raises(ValueError, match="shape"):
        env.step(td)
    td["action"] = torch.tensor([0.0, float("nan"), 0, 0, 0, 0])
    with pytest.raises(ValueError, match="non-finite"):
        env.step(td)


def test_simulator_blowup_terminates_with_flag_and_no_nan():
    # a ground damper of 1e7 N s/m is explicitly unstable at a 1 ms step
    env = TagaBipedEnv(BipedEnvConfig(physics=PhysicsConfig(bg=1e7)), seed=0)
    td = env.rollout(1000)
    last = td["next"][-1]
    assert last["nonfinite"].item() and last["terminated"].item() and not last["fall"].item()
    for key, value in td.items(True, True):
        if value.is_floating_point():
            assert torch.isfinite(value).all(), key
    again = env.reset()  # the env recovers at the next reset
    torch.testing.assert_close(again["hip_pos"], torch.tensor([0.0, 1.09]))


def _horizontal_momentum(phys) -> float:
    """Sum of m v_x over the links, from PyBullet's own link states (the oracle)."""
    p, body = phys._p, phys.body
    total = 0.0
    for link in range(p.getNumJoints(body)):
        mass = p.getDynamicsInfo(body, link)[0]
        total += mass * p.getLinkState(body, link, computeLinkVelocity=1)[6][0]
    return total


def test_push_changes_momentum_by_its_impulse():
    # In the air no other horizontal force acts, so the push's impulse is the change of
    # the body's horizontal momentum; the window [0.05, 0.15) s lies across RL steps.
    # (The generalized-coordinate integrator conserves momentum to about 1e-3 here; one
    # physics step more or less of the push would be 1e-2.)
    cfg = BipedEnvConfig(perturbations=[push(20.0, time_s=0.05, duration_s=0.1)],
                         episode_s=1.0, fall_height=-10.0)  # fmt: skip
    env = TagaBipedEnv(cfg)
    env.reset()
    phys = env.physics.clients[0]
    phys.reset(q=(0.0, 3.0, -0.1, 0.1, -0.1, 0.1))  # feet 1.9 m above the ground
    before = _horizontal_momentum(phys)
    td = TensorDict({"action": torch.zeros(6)}, [])
    change = {}
    for k in range(1, 41):  # 5 ms RL steps, to 0.2 s
        env.step(td)
        if k in (10, 30, 40):
            change[k] = _horizontal_momentum(phys) - before
    assert phys.time == pytest.approx(0.2)
    assert abs(change[10]) < 1e-9  # before the window
    assert change[30] == pytest.approx(20.0, rel=3e-3)  # the window has passed
    assert change[40] == pytest.approx(change[30], abs=0.02)  # nothing after (a step: 0.2)


class StubPhysics(PhysicsBase):
    """The physics seam with scripted values: each advance moves to the next row of
    ``states`` (hip z, hip dx, foot z right, foot z left) and reports ``valid``."""

    def __init__(self, n, states, valid):
        self.n, self.dt, self.terrain = n, 1e-3, Terrain()
        self.measurements = np.zeros((n, 22))
        self.applied = np.zeros((n, 6))
        self.time = np.zeros(n)
        self.states, self.valid, self.k = states, valid, 0

    def _show(self, row):
        hip_z, dx, fr, fl = row
        self.measurements[:, body.M["hip_z"]] = hip_z
        self.measurements[:, body.M["d_hip_x"]] = dx
        self.measurements[:, body.M["foot_z_r"]] = fr
        self.measurements[:, body.M["foot_z_l"]] = fl

    def set_blowup_limits(self, v, z):
        pass

    def reset(self, idx, q, dq):
        self.k = 0
        self._show((1.09, 0.0, 0.0035, 0.0165))
        return np.ones(len(idx), dtype=bool)

    def advance(self, torques, active, push=None):
        assert torques.shape == (5, self.n, 6)  # one interval of n_substeps steps
        self._show(self.states[self.k])
        valid = np.full(self.n, self.valid[self.k])
        self.k += 1
        self.time += len(torques) * self.dt
        return valid

    def set_hip_mass(self, idx, mass):
        pass

    def render(self, i=0, **kw):
        return np.zeros((2, 2, 3), dtype=np.uint8)

    def close(self):
        pass


def test_the_env_on_a_stub_physics_computes_reward_and_ending_by_hand():
    """Reward and termination from the seam's named accessors: r = 0.5 (h_hip - 0.8 -
    min(h_foot)) + 0.02 clip(dx, -1, 1); a fall is the hip below 0.7 m; a step the
    backend reports invalid is a blow-up with zero reward."""
    states = [(1.0, 0.5, 0.02, -0.01), (0.9, 2.0, 0.05, 0.1), (0.65, -3.0, 0.0, 0.2)]
    env = TagaBipedEnv(BipedEnvConfig(episode_s=1.0), physics=StubPhysics(1, states,
                                                                         [True] * 3))  # fmt: skip
    td = env.reset()
    td["action"] = torch.zeros(6)
    want = [0.5 * (1.0 - 0.8 + 0.01) + 0.02 * 0.5, 0.5 * (0.9 - 0.8 - 0.05) + 0.02 * 1.0,
            0.5 * (0.65 - 0.8 - 0.0) + 0.02 * -1.0]  # fmt: skip
    for k in range(3):
        out = env.step(td)["next"]
        assert float(out["reward"]) == pytest.approx(want[k], abs=1e-6)
        assert float(out["reward_height"] + out["reward_speed"]) == pytest.approx(want[k], abs=1e-6)
        assert bool(out["fall"]) == bool(out["terminated"]) == (k == 2)
        assert not bool(out["nonfinite"]) and not bool(out["truncated"])
        assert float(out["hip_height"]) == pytest.approx(states[k][0])
        td = out.clone()
        td["action"] = torch.zeros(6)
    blown = TagaBipedEnv(BipedEnvConfig(), physics=StubPhysics(1, states, [True, False, True]))
    td = blown.reset()
    td["action"] = torch.zeros(6)
    out = blown.step(td)["next"]
    td = out.clone()
    td["action"] = torch.zeros(6)
    out = blown.step(td)["next"]
    assert bool(out["nonfinite"]) and bool(out["terminated"]) and not bool(out["fall"])
    assert float(out["reward"]) == 0.0


def test_a_load_perturbation_sets_the_hip_mass_at_its_time():
    """From the first control interval at or after time_s the hip weighs value kg more
    (PyBullet's own mass of the hip link is the oracle); a reset takes it off."""
    import pybullet

    cfg = BipedEnvConfig(perturbations=[Perturbation("load", time_s=0.012, value=6.0)])
    env = TagaBipedEnv(cfg)
    c = env.physics.clients[0]
    mass = lambda: pybullet.getDynamicsInfo(c.body, 1, physicsClientId=c._p._client)[0]  # noqa: E731
    td = env.reset()
    masses = []
    for _ in range(4):  # intervals start at 0, 5, 10, 15 ms
        td["action"] = torch.zeros(6)
        td = env.step(td)["next"].clone()
        masses.append(mass())
    assert masses == [48.0, 48.0, 48.0, 54.0]
    env.reset()
    assert mass() == 48.0


def test_a_backend_missing_part_of_the_protocol_cannot_be_built():
    """PhysicsBase is an ABC: a backend without ``advance`` fails at construction, naming
    the method, not at the env's first step."""

    class Partial(PhysicsBase):
        def reset(self, idx, q, dq):
            return np.ones(len(idx), dtype=bool)

    with pytest.raises(TypeError, match="abstract method.*advance"):
        Partial()
