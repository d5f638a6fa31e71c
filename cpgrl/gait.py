"""Gait measures and the walk criterion: one definition, used everywhere.

Measures follow the model spec (``docs/spec/taga_biped.md`` section 6): mean forward speed over the
second half of a run, stride period and length from touchdown to touchdown of the same
foot, duty factor, hip height range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpgrl.validation import check_float, check_int


@dataclass
class WalkCriterion:
    """What counts as walking (a 20 s evaluation episode without exploration noise).

    Args:
        duration_s: length of the evaluation episode.
        window_s: the final window the speed and touchdown tests look at.
        min_speed, max_speed: mean forward speed over the window (m/s).
        max_thigh_rad: each thigh within this angle of vertical throughout (rejects
            legs spinning round the hip).
        min_touchdowns: touchdowns of each foot in the window.
    """

    duration_s: float = 20.0
    window_s: float = 10.0
    min_speed: float = 0.3
    max_speed: float = 3.0
    max_thigh_rad: float = math.pi / 2
    min_touchdowns: int = 5

    def __post_init__(self):
        check_float("criterion.duration_s", self.duration_s, 0.0, lo_open=True)
        check_float("criterion.window_s", self.window_s, 0.0, self.duration_s, lo_open=True)
        check_float("criterion.min_speed", self.min_speed)
        check_float("criterion.max_speed", self.max_speed, self.min_speed, allow_inf=True)
        check_float("criterion.max_thigh_rad", self.max_thigh_rad, 0.0, lo_open=True)
        check_int("criterion.min_touchdowns", self.min_touchdowns, 0)


def touchdown_indices(contact: np.ndarray) -> np.ndarray:
    """Indices where a contact flag goes from 0 to 1 (``contact`` is 1-D)."""
    c = np.asarray(contact) > 0.5
    return np.flatnonzero(~c[:-1] & c[1:]) + 1


def gait_metrics(
    t, hip_x, hip_z, theta, contact, fell: bool, window_s: float | None = None
) -> dict:
    """Gait measures of one trajectory, every one over the same final window.

    Args:
        t: ``(T,)`` times (s); hip_x: ``(T,)`` (m); hip_z: ``(T,)`` the hip's height above
            the ground (m); theta: ``(T, 4)`` angles from vertical (thigh_r, thigh_l,
            shank_r, shank_l); contact: ``(T, 2)``;
        fell: whether the episode ended by a fall (or a blow-up).
        window_s: the final window for speed, strides, heights and touchdowns (default:
            the second half of the run).

    Returns:
        dict with fell, time_survived_s, distance_m (the whole run), window_s, and over
        the window: mean_speed_mps, stride_period_s, stride_length_m, duty_factor,
        hip_height_min_m, hip_height_max_m, touchdowns_r, touchdowns_l; and
        max_abs_thigh_rad over the whole run. A run that fell has no gait: its window
        measures are None.
    """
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
            "hip_height_min_m", "hip_height_max_m", "touchdowns_r", "touchdowns_l")  # fmt: skip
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
    periods, lengths = [], []
    for leg, name in ((0, "r"), (1, "l")):
        td = touchdown_indices(contact[:, leg])
        td = td[t[td] >= t0]
        out[f"touchdowns_{name}"] = int(len(td))
        if len(td) > 1:
            periods.append(np.diff(t[td]))
            lengths.append(np.diff(hip_x[td]))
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
    return (not why), why
