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
