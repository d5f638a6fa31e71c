"""Perturbations the env applies during an episode, given as config (a list).

* ``push``: a horizontal force on the hip, ``value`` N s of impulse (+ forward) spread
  evenly over ``duration_s`` from ``time_s`` (applied per physics step);
* ``load``: from ``time_s`` on, ``value`` kg more on the hip's point mass (a load carried
  on the trunk; the spec's hip is 48 kg);
* ``u0``: from ``time_s`` on, the basic CPG's tonic drive is ``value`` (the virtual system
  only: Taga's single parameter that moves the gait from walking to running).

Loads and drive changes act from the first control interval that starts at or after
``time_s`` (one at ``time_s = 0`` from the reset on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgrl.envs.physics.base import PushSchedule
from cpgrl.validation import check_choice, check_float

KINDS = ("push", "load", "u0")


@dataclass
class Perturbation:
    """One perturbation; see the module docstring.

    Args:
        kind: ``"push"``, ``"load"`` or ``"u0"``.
        time_s: when it starts (s of simulated time since reset).
        value: the push's impulse (N s), the added load (kg), or the new u0.
        duration_s: the push's duration (s).
    """

    kind: str = "push"
    time_s: float = 5.0
    value: float = 0.0
    duration_s: float = 0.1

    def __post_init__(self):
        check_choice("env.perturbations[].kind", self.kind, KINDS)
        check_float("env.perturbations[].time_s", self.time_s, 0.0)
        check_float("env.perturbations[].value", self.value)
        check_float("env.perturbations[].duration_s", self.duration_s, 0.0, lo_open=True)
        if self.kind == "load":
            check_float("env.perturbations[].value (a load, kg)", self.value, -40.0, 200.0)


def push(impulse_ns: float, time_s: float = 5.0, duration_s: float = 0.1) -> Perturbation:
    return Perturbation("push", time_s, impulse_ns, duration_s)


def push_schedule(per_env: list[list[Perturbation]]) -> PushSchedule | None:
    """The pushes of each sub-env (``per_env[i]``) as the physics seam takes them, padded
    with pushes that never act; None when there is none."""
    pushes = [[p for p in ps if p.kind == "push"] for ps in per_env]
    width = max((len(ps) for ps in pushes), default=0)
    if width == 0:
        return None
    n = len(per_env)
    start = np.full((n, width), np.inf)
    duration = np.ones((n, width))
    force = np.zeros((n, width))
    for i, ps in enumerate(pushes):
        for j, p in enumerate(ps):
            start[i, j], duration[i, j], force[i, j] = (
                p.time_s,
                p.duration_s,
                p.value / p.duration_s,
            )
    return PushSchedule(start=start, duration=duration, force=force)


def schedule(per_env: list[list[Perturbation]], kind: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(times, values)`` ``(n, K)`` of each sub-env's ``kind`` perturbations (padded
    with times that never come), or None when there is none."""
    rows = [[p for p in ps if p.kind == kind] for ps in per_env]
    width = max((len(r) for r in rows), default=0)
    if width == 0:
        return None
    times = np.full((len(rows), width), np.inf)
    values = np.zeros((len(rows), width))
    for i, r in enumerate(rows):
        for j, p in enumerate(r):
            times[i, j], values[i, j] = p.time_s, p.value
    return times, values


def due(times: np.ndarray, t0: np.ndarray, span: float) -> np.ndarray:
    """``(n, K)``: which perturbations act from the control interval that starts at the
    sub-env's time ``t0`` ``(n,)`` (the first interval that starts at or after each
    perturbation's time; interval length ``span``)."""
    t0 = np.asarray(t0, dtype=np.float64)[:, None]
    return (times <= t0 + 1e-9) & (times > t0 - span + 1e-9)
