"""Reward terms against values worked by hand, on numpy arrays and torch tensors alike."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpgrl.envs import rewards
from cpgrl.envs.rewards import RewardConfig


@pytest.mark.parametrize("lib", [np, torch])
def test_paper_terms_by_hand(lib):
    hip = lib.asarray([1.0, 0.9]) if lib is np else torch.tensor([1.0, 0.9])
    feet = (np.array if lib is np else torch.tensor)([[0.02, -0.01], [0.05, 0.1]])
    dx = (np.array if lib is np else torch.tensor)([0.5, 2.0])
    t = rewards.terms(RewardConfig(), hip, feet, dx, None, None, None)
    assert list(t) == ["reward_height", "reward_speed"]
    np.testing.assert_allclose(np.asarray(t["reward_height"]), [0.5 * 0.21, 0.5 * 0.05], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(t["reward_speed"]), [0.02 * 0.5, 0.02 * 1.0], rtol=1e-6)


def test_locomotion_terms_by_hand():
    """Walker2d's form: forward speed, 1 per healthy step, -1e-3 |a / a_max|^2."""
    cfg = RewardConfig(preset="locomotion")
    a = np.array([[200.0, 0, 0, 0, 0, 0], [0, 0, 75.0, 0, 0, 600.0]])
    lim = np.array([400.0, 400.0, 150.0, 150.0, 600.0, 600.0])
    t = rewards.terms(cfg, np.ones(2), np.zeros((2, 2)), np.array([1.3, -0.2]), a, lim,
                      np.array([True, False]))  # fmt: skip
    assert list(t) == list(cfg.terms)
    np.testing.assert_allclose(t["reward_forward"], [1.3, -0.2])
    np.testing.assert_allclose(t["reward_alive"], [1.0, 0.0])
    np.testing.assert_allclose(t["reward_ctrl"], [-1e-3 * 0.25, -1e-3 * (0.25 + 1.0)])


def test_walker_terms_by_hand():
    """The locomotion form with the forward speed clipped to +-forward_cap: a 5.75 m/s
    hop is paid 1.5, a walk at 1.3 its speed, a fall backwards at -4 m/s -1.5."""
    cfg = RewardConfig(preset="walker")
    lim = np.array([400.0, 400.0, 150.0, 150.0, 600.0, 600.0])
    t = rewards.terms(cfg, np.ones(3), np.zeros((3, 2)), np.array([5.75, 1.3, -4.0]),
                      np.zeros((3, 6)), lim, np.array([True, True, False]))  # fmt: skip
    assert list(t) == ["reward_forward", "reward_alive", "reward_ctrl"]
    np.testing.assert_allclose(t["reward_forward"], [1.5, 1.3, -1.5])
    np.testing.assert_allclose(t["reward_alive"], [1.0, 1.0, 0.0])
    t = rewards.terms(RewardConfig(preset="walker", forward_cap=float("inf")), np.ones(1),
                      np.zeros((1, 2)), np.array([5.75]), np.zeros((1, 6)), lim, np.ones(1, bool))  # fmt: skip
    np.testing.assert_allclose(t["reward_forward"], [5.75])
    with pytest.raises(ValueError, match="env.reward.forward_cap"):
        RewardConfig(preset="walker", forward_cap=0.0)
    with pytest.raises(ValueError, match="applies to the walker preset only"):
        RewardConfig(preset="locomotion", forward_cap=3.0)  # it would clip nothing there


def test_unknown_preset_is_refused():
    with pytest.raises(ValueError, match="env.reward.preset"):
        RewardConfig(preset="dense")
