"""Compare methods from their run folders: a table and learning curves.

    python experiments/compare.py multirun/train/<date> multirun/cmaes/<date> multirun/ppo/<date> [--out docs/compare]

Each argument is a run folder or a folder of run folders (train.py, train_cmaes.py or
train_ppo.py); runs without a summary.json (still running) are skipped and listed. A row
per method; a method found under two arguments (one method at two budgets) gets a row per
argument, named ``method [folder name]``.
Writes ``<out>/comparison.md`` and ``<out>/comparison.csv`` (method, seeds,
success rate, episodes to walk median and range, frames, simulated and wall seconds to
walk (medians over the runs that walked), how many final controllers walk and survive
+-60 N s, their median speed) and ``<out>/curves.png`` (the fraction of the seeds that
have walked against episodes, frames and wall time, and the return's median and IQR
against episodes). The last
stdout line is one JSON object with the table rows.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cpgrl import runs as runs_reader  # noqa: E402
from cpgrl.recipes.runfolder import recipe_of, whose  # noqa: E402
from cpgrl.recipes.summarize import runs_in  # noqa: E402
from cpgrl.viz.curves import smooth  # noqa: E402

CONTROL_DT = 0.03  # s per RL step of the default virtual system, for runs that did not record theirs


def variant(summary: dict, cfg) -> str:
    """A train.py run's parts, ``"<update>/<exploration>"``: summary.json's ``variant``,
    or for a run written before the learner had parts, its config.yaml's flat ``algo``
    read as the one reader of saved configs reads it (``cpg_ac.config.from_legacy``)."""
    if summary.get("variant"):
        return str(summary["variant"])
    from omegaconf import OmegaConf

    from cpgrl.algos.cpg_ac.config import from_legacy, is_legacy

    algo = None if cfg is None else OmegaConf.select(cfg, "algo")
    if algo is None or not is_legacy(algo):
        return "dq_du/action"  # the default parts
    try:
        parts = from_legacy(OmegaConf.to_container(algo))
    except ValueError:  # a combination with no counterpart: named by its old flags
        return "advantage/action"
    return f"{parts['update']['kind']}/{parts['exploration']['kind']}"


def label(summary: dict, run: Path | None = None) -> str:
    """The method's row name: PPO's carries its reward when it is not the paper's, a
    train.py run the parts that are not the paper's (its :func:`variant`) and a longer
    episode after the first walk (from its config.yaml)."""
    cfg = None
    if run is not None and (run / "config.yaml").is_file():
        from omegaconf import OmegaConf

        cfg = OmegaConf.load(run / "config.yaml")
    # a summary written before it named its method: the old config's algo.name
    method = summary.get("method") or (
        None if cfg is None else OmegaConf.select(cfg, "algo.name", default=None))
    method = str(method or "cpg_actor_critic")
    if method in ("cpg_actor_critic", "cpg_nac"):
        update, exploration = variant(summary, cfg).split("/")
        if update in ("advantage", "pair"):
            method = f"{method} (advantage actor)"  # the likelihood-ratio variants
        if exploration == "gains":
            method = f"{method} (exploring in the gains)"
        if update == "pair":
            method = f"{method} (pair baseline)"
        long_s = 0.0 if cfg is None else float(
            OmegaConf.select(cfg, "algo.episode_s_after_walk", default=0.0) or 0.0)  # fmt: skip
        if long_s > 0:
            method = f"{method} ({long_s:g} s episodes after the first walk)"
    reward = summary.get("reward", "paper")
    return method if reward == "paper" else f"{method} ({reward} reward)"


def read_run(run: Path) -> dict:
    """Per-run curves (against episodes, frames, wall seconds) and walk numbers, from the
    run's record (``cpgrl.runs.read_record``, the one reader summarize.py reads too)."""
    rec = runs_reader.read_record(run)  # a damaged file: RunFolderError, naming it
    # the run's own control interval (a run written before it was recorded: 30 ms)
    dt = rec.control_interval_s or CONTROL_DT
    if rec.per_batch:  # PPO: one row per collector batch, its means
        frames = rec.frames
        sim = frames * dt if rec.sim_s is None else rec.sim_s
        length, ret = rec.length, rec.ret
    else:  # one row per episode: a running mean over 20 episodes, as PPO's rows average a batch
        sim = rec.sim_s
        frames = np.round(sim / dt)
        length, ret = smooth(rec.length, 20), smooth(rec.ret, 20)
    at = (lambda x: None) if rec.first is None else (lambda x: float(x[rec.first]))  # noqa: E731
    return {
        "method": label(rec.summary, run), "reward": rec.summary.get("reward", "paper"),
        "control_dt": dt,
        "seed": rec.summary.get("seed"), "episodes": rec.episodes, "frames": frames,
        "sim_s": sim, "wall_s": rec.wall_s, "length": length, "return": ret,
        "episodes_to_walk": rec.episodes_to_walk, "frames_to_walk": at(frames),
        "sim_s_to_walk": at(sim), "wall_s_to_walk": at(rec.wall_s),
        "final": rec.summary.get("final") or {},
    }  # fmt: skip


def name_rows(runs: list[dict]) -> list[dict]:
    """One row per method, except that a method given in more than one folder argument
    (CPG-PPO at two budgets, say) gets a row per folder, named ``method [folder]``."""
    folders = defaultdict(set)
    for r in runs:
        folders[r["method"]].add(r["arg"])
    for r in runs:
        args = folders[r["method"]]
        if len(args) > 1:  # the folder's name, or its whole path where two names are alike
            names = [Path(a).name for a in args]
            name = Path(r["arg"]).name
            r["method"] = f"{r['method']} [{name if names.count(name) == 1 else r['arg']}]"
    return runs


def table(runs: list[dict]) -> list[dict]:
    by = defaultdict(list)
    for r in runs:
        by[r["method"]].append(r)
    rows = []
    for method, rs in sorted(by.items()):
        walked = [r for r in rs if r["episodes_to_walk"] is not None]

        def med(k, walked=walked):
            return round(statistics.median([r[k] for r in walked]), 1) if walked else None

        finals = [r["final"] for r in rs]
        speeds = [
            f["speed_mps"] for f in finals if f.get("walks") and f.get("speed_mps") is not None
        ]
        rows.append({
            "method": method, "seeds": len(rs), "success_rate": round(len(walked) / len(rs), 3),
            "episodes_to_walk_median": med("episodes_to_walk"),
            "episodes_to_walk_min": min((r["episodes_to_walk"] for r in walked), default=None),
            "episodes_to_walk_max": max((r["episodes_to_walk"] for r in walked), default=None),
            "frames_to_walk_median": med("frames_to_walk"),
            "sim_s_to_walk_median": med("sim_s_to_walk"), "wall_s_to_walk_median": med("wall_s_to_walk"),
            "final_walks": sum(bool(f.get("walks")) for f in finals),
            "final_survives_60": sum(bool(f.get("walks")) and min(f.get("largest_push_forward_ns", 0),
                                     f.get("largest_push_backward_ns", 0)) >= 60 for f in finals),
            "final_speed_mps_median": round(statistics.median(speeds), 2) if speeds else None,
        })  # fmt: skip
    return rows


def success_fraction(
    runs: list[dict], grid: np.ndarray, key: str = "episodes_to_walk"
) -> np.ndarray:
    """The fraction of the runs whose first walk test passed within ``grid`` (episodes,
    or frames / wall seconds with ``key``)."""
    firsts = np.array([np.inf if r[key] is None else r[key] for r in runs])
    return (firsts[:, None] <= grid[None, :]).mean(0)


def band(runs: list[dict], xkey: str, grid: np.ndarray, ykey: str = "length"):
    """Median and quartiles of ``ykey`` across runs on a common x grid (a run
    contributes only where it has data: one that stopped at its first walk stops there)."""
    ys = np.full((len(runs), len(grid)), np.nan)
    for i, r in enumerate(runs):
        x, y = r[xkey], r[ykey]
        ok = np.isfinite(y)
        if ok.sum() > 1:
            inside = grid <= x[ok][-1]
            ys[i, inside] = np.interp(grid[inside], x[ok], y[ok])
    with np.errstate(all="ignore"):
        return np.nanpercentile(ys, 25, 0), np.nanmedian(ys, 0), np.nanpercentile(ys, 75, 0)


def curves(runs: list[dict], path: Path) -> None:
    """Four panels: the fraction of seeds that have walked against episodes, frames and
    wall seconds (log scales: the methods differ by orders of magnitude), and the
    return's median and IQR against episodes for the methods on the paper's reward at 30 ms
    steps (a run that stopped at its first walk
    leaves the band there; the band's right end is then the few runs that went on)."""
    by = defaultdict(list)
    for r in runs:
        by[r["method"]].append(r)
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    for method, rs in sorted(by.items()):
        color = None
        for ax, xkey, key in ((axes[0], "episodes", "episodes_to_walk"), (axes[1], "frames", "frames_to_walk"),
                              (axes[2], "wall_s", "wall_s_to_walk")):  # fmt: skip
            top = max(r[xkey][-1] for r in rs if len(r[xkey]))
            lo = 1.0 if xkey == "episodes" else max(top, 2) * 1e-4
            grid = np.geomspace(lo, max(top, 2 * lo), 400)
            (line,) = ax.step(grid, success_fraction(rs, grid, key), where="post", color=color,
                              label=f"{method} ({len(rs)} seeds)")  # fmt: skip
            color = line.get_color()
        if rs[0]["reward"] != "paper" or not math.isclose(rs[0]["control_dt"], CONTROL_DT):
            continue  # another reward, or per-step rewards summed over 6x the steps
        top = max(r["episodes"][-1] for r in rs if len(r["episodes"]))
        grid = np.geomspace(1, max(top, 2), 400)
        lo, mid, hi = band(rs, "episodes", grid, "return")
        axes[3].plot(grid, mid, color=color)
        axes[3].fill_between(grid, lo, hi, color=color, alpha=0.2)
    for ax, xl in zip(axes, ("episodes", "frames (control steps)", "wall time (s)", "episodes")):
        ax.set_xlabel(xl)
    for ax in axes:
        ax.set_xscale("log")
    for ax in axes[:3]:
        ax.set_ylabel("fraction of seeds that have walked")
        ax.set_ylim(-0.02, 1.02)
    axes[3].set_ylabel("episode return (running mean), median and IQR")
    axes[3].set_title("the paper's reward at 30 ms steps only", fontsize=9)
    # below the panels, where a long method name cannot cover a curve or an axis
    handles, labels = axes[0].get_legend_handles_labels()
    rows = -(-len(labels) // 3)
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=min(3, len(labels)))
    fig.tight_layout(rect=(0, 0.05 * rows + 0.02, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    try:
        _main(argv)
    except runs_reader.RunFolderError as err:  # a damaged run file: one line, naming it
        raise SystemExit(f"compare.py: {err}") from None


def _main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--out", default="compare")
    args = ap.parse_args(argv)
    out = Path(args.out)
    held = recipe_of(out)
    if held is not None:  # compare.py writes comparison.* and curves.png into --out
        raise SystemExit(f"compare.py: --out {out} holds {whose(held)}: give compare.py a "
                         "folder of its own")  # fmt: skip
    # an argument that is itself one run counts as its folder of runs (seed0 seed1 ... or a
    # glob of runs give one row, not a row per run)
    by_arg = defaultdict(list)
    for f in args.folders:
        p = Path(f)
        by_arg[str(p.parent if (p / "episodes.csv").is_file() else p)] += runs_in(p)
    folders = [r for rs in by_arg.values() for r in rs]
    unfinished = [r for r in folders if not (r / "summary.json").is_file()]
    if unfinished:  # a run without its summary is still going (or died): its method is unknown
        print("skipped, no summary.json yet: " + ", ".join(str(r) for r in unfinished))
    runs = []
    for f, rs in by_arg.items():
        runs += [dict(read_run(r), arg=f) for r in rs if r not in unfinished]
    runs = name_rows(runs)
    if not runs:
        raise SystemExit(f"no run folders (with episodes.csv) under {args.folders}")
    out.mkdir(parents=True, exist_ok=True)
    rows = table(runs)
    with open(out / "comparison.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cols = list(rows[0])
    md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join("" if r[c] is None else str(r[c]) for c in cols) + " |" for r in rows]
    (out / "comparison.md").write_text("\n".join(md) + "\n")
    curves(runs, out / "curves.png")
    print("\n".join(md))
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
