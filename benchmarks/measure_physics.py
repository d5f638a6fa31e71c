"""Measurements behind the physics step and the control interval defaults.

    python benchmarks/measure_physics.py [--quick]

Prints three Markdown tables (recorded in docs/physics.md):
1. open-loop replay of the reference torques, max deviation over 0.3 s, per physics step;
2. closed loop with the feedback refreshed every physics step: deviation from the
   reference over 1 s, the 10 s gait, and simulated seconds per wall second;
3. the control interval (u held) scan at 1 ms: gait at u0 = 5.0, 5.5, 6.0.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.physics import PhysicsConfig
from cpgrl.envs.reference import load_reference, max_deviation, replay_open_loop
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.evaluate import rollout_controller, trajectory_metrics
from cpgrl.gait import WalkCriterion

REF = Path(__file__).resolve().parents[1] / "tests" / "data" / "taga_reference_runR_3s.csv"
Q = ["hip_x", "hip_z", "theta_thigh_r", "theta_thigh_l", "theta_shank_r", "theta_shank_l"]
SPEEDS = {5.0: 1.24, 5.5: 1.32, 6.0: 1.38}  # the spec's speed per u0, held to within 5 %
TARGET = {"stride_period_s": (1.122, 0.05), "stride_length_m": (1.48, 0.10)}  # at u0 = 5.5


def open_loop(ref, dt, until=0.3):
    return replay_open_loop(ref, PhysicsConfig(dt=dt), until)


def closed_loop(ref, dt, n_substeps, seconds, u0=5.5, window_s=None):
    """Deviation over 1 s, the gait measures (over ``window_s``; default the walk
    criterion's 10 s window, with its verdict) and sim s per wall s."""
    env = VirtualEnvConfig(physics=PhysicsConfig(dt=dt), n_substeps=n_substeps)
    t0 = time.perf_counter()
    traj = rollout_controller(
        env, CPGConfig(u0=u0), FeedbackActor(ActorConfig(preset="taga")), seconds
    )
    wall = time.perf_counter() - t0
    vals = {"hip_x": traj["hip_pos"][:, 0], **{n: traj["theta"][:, i] for i, n in enumerate(Q[2:])}}
    metrics = trajectory_metrics(traj, physics_criterion(seconds), window_s=window_s)
    return max_deviation(traj["time"], vals, ref, 1.0), metrics, seconds / wall


def physics_criterion(seconds: float) -> WalkCriterion:
    """The walk criterion docs/physics.md's tables were measured with (2026-12-15): a run
    of ``seconds``, raw contact transitions as touchdowns, no alternation or stance rule.
    The benchmark's walk test (docs/protocol.md) is stricter; these tables are about the
    physics step, not about what counts as a walk."""
    return WalkCriterion(duration_s=seconds, window_s=min(10.0, seconds), min_contact_s=0.0,
                         min_gap_s=0.0, min_alternation=0.0, min_stance=0.0, max_stance=1.0)


def num(x, spec: str) -> str:
    """``x`` formatted, or ``n/a`` where the metric has no value (a run that fell)."""
    return "n/a" if x is None else format(x, spec)


def hip_range(m) -> str:
    lo, hi = m["hip_height_min_m"], m["hip_height_max_m"]
    return "n/a" if lo is None or hi is None else f"{lo:.3f}-{hi:.3f}"


def ok(m, u0):
    """Table 3's "holds": walks, the speed for ``u0``, and at 5.5 the stride and hip."""
    if not m["walks"] or abs(m["mean_speed_mps"] / SPEEDS[u0] - 1) > 0.05:
        return False
    return u0 != 5.5 or (
        all(abs(m[k] / ref - 1) <= tol for k, (ref, tol) in TARGET.items())
        and m["hip_height_min_m"] >= 0.98
        and m["hip_height_max_m"] <= 1.07
    )


def open_loop_row(ref, dt) -> str:
    """Table 1's row: the reference torques replayed open loop at physics step ``dt``."""
    d = open_loop(ref, dt)
    ang = max(d[n] for n in Q[2:])
    return (
        f"| {dt * 1e3:g} ms | {d['hip_x'] * 1e3:.2f} | {d['hip_z'] * 1e3:.2f} | {ang * 1e3:.1f} |"
    )


def closed_loop_row(ref, dt) -> str:
    """Table 2's row: feedback every physics step ``dt``, the 10 s run's second half."""
    d, m, rate = closed_loop(ref, dt, 1, 10.0, window_s=5.0)
    ang = max(d[n] for n in Q[2:])
    return (
        f"| {dt * 1e3:g} ms | {d['hip_x'] * 1e3:.2f} | {ang * 1e3:.1f} | {not m['fell']} | "
        f"{num(m['mean_speed_mps'], '.4f')} | {num(m['stride_period_s'], '.4f')} | "
        f"{num(m['stride_length_m'], '.4f')} | {rate:.1f} |"
    )


def interval_row(ref, ms, u0, seconds) -> str:
    """Table 3's row: the feedback held for ``ms`` control steps of 1 ms, at ``u0``."""
    d, m, _ = closed_loop(ref, 1e-3, ms, seconds, u0)
    ang = max(d[n] for n in Q[2:])
    return (
        f"| {ms} ms | {d['hip_x'] * 1e3:.1f} | {ang * 1e3:.0f} | {u0} | {m['walks']} | "
        f"{num(m['mean_speed_mps'], '.4f')} | {num(m['stride_period_s'], '.4f')} | "
        f"{num(m['stride_length_m'], '.4f')} | {hip_range(m)} | {ok(m, u0)} |"
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer settings, 10 s gaits")
    args = ap.parse_args()
    ref = load_reference(REF)
    dts = [1e-3, 2e-3] if args.quick else [0.25e-3, 0.5e-3, 1e-3, 2e-3]
    print("| physics dt | hip x (mm) | hip z (mm) | angles max (mrad) |")
    print("|---|---|---|---|")
    for dt in dts:
        print(open_loop_row(ref, dt))
    print()
    print(
        "| physics dt | hip x 0-1 s (mm) | angles 0-1 s (mrad) | 10 s: walks | speed | stride | length | sim s / wall s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for dt in dts:
        print(closed_loop_row(ref, dt))
    print()
    intervals = [1, 10, 20, 30, 40] if args.quick else [1, 5, 10, 15, 20, 25, 30, 35, 40, 50]
    seconds = 10.0 if args.quick else 20.0
    print(
        f"| control interval | hip x 0-1 s (mm) | angles 0-1 s (mrad) | u0 | walks {seconds:g} s | speed | stride | length | hip z | holds |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for ms in intervals:
        for u0 in (5.0, 5.5, 6.0):
            print(interval_row(ref, ms, u0, seconds))


if __name__ == "__main__":
    main()
