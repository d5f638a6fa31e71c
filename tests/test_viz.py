"""Figures and videos: the GIF plays at the requested speed."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from cpgrl.viz.gait import save_video


@pytest.mark.parametrize("fps", [10.0, 20.0, 25.0])
def test_gif_frame_delays_are_one_over_fps(tmp_path, fps):
    frames = np.zeros((4, 8, 8, 3), dtype=np.uint8)
    frames[:, :, :, 0] = np.arange(4)[:, None, None] * 60  # distinct frames are all kept
    path = save_video(frames, tmp_path / "v.gif", fps)
    with Image.open(path) as im:
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
    assert len(delays) == 4
    assert delays == [pytest.approx(1000.0 / fps, abs=5.0)] * 4  # GIF's 10 ms resolution


def test_a_long_walk_wraps_into_rows_of_readable_width(tmp_path):
    """A 26 m walk on an 8 m row: four rows, an image about 1100 px wide (one strip was
    over 3000 px), the legs in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    from cpgrl.viz import gait

    t = np.arange(0, 20.0, 0.03)
    x = 1.3 * t
    traj = {"time": t, "hip_pos": np.stack([x, np.full_like(x, 1.0)], -1),
            "theta": np.zeros((len(t), 4))}  # fmt: skip
    calls = []
    real = gait.plt.subplots

    def spy(*a, **k):
        fig, axes = real(*a, **k)
        calls.append(axes)
        return fig, axes

    gait.plt.subplots = spy
    try:
        path = gait.stick_figure(traj, tmp_path / "g.png", title="x" * 300)
    finally:
        gait.plt.subplots = real
    (axes,) = calls
    assert axes.shape == (4, 1)  # (26 m + 0.6 m of margin) / 8 m
    labels = [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
    assert labels == ["right leg", "left leg", "hip path", "ground"]
    with Image.open(path) as im:
        assert 900 < im.size[0] < 1400


def test_a_torque_policys_time_series_shows_its_window_of_actions(tmp_path, monkeypatch):
    """A 20 s torque-policy run at 5 ms (4001 times, 4000 actions) drawn over its first
    5 s: each torque line is the 1000 actions of the window, at t = 5 ms .. 5 s (a
    policy that stood for 20 s made the drawing fail: 1000 times against 4000 actions)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.axes import Axes

    from cpgrl.viz import gait

    t = np.round(np.arange(4001) * 0.005, 6)
    a = np.random.default_rng(0).normal(0, 50, size=(4000, 6))
    traj = {"time": t, "hip_pos": np.stack([0.1 * t, np.full_like(t, 1.0)], -1),
            "theta": np.zeros((len(t), 4)), "contact": np.ones((len(t), 2)), "action": a}  # fmt: skip
    lines = []
    real = Axes.plot
    monkeypatch.setattr(
        Axes, "plot", lambda ax, *args, **kw: lines.append(args) or real(ax, *args, **kw)
    )
    gait.time_series(traj, tmp_path / "ts.png", until_s=5.0)
    torques = lines[-6:]  # the last panel: one line per joint
    scale = np.abs(a[:1000]).max(0)
    for k, (x, y) in enumerate(torques):
        np.testing.assert_allclose(x, t[1:1001])
        np.testing.assert_allclose(y, a[:1000, k] / (scale[k] + 1e-9) + 2.5 * (5 - k))
