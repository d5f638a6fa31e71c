"""A small software rasterizer for the native backend's video frames: the biped's stick
figure and the ground, seen from the side like PyBullet's camera (tracking the hip)."""

from __future__ import annotations

import math

import numpy as np

from cpgrl.envs import body

SKY, GROUND = (235, 240, 245), (140, 178, 140)
RIGHT, LEFT, HIP = (217, 51, 51), (51, 77, 217), (102, 102, 102)


def _disk(img, cx, cy, r, color):
    h, w, _ = img.shape
    y0, y1 = max(0, int(cy - r)), min(h, int(cy + r) + 1)
    x0, x1 = max(0, int(cx - r)), min(w, int(cx + r) + 1)
    if y0 >= y1 or x0 >= x1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    mask = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
    img[y0:y1, x0:x1][mask] = color


def _segment(img, p, q, r, color):
    n = max(2, int(math.hypot(q[0] - p[0], q[1] - p[1]) / max(r * 0.7, 0.5)) + 1)
    for t in np.linspace(0.0, 1.0, n):
        _disk(img, p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), r, color)


def draw_biped(meas, terrain, width: int = 320, height: int = 240, distance: float = 3.0):
    """An RGB frame ``(height, width, 3)`` of the measurement vector ``meas`` (22,)."""
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = SKY
    scale = height / (2.0 * distance * math.tan(math.radians(25.0)))  # px per m, 50 deg FOV
    cx, cz = float(meas[0]), 0.7

    def px(x, z):
        return ((x - cx) * scale + width / 2, height / 2 - (z - cz) * scale)

    xs = cx + (np.arange(width) - width / 2) / scale
    ground = terrain.height(xs)
    rows = height / 2 - (ground - cz) * scale
    for col in range(width):
        top = int(max(0, min(height, math.ceil(rows[col]))))
        img[top:, col] = GROUND
    hip = (meas[0], meas[1])
    for leg, color in ((1, LEFT), (0, RIGHT)):  # the near leg (right) drawn last
        th_t = meas[2 + leg]
        knee = (
            hip[0] - body.THIGH_LENGTH * math.sin(th_t),
            hip[1] - body.THIGH_LENGTH * math.cos(th_t),
        )
        foot = (meas[12 + 2 * leg], meas[13 + 2 * leg])
        _segment(img, px(*hip), px(*knee), 0.035 * scale, color)
        _segment(img, px(*knee), px(*foot), 0.03 * scale, color)
    _disk(img, *px(*hip), 0.08 * scale, HIP)
    return img
