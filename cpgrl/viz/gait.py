"""Gait pictures from saved trajectories (the arrays of ``trajectory.npz``).

Read-only on artifacts: every function takes arrays and a path and writes one file.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cpgrl.envs.body import SHANK_LENGTH, THIGH_LENGTH  # noqa: E402


def segment_points(hip_pos: np.ndarray, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Hip, knee and foot (x, z) of each leg from hip position ``(T, 2)`` and angles
    ``(T, 4)`` from vertical (thigh_r, thigh_l, shank_r, shank_l)."""
    pts = {"hip": hip_pos}
    for leg, side in ((0, "r"), (1, "l")):
        tt, ts = theta[:, leg], theta[:, 2 + leg]
        knee = hip_pos + THIGH_LENGTH * np.stack([-np.sin(tt), -np.cos(tt)], -1)
        pts[f"knee_{side}"] = knee
        pts[f"foot_{side}"] = knee + SHANK_LENGTH * np.stack([-np.sin(ts), -np.cos(ts)], -1)
    return pts


RIGHT, LEFT, GROUND, HIP = "tab:red", "tab:blue", "tab:green", "k"  # one meaning each


def stick_figure(traj: dict, path: str | Path, every_s: float = 0.1, title: str = "",
                 row_m: float = 8.0) -> Path:  # fmt: skip
    """A chronophotograph: the body drawn every ``every_s`` along the ground, wrapped
    into rows of ``row_m`` metres of ground (a 20 s walk is four rows, not one strip
    3000 px wide), with a legend for the legs and the title wrapped to the width."""
    from matplotlib.lines import Line2D

    t = traj["time"]
    pts = segment_points(traj["hip_pos"], traj["theta"])
    idx = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, every_s)).clip(0, len(t) - 1))
    hx = traj["hip_pos"][:, 0]
    x0 = float(min(hx.min(), pts["foot_r"][:, 0].min(), pts["foot_l"][:, 0].min())) - 0.3
    x1 = float(max(hx.max(), pts["foot_r"][:, 0].max(), pts["foot_l"][:, 0].max())) + 0.3
    n_rows = max(1, math.ceil((x1 - x0) / row_m))
    width = min(row_m, x1 - x0)
    fig, axes = plt.subplots(n_rows, 1, figsize=(max(6.0, 1.5 * width), 2.3 * n_rows + 0.9),
                             squeeze=False)  # fmt: skip
    for r, ax in enumerate(axes[:, 0]):
        lo, hi = x0 + r * row_m, x0 + r * row_m + width
        for i in idx:
            if not lo - 0.5 <= hx[i] <= hi + 0.5:
                continue
            for side, color in (("l", LEFT), ("r", RIGHT)):
                xs = [pts["hip"][i, 0], pts[f"knee_{side}"][i, 0], pts[f"foot_{side}"][i, 0]]
                zs = [pts["hip"][i, 1], pts[f"knee_{side}"][i, 1], pts[f"foot_{side}"][i, 1]]
                ax.plot(xs, zs, color=color, lw=0.8, alpha=0.8)
        ax.plot(hx, traj["hip_pos"][:, 1], color=HIP, lw=0.6)
        if "ground_x" in traj:  # the terrain's profile (flat: z = 0)
            ax.plot(traj["ground_x"], traj["ground_z"], color=GROUND, lw=1.0)
        else:
            ax.axhline(0.0, color=GROUND, lw=1.0)
        ax.set_xlim(lo, hi)
        ax.set_ylim(-0.15, 1.35)
        ax.set_aspect("equal")
        ax.set_ylabel("z (m)")
    axes[-1, 0].set_xlabel("x (m)")
    handles = [Line2D([], [], color=RIGHT, label="right leg"), Line2D([], [], color=LEFT, label="left leg"),
               Line2D([], [], color=HIP, lw=0.6, label="hip path"), Line2D([], [], color=GROUND, label="ground")]  # fmt: skip
    axes[0, 0].legend(handles=handles, loc="upper right", fontsize=7, ncol=4, frameon=False)
    import textwrap

    head = title or "the body"
    axes[0, 0].set_title("\n".join(textwrap.wrap(f"{head}; every {every_s:g} s", 110)), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return Path(path)


def time_series(traj: dict, path: str | Path, until_s: float | None = 5.0) -> Path:
    """Joint angles, knee flexion, contacts, hip height and CPG outputs over time."""
    t = traj["time"]
    keep = t <= (until_s if until_s is not None else t[-1]) + 1e-9
    t = t[keep]
    th = np.degrees(traj["theta"][keep])
    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=True)
    ax = axes[0]
    for j, (name, color, style) in enumerate((("thigh r", RIGHT, "-"), ("thigh l", LEFT, "-"),
                                             ("shank r", RIGHT, "--"), ("shank l", LEFT, "--"))):  # fmt: skip
        ax.plot(t, th[:, j], color=color, ls=style, label=name)
    ax.set_ylabel("angle from vertical (deg)")
    ax.legend(ncol=4, fontsize=8)
    ax = axes[1]
    ax.plot(t, th[:, 2] - th[:, 0], color=RIGHT, label="knee r")
    ax.plot(t, th[:, 3] - th[:, 1], color=LEFT, label="knee l")
    ax.set_ylabel("knee flexion (deg)")
    ax.legend(fontsize=8)
    ax = axes[2]
    c = traj["contact"][keep]
    ax.fill_between(t, 1.1, 1.9, where=c[:, 0] > 0.5, color=RIGHT, step="post", label="right")
    ax.fill_between(t, 0.1, 0.9, where=c[:, 1] > 0.5, color=LEFT, step="post", label="left")
    ax.set_yticks([0.5, 1.5], ["left", "right"])
    ax.set_ylabel("stance")
    ax = axes[3]
    ax.plot(t, traj["hip_pos"][keep, 1], color=HIP)
    ax.set_ylabel("hip height (m)")
    ax = axes[4]
    names = ("hip r", "hip l", "knee r", "knee l", "ankle r", "ankle l")
    if "cpg_y" in traj:
        y = traj["cpg_y"][keep]
        for k, name in enumerate(names):
            ax.plot(
                t, y[:, 2 * k + 1] - y[:, 2 * k] + 4 * (5 - k), lw=0.8, color=(RIGHT, LEFT)[k % 2]
            )
            ax.text(t[0], 4 * (5 - k) + 1.2, name, fontsize=7)
        ax.set_ylabel("CPG y_ext - y_flex (offset)")
    else:  # a torque policy: its six torques, each over its own limit's scale
        # one action per step after t = 0, over the whole run: cut to the shown window
        a = traj["action"][: len(t) - 1]
        scale = np.abs(a).max(0) + 1e-9
        for k, name in enumerate(names):
            ax.plot(
                t[1 : len(a) + 1],
                a[:, k] / scale[k] + 2.5 * (5 - k),
                lw=0.8,
                color=(RIGHT, LEFT)[k % 2],
            )
            ax.text(t[0], 2.5 * (5 - k) + 1.1, f"{name} (max {scale[k]:.0f} N m)", fontsize=7)
        ax.set_ylabel("torque / its max (offset)")
    ax.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def save_video(frames: np.ndarray, path: str | Path, fps: float) -> Path:
    """Write ``(F, H, W, 3)`` uint8 frames as a GIF (or MP4 where imageio has ffmpeg)."""
    import imageio.v2 as imageio

    path = Path(path)
    if path.suffix == ".gif":
        # imageio's pillow plugin reads ``duration`` in milliseconds per frame (GIF stores
        # hundredths of a second: 1/fps is rounded to 10 ms)
        imageio.mimsave(path, list(frames), duration=1000.0 / fps, loop=0)
    else:
        imageio.mimsave(path, list(frames), fps=fps)
    return path


def frame_interval(fps: float, control_dt: float) -> float:
    """Seconds between frames: a whole number of control steps near ``1/fps``."""
    return max(1, math.floor(1.0 / fps / control_dt + 0.5)) * control_dt
