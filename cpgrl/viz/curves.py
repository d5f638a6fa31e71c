"""Learning curves from a run's ``episodes.csv`` (as in Sato et al. 2002, Fig. 4)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_episodes(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of an episodes.csv as float arrays (empty cells are NaN), read by
    :func:`cpgrl.runs.read_rows`."""
    from cpgrl.runs import read_rows

    rows = read_rows(path)
    if not rows:
        raise ValueError(f"{path} has no episodes")

    def num(v):
        if v in ("", None):
            return np.nan
        if v in ("True", "False"):
            return float(v == "True")
        return float(v)

    return {k: np.array([num(r[k]) for r in rows]) for k in rows[0]}


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Running mean over ``window`` episodes (shorter at the start)."""
    c = np.cumsum(np.insert(y, 0, 0.0))
    idx = np.arange(1, len(y) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def learning_curves(episodes: dict, path: str | Path, first_walk: int | None = None,
                    window: int = 20) -> Path:  # fmt: skip
    """Return, walking distance and episode length against episodes."""
    ep = episodes["episode"] + 1
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for ax, key, label in zip(axes, ("return", "distance_m", "episode_length_s"),
                              ("return", "distance walked (m)", "episode length (s)")):  # fmt: skip
        ax.plot(ep, episodes[key], color="0.75", lw=0.6)
        ax.plot(ep, smooth(episodes[key], window), color="k", lw=1.2, label=f"mean of {window}")
        if first_walk is not None:
            ax.axvline(first_walk, color="tab:green", ls="--", label="first walk test passed")
        ax.set_ylabel(label)
    if "eval_distance_m" in episodes:
        ok = np.isfinite(episodes["eval_distance_m"])
        axes[1].plot(ep[ok], episodes["eval_distance_m"][ok] / 4.0, "o", ms=3, color="tab:blue",
                     label="walk test distance / 4 (20 s)")  # fmt: skip
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    axes[-1].set_xlabel("episode")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


PPO_PANELS = (("return_per_episode", "return per episode"),
              ("mean_episode_length_s", "episode length (s)"), ("kl_approx", "approximate KL"),
              ("clip_fraction", "clip fraction"), ("explained_variance", "explained variance"),
              ("value_loss", "value loss"), ("sigma", "policy sigma"))  # fmt: skip


def ppo_curves(history: list[dict], path: str | Path) -> Path:
    """A PPO run's diagnostics per batch against frames (``cpgrl.baselines.ppo``'s
    metrics; a column a run lacks is left out)."""
    frames = np.array([h["frames"] for h in history], dtype=float)
    panels = [(k, label) for k, label in PPO_PANELS if k in history[0]]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.6 * len(panels) + 1), sharex=True)
    for ax, (key, label) in zip(np.atleast_1d(axes), panels):
        y = np.array([h[key] for h in history], dtype=float)
        ax.plot(frames, y, color="k", lw=1.0)
        ax.set_ylabel(label, fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("frames")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
