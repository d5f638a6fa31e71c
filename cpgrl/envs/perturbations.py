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


def push_schedule(perturbations: list[Perturbation], n: int) -> PushSchedule | None:
    """The pushes as the physics seam takes them (the same for every sub-env), or None."""
    pushes = [p for p in perturbations if p.kind == "push"]
    if not pushes:
        return None
    row = lambda f: np.tile(np.array([f(p) for p in pushes], dtype=np.float64), (n, 1))  # noqa: E731
    return PushSchedule(start=row(lambda p: p.time_s), duration=row(lambda p: p.duration_s),
                        force=row(lambda p: p.value / p.duration_s))  # fmt: skip


def due(p: Perturbation, t0: np.ndarray, span: float) -> np.ndarray:
    """Sub-envs whose control interval starting at ``t0`` ``(n,)`` (of length ``span``)
    is the first to start at or after ``p.time_s``: where a load or a drive change acts."""
    return (p.time_s <= t0 + 1e-9) & (p.time_s > t0 - span + 1e-9)
