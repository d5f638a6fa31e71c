"""The same-objective check (cpgrl.objective): discounts and values against closed forms,
the behaviours' rewards against the env's own, the posture fall rule against the
trajectory's own angles, and the walker preset ranking Taga's walk first."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cpgrl.envs.biped_env import BipedEnvConfig, fallen
from cpgrl.envs.rewards import RewardConfig
from cpgrl.objective import (
    discounted_value,
    gamma_for_horizon,
    same_objective,
    step_rewards,
    trajectory,
    walk_ranks_first,
)

BODY = BipedEnvConfig(backend="native", n_substeps=5)


def test_the_discount_of_a_horizon_and_a_value_by_hand():
    assert gamma_for_horizon(0.5, 0.005) == pytest.approx(0.99)
    assert gamma_for_horizon(2.0, 0.005) == pytest.approx(0.9975)
    with pytest.raises(ValueError, match="horizon"):
        gamma_for_horizon(0.005, 0.005)
    assert discounted_value(np.array([1.0, 2.0, 3.0]), 0.5) == pytest.approx(1 + 1 + 0.75)


@pytest.mark.parametrize("behaviour", ["stand", "dive"])
@pytest.mark.parametrize("preset", ["paper", "locomotion", "walker"])
def test_a_torque_behaviours_rewards_are_the_envs_own(behaviour, preset):
    """On the torque env the action is the torque: the check's rewards equal what the
    env paid, step for step, the fall's step included."""
    cfg = dataclasses.replace(BODY, reward=RewardConfig(preset=preset))
    traj = trajectory(behaviour, cfg, 1.0)
    np.testing.assert_allclose(step_rewards(traj, cfg), traj["reward"][1:, 0], rtol=1e-5,
                               atol=1e-6)  # fmt: skip
    assert bool(traj["fell"][0]) == (behaviour == "dive")  # the stand holds, the dive falls


def test_the_walks_rewards_are_the_virtual_systems_own_under_the_paper_reward():
    """The paper's reward has no action term, so the virtual system pays exactly what
    the check computes for Taga's walk."""
    traj = trajectory("walk", BODY, 2.0)
    np.testing.assert_allclose(step_rewards(traj, BODY), traj["reward"][1:, 0], rtol=1e-5,
                               atol=1e-6)  # fmt: skip
    assert not traj["fell"][0] and traj["time"][-1] == pytest.approx(2.0)


def test_the_thigh_limit_ends_the_episode_where_a_thigh_first_passes_it():
    cfg = dataclasses.replace(BODY, thigh_limit=0.5)
    traj = trajectory("dive", cfg, 2.0)
    thigh = np.abs(traj["theta"][:, :2]).max(1)
    assert traj["fell"][0] and thigh[-1] > 0.5 and (thigh[:-1] <= 0.5).all()
    assert traj["hip_height"][-1, 0] > BODY.fall_height  # the hip alone would not end it
    assert fallen(np.array([1.0, 1.0]), np.array([[0.4, -0.6, 0, 0], [0.4, 0.2, 2.0, 0]]), 0.7,
                  0.5).tolist() == [True, False]  # a shank does not count  # fmt: skip
    for bad in (0.0, 0.2):  # the start's thighs are 0.16 and 0.22 rad from vertical
        with pytest.raises(ValueError, match="env.thigh_limit"):
            BipedEnvConfig(thigh_limit=bad)


def test_the_walker_reward_with_the_posture_rule_ranks_the_walk_first():
    """Measured (benchmarks/same_objective.py, docs/ppo.md): at a 2 s horizon and at
    0.5 s the walk is worth more than the stand and the dive."""
    cfg = dataclasses.replace(BODY, reward=RewardConfig(preset="walker"), fall_height=0.9,
                              thigh_limit=math.pi / 2)  # fmt: skip
    rows = same_objective(cfg, (0.5, 2.0), duration_s=10.0)
    by = {r["behaviour"]: r for r in rows}
    assert walk_ranks_first(rows, 2.0) and walk_ranks_first(rows, 0.5)
    assert not by["walk"]["fell"] and not by["stand"]["fell"] and by["dive"]["fell"]
    assert by["walk"]["mean_speed_mps"] > 1.0 and abs(by["stand"]["mean_speed_mps"]) < 0.05
    assert [r["rank_2s"] for r in rows] == [1, 2, 3]
