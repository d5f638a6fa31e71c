"""The robustness battery: one CPG feedback controller against pushes, slopes, steps,
loads and its tonic drive, on the virtual system.

Taga (1991) claims walking "stable to mechanical perturbations and to environmental
changes", and a walk-to-run transition with hysteresis when the single parameter u0
changes. Each trial is one noise-free run of the walk test's length from the reference
initial condition; *survived* means it did not fall, and the distance walked is the
hip's travel. The drive sweep is one long run whose u0 steps up from the lowest value to
the highest and back, ``hold_s`` per level; each level's gait is read over the second half
of its hold (speed, duty factor, double support and flight fractions): a *walk* has
double support and no flight, a *run* has flight. The sweep starts from the controller's
own u0 and goes up; a second run goes up to the highest level the first survived and
back down, so the gait change is seen in both directions.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from cpgrl.cpg.feedback import FeedbackActor, make_actor_module
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.body import HIP_MASS
from cpgrl.envs.perturbations import Perturbation, push
from cpgrl.envs.terrain import TerrainConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.evaluate import controller_env_factory, push_results, rollout_policy
from cpgrl.gait import WalkCriterion
from cpgrl.validation import check_float


@dataclass
class BatteryConfig:
    """What the battery tries.

    Args:
        push_impulses_ns: hip pushes (N s), each forward and backward, 0.1 s at push_time_s.
        slopes_deg: constant slopes from 1 m ahead of the start (+ uphill).
        steps_m: a step up (+) or down (-) of this height at step_x_m.
        loads_percent: an added load on the hip, in percent of its 48 kg, from the start.
        u0_values: tonic drives tried from rest (one run each).
        sweep_min, sweep_max, sweep_step: the drive levels of the sweep up and down
            (steps of 0.1: with 0.25 a running gait fell at the first step down);
        hold_s: seconds at each drive level of the sweep.
    """

    push_impulses_ns: list[float] = field(default_factory=lambda: [20.0, 40.0, 60.0, 80.0, 100.0])
    push_time_s: float = 5.0
    slopes_deg: list[float] = field(default_factory=lambda: [float(d) for d in range(-6, 7)])
    steps_m: list[float] = field(default_factory=lambda: [-0.05, -0.04, -0.03, -0.02, -0.01,
                                                          0.01, 0.02, 0.03, 0.04, 0.05])  # fmt: skip
    step_x_m: float = 3.0
    loads_percent: list[float] = field(
        default_factory=lambda: [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
    )
    u0_values: list[float] = field(default_factory=lambda: [4.0 + 0.25 * k for k in range(17)])
    sweep_min: float = 4.0
    sweep_max: float = 8.0
    sweep_step: float = 0.1
    hold_s: float = 5.0

    def sweep_values(self) -> list[float]:
        n = int(round((self.sweep_max - self.sweep_min) / self.sweep_step))
        return [round(self.sweep_min + k * self.sweep_step, 6) for k in range(n + 1)]

    def __post_init__(self):
        check_float("battery.hold_s", self.hold_s, 1.0)
        check_float("battery.sweep_step", self.sweep_step, 0.0, lo_open=True)
        check_float("battery.sweep_min", self.sweep_min, 0.0, lo_open=True)  # a drive u0
        check_float("battery.sweep_max", self.sweep_max, self.sweep_min)
        check_float("battery.step_x_m", self.step_x_m, 0.0, lo_open=True)  # ahead of the start
        for k, j in enumerate(self.push_impulses_ns):
            check_float(f"battery.push_impulses_ns[{k}]", j, 0.0, lo_open=True)
        for k, h in enumerate(self.steps_m):
            check_float(f"battery.steps_m[{k}]", h, -0.5, 0.5)
        for k, p in enumerate(self.loads_percent):
            check_float(f"battery.loads_percent[{k}]", p, 0.0, 1000.0)
        check_float("battery.push_time_s", self.push_time_s, 0.0)
        for k, d in enumerate(self.slopes_deg):
            check_float(f"battery.slopes_deg[{k}]", d, -30.0, 30.0)
        for k, u in enumerate(self.u0_values):
            check_float(f"battery.u0_values[{k}]", u, 0.0, lo_open=True)


def _trial(traj) -> dict:
    fell = bool(traj["fell"][0])
    return {"survived": not fell, "distance_m": float(traj["hip_pos"][-1, 0] - traj["hip_pos"][0, 0]),
            "fell_at_s": float(traj["time"][-1]) if fell else None}  # fmt: skip


def gait_window(traj, t0: float, t1: float) -> dict:
    """Speed, duty factor, double-support and flight fractions over ``[t0, t1)``, and
    the gait they make: ``"walk"`` (double support, no flight), ``"run"`` (flight), or
    ``"other"``."""
    t = traj["time"]
    w = (t >= t0) & (t < t1)
    if w.sum() < 2:
        return {"speed_mps": None, "duty_factor": None, "double_support": None,
                "flight": None, "gait": None}  # fmt: skip
    c = traj["contact"][w] > 0.5
    x = traj["hip_pos"][w, 0]
    double, flight = float((c[:, 0] & c[:, 1]).mean()), float((~c[:, 0] & ~c[:, 1]).mean())
    gait = "run" if flight > 0.0 else ("walk" if double > 0.0 else "other")
    return {"speed_mps": float((x[-1] - x[0]) / (t[w][-1] - t[w][0])),
            "duty_factor": float(c.mean()), "double_support": double, "flight": flight,
            "gait": gait}  # fmt: skip


def run_battery(env_config: VirtualEnvConfig, cpg_config: CPGConfig, actor: FeedbackActor,
                battery: BatteryConfig | None = None,
                criterion: WalkCriterion | None = None) -> dict:  # fmt: skip
    """Every trial of the battery; returns a JSON-ready dict (see the module docstring)."""
    battery = battery or BatteryConfig()
    criterion = criterion or WalkCriterion()
    policy = make_actor_module(actor)
    duration = criterion.duration_s
    make_env = controller_env_factory(env_config, cpg_config)
    out: dict = {}
    # --- pushes and loads: one batched rollout each (one sub-env per trial)
    impulses = [s * j for j in battery.push_impulses_ns for s in (1.0, -1.0)]
    trajs = rollout_policy(make_env([[push(j, battery.push_time_s)] for j in impulses], duration),
                           policy, duration)  # fmt: skip
    out["pushes"] = {f"{j:+g}": {**_trial(tr), "fell_before_push": bool(tr["fell"][0]) and
                                 float(tr["time"][-1]) < battery.push_time_s}
                     for j, tr in zip(impulses, trajs)}  # fmt: skip
    res = push_results(trajs, impulses, battery.push_time_s, duration)
    out["largest_push_forward_ns"] = res["largest_push_forward_ns"]
    out["largest_push_backward_ns"] = res["largest_push_backward_ns"]
    loads = [[Perturbation("load", 0.0, HIP_MASS * p / 100.0)] for p in battery.loads_percent]
    trajs = rollout_policy(make_env(loads, duration), policy, duration)
    out["loads"] = {f"{p:+g}%": {**_trial(tr), **gait_window(tr, duration / 2, duration + 1)}
                    for p, tr in zip(battery.loads_percent, trajs)}  # fmt: skip
    # --- the world: one env per terrain
    for name, values, terrain in (
        ("slopes", battery.slopes_deg, lambda d: TerrainConfig(kind="slope", slope_deg=d)),
        ("steps", battery.steps_m,
         lambda h: TerrainConfig(kind="steps", steps=[[battery.step_x_m, h]])),
    ):  # fmt: skip
        table = {}
        for v in values:
            cfg = dataclasses.replace(env_config, terrain=terrain(v))
            (tr,) = rollout_policy(controller_env_factory(cfg, cpg_config)([[]], duration),
                                   policy, duration)  # fmt: skip
            table[f"{v:+g}"] = {**_trial(tr), **gait_window(tr, duration / 2, duration + 1)}
        out[name] = table
    # --- the drive: from rest at each u0, and one sweep up and back down
    drives = [[Perturbation("u0", 0.0, u)] for u in battery.u0_values]
    trajs = rollout_policy(make_env(drives, duration), policy, duration)
    out["u0_from_rest"] = {f"{u:g}": {**_trial(tr), **gait_window(tr, duration / 2, duration + 1)}
                           for u, tr in zip(battery.u0_values, trajs)}  # fmt: skip
    out["u0_sweep"] = u0_sweep(make_env, policy, battery, cpg_config.u0)
    return out


def _sweep(make_env, policy, levels: list[float], hold: float) -> tuple[list[dict], float | None]:
    """One run through the drive ``levels``, ``hold`` s each: each level's gait (None
    where the run had ended) and the time of the fall, if any."""
    plan = [Perturbation("u0", k * hold, u) for k, u in enumerate(levels)]
    (tr,) = rollout_policy(make_env([plan], hold * len(levels)), policy, hold * len(levels))
    fell_at = float(tr["time"][-1]) if bool(tr["fell"][0]) else None
    rows = []
    for k, u in enumerate(levels):
        done = fell_at is None or (k + 1) * hold <= fell_at + 1e-6
        g = gait_window(tr, k * hold + hold / 2, (k + 1) * hold) if done else {"gait": None}
        rows.append({"u0": u, "completed": done, **g})
    return rows, fell_at


def _first_change(rows: list[dict]):
    seq = [r for r in rows if r.get("gait")]
    for a, b in zip(seq, seq[1:]):
        if a["gait"] != b["gait"]:
            return {"from": a["gait"], "to": b["gait"], "between_u0": [a["u0"], b["u0"]]}
    return None


def u0_sweep(make_env, policy, battery: BatteryConfig, base: float) -> dict:
    """The drive stepped up from the controller's own ``base`` through the larger sweep
    levels (one run), then, in a second run, up to the last level the first one
    completed and back down through every smaller value: the gait at each level and
    where it changes going up and going down (Taga's hysteresis, if the two differ)."""
    hold = battery.hold_s
    values = battery.sweep_values()
    up_levels = [base] + [u for u in values if u > base]
    up, fell_up = _sweep(make_env, policy, up_levels, hold)
    top = [r["u0"] for r in up if r["completed"]][-1] if up[0]["completed"] else base
    turn = [u for u in up_levels if u <= top]
    down_levels = turn + sorted({u for u in values if u < top}, reverse=True)
    down, fell_down = _sweep(make_env, policy, down_levels, hold)
    down_part = down[len(turn) - 1 :]  # from the top level down
    return {
        "up": up, "fell_going_up_at_u0": None if fell_up is None else
        up_levels[min(int(fell_up // hold), len(up_levels) - 1)],
        "down": down_part, "fell_going_down_at_u0": None if fell_down is None else
        down_levels[min(int(fell_down // hold), len(down_levels) - 1)],
        "change_going_up": _first_change(up), "change_going_down": _first_change(down_part),
    }  # fmt: skip


def grid_rows(result: dict) -> list[tuple[str, list[tuple[str, bool | None, float | None]]]]:
    """``[(row name, [(label, survived, distance), ...]), ...]`` for the figure."""
    rows = []
    for name, key, unit in (("push (N s)", "pushes", ""), ("slope (deg)", "slopes", ""),
                            ("step (m)", "steps", ""), ("hip load", "loads", ""),
                            ("u0 from rest", "u0_from_rest", "")):  # fmt: skip
        rows.append((name, [(label + unit, r["survived"], r["distance_m"])
                            for label, r in result[key].items()]))  # fmt: skip
    return rows


def survived_values(table: dict) -> list[float]:
    """The trial values (as numbers) that survived."""
    return [float(k.rstrip("%")) for k, v in table.items() if v["survived"]]


def headline(result: dict) -> dict:
    """The ranges each kind of trial survives (a contiguous band around zero)."""

    def band(table, zero="+0"):
        vals = sorted((float(k.rstrip("%")), v["survived"]) for k, v in table.items())
        ok = [v for v, s in vals if s]
        if not ok:
            return None
        neg = [v for v, s in vals if v < 0]
        pos = [v for v, s in vals if v > 0]
        lo = 0.0
        for v in sorted(neg, reverse=True):
            if not dict(vals)[v]:
                break
            lo = v
        hi = 0.0
        for v in sorted(pos):
            if not dict(vals)[v]:
                break
            hi = v
        return [lo, hi]

    sweep = result["u0_sweep"]
    return {
        "pushes_survived_ns": [
            -result["largest_push_backward_ns"] if result["largest_push_backward_ns"] else 0.0,
            result["largest_push_forward_ns"] or 0.0,
        ],  # fmt: skip
        "slopes_survived_deg": band(result["slopes"]),
        "steps_survived_m": band(result["steps"]),
        "loads_survived_percent": band(result["loads"]),
        "u0_walks_from_rest": survived_values(result["u0_from_rest"]),
        "u0_sweep_change_up": sweep["change_going_up"],
        "u0_sweep_change_down": sweep["change_going_down"],
        "u0_sweep_fell_going_up_at_u0": sweep["fell_going_up_at_u0"],
        "u0_sweep_fell_going_down_at_u0": sweep["fell_going_down_at_u0"],
    }
