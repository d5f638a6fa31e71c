"""The ground's height profile: flat, a constant slope, steps, or random uneven ground.

One representation serves every kind: sorted knots ``(xs, hs)`` with ``h(x)`` linear
between knots and constant beyond the ends; no knots is the flat ground ``h = 0``. A step
is two knots at the same x (the second one wins from that x on). The physics backends
evaluate :func:`ground_height` inside their compiled step (the contact model), and the
env, the rewards and the pictures read heights above the ground through
:meth:`Terrain.height`. The terrain starts at ``start_x_m`` ahead of the start (flat
before it), so every kind starts from the spec's reference initial condition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from cpgrl.validation import check_choice, check_float, check_int

KINDS = ("flat", "slope", "steps", "uneven")


@dataclass
class TerrainConfig:
    """The ground under the biped.

    Args:
        kind: ``"flat"``, ``"slope"``, ``"steps"`` or ``"uneven"``.
        slope_deg: the slope's angle, degrees (+ uphill), for ``kind="slope"``.
        steps: ``[[x_m, dh_m], ...]``: at each x the ground rises (dh > 0) or drops by
            dh, for ``kind="steps"``.
        amplitude_m: ``"uneven"``: heights drawn uniformly in [-amplitude, +amplitude] ...
        wavelength_m: ... at knots this far apart (linear in between);
        seed: ... from this seed.
        start_x_m: where the slope or the uneven ground begins (flat before it).
        length_m: how far the slope or the uneven ground goes on (then it stays level).
    """

    kind: str = "flat"
    slope_deg: float = 0.0
    steps: list[list[float]] = field(default_factory=list)
    amplitude_m: float = 0.02
    wavelength_m: float = 0.5
    seed: int = 0
    start_x_m: float = 1.0
    length_m: float = 200.0

    def __post_init__(self):
        check_choice("env.terrain.kind", self.kind, KINDS)
        check_float("env.terrain.slope_deg", self.slope_deg, -30.0, 30.0)
        for k, step in enumerate(self.steps):
            if len(step) != 2:
                raise ValueError(f"env.terrain.steps[{k}] must be [x_m, dh_m], got {step!r}")
            check_float(f"env.terrain.steps[{k}][0]", step[0])
            check_float(f"env.terrain.steps[{k}][1]", step[1], -0.5, 0.5)
        check_float("env.terrain.amplitude_m", self.amplitude_m, 0.0, 0.5)
        check_float("env.terrain.wavelength_m", self.wavelength_m, 0.01, lo_open=False)
        check_int("env.terrain.seed", self.seed, 0)
        check_float("env.terrain.start_x_m", self.start_x_m)
        check_float("env.terrain.length_m", self.length_m, 0.0, lo_open=True)


class Terrain:
    """The knots of a :class:`TerrainConfig` and the height function they define.

    Attributes:
        xs, hs: knot positions and heights (float64, sorted by x); empty for flat ground.
        flat: no knots (the backends then take the spec's ground z = 0 unchanged).
    """

    def __init__(self, config: TerrainConfig | None = None):
        self.config = c = config or TerrainConfig()
        xs: list[float] = []
        hs: list[float] = []
        if c.kind == "slope" and c.slope_deg != 0.0:
            xs = [c.start_x_m, c.start_x_m + c.length_m]
            hs = [0.0, c.length_m * math.tan(math.radians(c.slope_deg))]
        elif c.kind == "steps":
            level = 0.0
            for x, dh in sorted(c.steps):
                xs += [x, x]
                hs += [level, level + dh]
                level += dh
        elif c.kind == "uneven":
            n = int(c.length_m / c.wavelength_m) + 1
            rng = np.random.default_rng(c.seed)
            heights = rng.uniform(-c.amplitude_m, c.amplitude_m, size=n)
            heights[0] = 0.0  # joins the flat start
            xs = list(c.start_x_m + c.wavelength_m * np.arange(n))
            hs = list(heights)
        self.xs = np.asarray(xs, dtype=np.float64)
        self.hs = np.asarray(hs, dtype=np.float64)
        self.flat = len(self.xs) == 0

    def height(self, x) -> np.ndarray:
        """``h(x)`` (m) for an array of x (m); 0 on flat ground."""
        x = np.asarray(x, dtype=np.float64)
        if self.flat:
            return np.zeros_like(x)
        out = np.empty(x.size)
        heights(x.reshape(-1), self.xs, self.hs, out)
        return out.reshape(x.shape)

    def profile(self, x0: float, x1: float, n: int = 2000) -> tuple[np.ndarray, np.ndarray]:
        """``(x, h(x))`` over ``[x0, x1]`` for a picture, with every knot inside included
        (twice at a step, so its riser is drawn vertical)."""
        x = np.linspace(x0, x1, n)
        inside = self.xs[(self.xs > x0) & (self.xs < x1)]
        x = np.sort(np.concatenate([x, inside]))
        h = self.height(x)
        for k in range(len(self.xs) - 1):  # a step: both heights at its x
            if self.xs[k] == self.xs[k + 1] and x0 < self.xs[k] < x1:
                i = int(np.searchsorted(x, self.xs[k]))
                x = np.insert(x, i, self.xs[k])
                h = np.insert(h, i, self.hs[k])
        return x, h


@njit(cache=True)
def ground_height(x, xs, hs):
    """``h(x)`` of the knots ``(xs, hs)``: linear between knots, constant beyond the ends,
    0 without knots; at knots sharing an x (a step) the last one applies from that x on."""
    n = xs.shape[0]
    if n == 0:
        return 0.0
    if x < xs[0]:
        return hs[0]
    if x >= xs[n - 1]:
        return hs[n - 1]
    lo, hi = 0, n - 1  # invariant: xs[lo] <= x < xs[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    return hs[lo] + (hs[hi] - hs[lo]) * (x - xs[lo]) / (xs[hi] - xs[lo])


@njit(cache=True)
def heights(x, xs, hs, out):
    for i in range(x.shape[0]):
        out[i] = ground_height(x[i], xs, hs)
