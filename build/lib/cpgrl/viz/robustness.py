"""The robustness battery's figure: a grid of survived / fell with the distance walked,
and speed against the tonic drive u0 (from rest, and the sweep up and down)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cpgrl.robustness import grid_rows  # noqa: E402

SURVIVED, FELL, UNTESTED = "#4c9a5b", "#c8553d", "#bbbbbb"


def battery_figure(result: dict, path: str | Path, title: str = "") -> Path:
    rows = grid_rows(result)
    width = max(len(cells) for _, cells in rows)
    fig = plt.figure(figsize=(max(12.0, 0.9 * width + 2.5), 2.0 + 0.75 * len(rows) + 3.6))
    grid = fig.add_gridspec(2, 1, height_ratios=[0.75 * len(rows), 3.4], hspace=0.12)
    ax = fig.add_subplot(grid[0])
    for r, (name, cells) in enumerate(rows):
        y = len(rows) - 1 - r
        for c, (label, survived, dist) in enumerate(cells):
            color = UNTESTED if survived is None else (SURVIVED if survived else FELL)
            ax.add_patch(plt.Rectangle((c, y), 0.95, 0.9, color=color))
            ax.text(c + 0.475, y + 0.6, label, ha="center", va="center", fontsize=7, color="white")
            ax.text(c + 0.475, y + 0.27, f"{dist:.1f} m", ha="center", va="center", fontsize=6.5,
                    color="white")  # fmt: skip
        ax.text(-0.15, y + 0.45, name, ha="right", va="center", fontsize=9)
    ax.set_xlim(-0.1, width)
    ax.set_ylim(0, len(rows))
    ax.axis("off")
    handles = [plt.Rectangle((0, 0), 1, 1, color=SURVIVED), plt.Rectangle((0, 0), 1, 1, color=FELL)]
    ax.legend(handles, ["survived the run (distance walked)", "fell (distance before the fall)"],
              loc="upper left", bbox_to_anchor=(0.0, 1.12), ncol=2, fontsize=8, frameon=False)  # fmt: skip
    ax.set_title(title, fontsize=10, loc="left", pad=22)
    # --- speed against u0
    ax = fig.add_subplot(grid[1])
    rest = result["u0_from_rest"]
    u = np.array([float(k) for k in rest])
    v = np.array([r["speed_mps"] if r["speed_mps"] is not None else np.nan for r in rest.values()])
    ok = np.array([r["survived"] for r in rest.values()])
    ax.plot(u[ok], v[ok], "o", color="k", label="from rest (20 s run, second half)")
    ax.plot(u[~ok], np.zeros((~ok).sum()), "x", color=FELL, label="from rest: fell")
    for direction, color in (("up", "tab:blue"), ("down", "tab:orange")):
        pts = [(r["u0"], r["speed_mps"], r["gait"]) for r in result["u0_sweep"][direction]
               if r.get("speed_mps") is not None]  # fmt: skip
        if pts:
            uu, vv, gg = zip(*pts)
            ax.plot(uu, vv, "-", color=color, label=f"sweep {direction}")
            for x, y, gait in pts:
                ax.plot(x, y, "^" if gait == "run" else "s", color=color, ms=4)
    ax.set_xlabel("tonic drive u0")
    ax.set_ylabel("speed (m/s)")
    ax.legend(fontsize=8, title="squares: walk, triangles: run (flight)", title_fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return Path(path)
