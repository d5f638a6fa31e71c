"""Gait measures and the walk test: one definition, used everywhere (docs/protocol.md).

Measures follow the model spec (``docs/spec/taga_biped.md`` section 6): mean forward speed
over a final window, stride period and length from touchdown to touchdown of the same
foot, duty factor, hip height range.

**Touchdowns are debounced** (:func:`debounce`): the contact flag (sampled once per
control interval, 30 ms) first has its lift-offs shorter than ``min_gap_s`` filled (a
foot that bounces at touchdown is one stance), then its stances shorter than
``min_contact_s`` dropped (a foot chattering on the ground makes none); a touchdown is
the start of a remaining stance. Taga's gait has stances of about 0.63 s and swings of
about 0.49 s per foot (stride 1.12 s, duty factor 0.56), so both thresholds (90 ms, three
control intervals) are far from a walk's phases and far above one sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpgrl.validation import check_float, check_int


@dataclass
class WalkCriterion:
    """The walk test: what counts as walking (docs/protocol.md), judged on a noise-free
    ``duration_s`` run over its final ``window_s``.

    Args:
        duration_s: length of the run (no fall in it).
        window_s: the final window every other test looks at.
        min_speed, max_speed: mean forward speed over the window (m/s).
        max_thigh_rad: each thigh within this angle of vertical throughout (rejects
            legs spinning round the hip).
        min_touchdowns: debounced touchdowns of each foot in the window.
        min_contact_s, min_gap_s: the debounce (see the module docstring; 0: raw
            contact transitions).
        min_alternation: the fraction of consecutive touchdowns in the window that
            switch foot (1: strictly right, left, right, ...; a one-legged hop has 0).
        min_stance, max_stance: each foot's stance fraction (debounced contact time over
            the window) in this range: above 0.5 a walk has double support (a run has
            flight); a stand has 1.
    """

    duration_s: float = 30.0
    window_s: float = 10.0
    min_speed: float = 0.3
    max_speed: float = 3.0
    max_thigh_rad: float = math.pi / 2
    min_touchdowns: int = 5
    min_contact_s: float = 0.09
    min_gap_s: float = 0.09
    min_alternation: float = 0.9
    min_stance: float = 0.5
    max_stance: float = 0.85

    def __post_init__(self):
        check_float("criterion.duration_s", self.duration_s, 0.0, lo_open=True)
        check_float("criterion.window_s", self.window_s, 0.0, self.duration_s, lo_open=True)
        check_float("criterion.min_speed", self.min_speed)
        check_float("criterion.max_speed", self.max_speed, self.min_speed, allow_inf=True)
        check_float("criterion.max_thigh_rad", self.max_thigh_rad, 0.0, lo_open=True)
        check_int("criterion.min_touchdowns", self.min_touchdowns, 0)
        check_float("criterion.min_contact_s", self.min_contact_s, 0.0, 1.0)
        check_float("criterion.min_gap_s", self.min_gap_s, 0.0, 1.0)
        check_float("criterion.min_alternation", self.min_alternation, 0.0, 1.0)
        check_float("criterion.min_stance", self.min_stance, 0.0, 1.0)
        check_float("criterion.max_stance", self.max_stance, self.min_stance, 1.0)

    def debounce(self, t, contact) -> np.ndarray:
        """:func:`debounce` with this criterion's thresholds."""
        return debounce(t, contact, self.min_contact_s, self.min_gap_s)


def touchdown_indices(contact: np.ndarray) -> np.ndarray:
    """Indices where a contact flag goes from 0 to 1 (``contact`` is 1-D)."""
    c = np.asarray(contact) > 0.5
    return np.flatnonzero(~c[:-1] & c[1:]) + 1


def _runs(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in the 1-D bool ``c``."""
    d = np.diff(np.concatenate([[0], c.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def debounce(t, contact, min_contact_s: float, min_gap_s: float) -> np.ndarray:
    """The contact flags ``(T,)`` or ``(T, k)`` sampled at times ``t`` with lift-offs
    shorter than ``min_gap_s`` filled, then stances shorter than ``min_contact_s``
    dropped (durations counted in samples times the sampling interval). Returns bool,
    the shape of ``contact``."""
    t = np.asarray(t, dtype=float)
    c = np.asarray(contact) > 0.5
    if c.ndim == 2:
        return np.stack([debounce(t, c[:, j], min_contact_s, min_gap_s)
                         for j in range(c.shape[1])], axis=1)  # fmt: skip
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    c = c.copy()
    starts, ends = _runs(~c)
    for a, b in zip(starts, ends):  # fill short lift-offs between two stances
        if a > 0 and b < len(c) and (b - a) * dt < min_gap_s - 1e-9:
            c[a:b] = True
    starts, ends = _runs(c)
    for a, b in zip(starts, ends):  # drop short stances
        if (b - a) * dt < min_contact_s - 1e-9:
            c[a:b] = False
    return c


def gait_metrics(
    t, hip_x, hip_z, theta, contact, fell: bool, window_s: float | None = None,
    criterion: WalkCriterion | None = None,
) -> dict:
    """Gait measures of one trajectory, every one over the same final window.

    Args:
        t: ``(T,)`` times (s); hip_x: ``(T,)`` (m); hip_z: ``(T,)`` the hip's height above
            the ground (m); theta: ``(T, 4)`` angles from vertical (thigh_r, thigh_l,
            shank_r, shank_l); contact: ``(T, 2)``;
        fell: whether the episode ended by a fall (or a blow-up).
        window_s: the final window for speed, strides, heights and touchdowns (default:
            the second half of the run).
        criterion: whose debounce thresholds the touchdowns use (default
            :class:`WalkCriterion`'s).

    Returns:
        dict with fell, time_survived_s, distance_m (the whole run), window_s, and over
        the window: mean_speed_mps, stride_period_s, stride_length_m, duty_factor
        (raw contact), stance_r / stance_l (debounced), touchdowns_r / touchdowns_l
        (debounced), alternation (fraction of consecutive touchdowns that switch
        foot; None with fewer than two), hip_height_min_m, hip_height_max_m; and
        max_abs_thigh_rad over the whole run. A run that fell has no gait: its window
        measures are None.
    """
    criterion = criterion or WalkCriterion()
    t = np.asarray(t, dtype=float)
    hip_x = np.asarray(hip_x, dtype=float)
    hip_z = np.asarray(hip_z, dtype=float)
    theta = np.asarray(theta, dtype=float).reshape(len(t), 4)
    contact = np.asarray(contact, dtype=float).reshape(len(t), 2)
    t0 = t[-1] / 2 if window_s is None else max(t[-1] - window_s, t[0])
    window = t[-1] - t0
    out = {
        "fell": bool(fell),
        "time_survived_s": float(t[-1]),
        "distance_m": float(hip_x[-1] - hip_x[0]),
        "max_abs_thigh_rad": float(np.abs(theta[:, :2]).max()),
        "window_s": float(window),
    }
    keys = ("mean_speed_mps", "stride_period_s", "stride_length_m", "duty_factor",
            "hip_height_min_m", "hip_height_max_m", "touchdowns_r", "touchdowns_l",
            "stance_r", "stance_l", "alternation")  # fmt: skip
    if fell:
        return {**out, **dict.fromkeys(keys)}
    w = t >= t0
    span = t[w][-1] - t[w][0] if w.sum() > 1 else 0.0
    out.update(
        mean_speed_mps=float((hip_x[w][-1] - hip_x[w][0]) / span) if span > 0 else None,
        hip_height_min_m=float(hip_z[w].min()),
        hip_height_max_m=float(hip_z[w].max()),
        duty_factor=float(contact[w].mean()),
    )
    stance = criterion.debounce(t, contact)
    periods, lengths, events = [], [], []
    for leg, name in ((0, "r"), (1, "l")):
        td = touchdown_indices(stance[:, leg])
        td = td[t[td] >= t0]
        out[f"touchdowns_{name}"] = int(len(td))
        out[f"stance_{name}"] = float(stance[w, leg].mean())
        events += [(float(t[i]), leg) for i in td]
        if len(td) > 1:
            periods.append(np.diff(t[td]))
            lengths.append(np.diff(hip_x[td]))
    feet = [leg for _, leg in sorted(events)]
    out["alternation"] = (float(np.mean([a != b for a, b in zip(feet, feet[1:])]))
                          if len(feet) > 1 else None)  # fmt: skip
    out["stride_period_s"] = float(np.concatenate(periods).mean()) if periods else None
    out["stride_length_m"] = float(np.concatenate(lengths).mean()) if lengths else None
    return out


def walks(metrics: dict, criterion: WalkCriterion | None = None) -> tuple[bool, list[str]]:
    """Apply the walk criterion to metrics from :func:`gait_metrics` (computed with
    ``window_s = criterion.window_s``). Returns ``(passed, reasons it failed)``."""
    c = criterion or WalkCriterion()
    if metrics["fell"]:
        return False, [f"fell at {metrics['time_survived_s']:.2f} s"]
    why = []
    if metrics["time_survived_s"] < c.duration_s - 1e-6:
        why.append(f"ran {metrics['time_survived_s']:.2f} s of {c.duration_s} s")
    v = metrics["mean_speed_mps"]
    if v is None or not (c.min_speed <= v <= c.max_speed):
        why.append(f"speed {v if v is None else round(v, 3)} m/s outside "
                   f"[{c.min_speed}, {c.max_speed}]")  # fmt: skip
    if metrics["max_abs_thigh_rad"] > c.max_thigh_rad:
        why.append(
            f"a thigh reached {math.degrees(metrics['max_abs_thigh_rad']):.0f} deg from vertical"
        )
    for side in ("r", "l"):
        n = metrics[f"touchdowns_{side}"]
        if n < c.min_touchdowns:
            why.append(f"{n} touchdowns of the {side} foot in the last "
                       f"{metrics['window_s']:g} s")  # fmt: skip
        s = metrics[f"stance_{side}"]
        if not (c.min_stance <= s <= c.max_stance):
            why.append(f"the {side} foot's stance fraction {s:.2f} outside "
                       f"[{c.min_stance:g}, {c.max_stance:g}]")  # fmt: skip
    a = metrics["alternation"]
    if a is not None and a < c.min_alternation:
        why.append(f"the feet alternate at {a:.2f} of touchdowns (< {c.min_alternation:g})")
    return (not why), why
