"""The paper's course of learning from run folders of ``algo=paper`` (docs/paper.md):
what Sato, Nakamura & Ishii (2002) report for their one run, measured on each of ours.

    python experiments/paper_report.py multirun/paper/ten_seeds --out docs/paper/ten_seeds \\
        --draw-seed 0

Per run (``episodes.csv`` and ``summary.json``; nothing is re-trained; a milestone is the
number of episodes trained when it is first seen, as ``summary.json``'s
``episodes_to_walk`` counts them): the first episode that **runs in place** (an episode that lasts its whole length without a fall and covers
less than ``--in-place-m`` of ground: the body stands or steps on the spot), the first
**walk** (the first walk test passed), the walk tests passed after it (how "rather
unstable" the learning is: a stable learner keeps passing them), how many times the
running mean distance (``--window``) falls below half of its best so far after the first
walk (**collapses**), the whole episodes without a fall and the distance they cover, the
mean episode length over the first and the last 1000 episodes, the result's and the final
gains beside the paper's learned gains in this model's scale (``PAPER_GAINS``).

Figures, as the paper's: ``fig4_learning.png`` (return, distance walked and episode
length per episode: the median and the range across runs of each ``--window``-episode
mean, and the run of ``--draw-seed`` per episode) and ``fig5_gait_<stage>.png`` (stick
figures of a noise-free 5 s run of the drawn seed's gains before learning, at its first
run in place and at the end). Writes ``paper_report.md`` and ``paper_report.json`` into
``--out``; the last stdout line is the JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
from pathlib import Path

import numpy as np

from cpgrl import runs
from cpgrl.recipes.runfolder import dumps
from cpgrl.recipes.summarize import runs_in


def model_scale(paper_a) -> tuple[float, ...]:
    """Gains quoted by the 2002 paper in this model's form (docs/spec/taga_biped.md section
    4): ten times the paper's numbers, a5 with the opposite sign (the paper quotes Taga's
    a5 as +0.30, this model's form has -3.0)."""
    return tuple(round(10.0 * a * (-1.0 if i == 4 else 1.0), 6) for i, a in enumerate(paper_a))


# the paper's learned gains a = (1.00, -0.31, 1.00, 0.65, 0.11, 0.25, 1.00, 0.49)
PAPER_GAINS = model_scale((1.00, -0.31, 1.00, 0.65, 0.11, 0.25, 1.00, 0.49))
GAIN_KEYS = tuple(f"a{i}" for i in range(1, 9))


def course(episodes: dict[str, np.ndarray], episode_s: float, in_place_m: float = 1.0,
           window: int = 100) -> dict:  # fmt: skip
    """The paper's milestones in one run's episodes (columns as float arrays)."""
    n = len(episodes["episode"])
    full = episodes["episode_length_s"] >= episode_s - 1e-6
    whole = full & (episodes["fell"] == 0)
    in_place = whole & (np.abs(episodes["distance_m"]) < in_place_m)
    walks = episodes.get("eval_walks", np.full(n, np.nan))
    tested = np.isfinite(walks)
    passed = tested & (walks == 1)

    def first(mask):  # the episodes trained up to and including the first one (summary.json's count)
        i = np.flatnonzero(mask)
        return None if len(i) == 0 else int(episodes["episode"][i[0]]) + 1

    first_walk = first(passed)
    after = None if first_walk is None else episodes["episode"] >= first_walk
    collapses = 0
    if first_walk is not None:
        from cpgrl.viz.curves import smooth

        d = smooth(episodes["distance_m"], window)
        best, low = -np.inf, False
        for i in np.flatnonzero(after):
            best = max(best, d[i])
            if not low and best > 0 and d[i] < 0.5 * best:
                collapses, low = collapses + 1, True
            elif low and d[i] >= 0.5 * best:
                low = False
    return {"episodes": n, "first_in_place": first(in_place), "first_whole_episode": first(whole),
            "first_walk": first_walk,
            "walk_tests_after_first_walk": None if after is None else {
                "passed": int((passed & after).sum()), "of": int((tested & after).sum())},
            "collapses_after_first_walk": collapses if first_walk is not None else None,
            "whole_episodes": int(whole.sum()),
            "whole_episode_distance_m": ([float(episodes["distance_m"][whole].min()),
                                          float(episodes["distance_m"][whole].max())]
                                         if whole.any() else None),
            "length_first_1000_s": float(np.mean(episodes["episode_length_s"][:1000])),
            "length_last_1000_s": float(np.mean(episodes["episode_length_s"][-1000:])),
            "final_distance_mean_m": float(np.mean(episodes["distance_m"][-window:]))}  # fmt: skip


def gains_run_by(episodes: dict[str, np.ndarray], count: int, start: list[float]) -> list[float]:
    """The gains episode number ``count`` (1-based, as :func:`course` counts) ran with: a
    row's gains are written after that episode's update, so they are the previous row's,
    or ``start`` for the first episode."""
    row = count - 1
    return list(start) if row == 0 else [float(episodes[k][row - 1]) for k in GAIN_KEYS]


def read_run(run: Path, in_place_m: float, window: int) -> dict:
    from cpgrl.config import TrainRunConfig
    from cpgrl.cpg.feedback import FeedbackActor
    from cpgrl.viz.curves import read_episodes

    summary = runs.read_summary(run)
    cfg = runs.run_config(run, TrainRunConfig)
    ep = read_episodes(run / "episodes.csv")
    c = course(ep, cfg.env.episode_s, in_place_m, window)
    i = c["first_in_place"]
    start = FeedbackActor(cfg.actor).gains.detach().tolist()  # its seeded initial gains
    return {"run": str(run), "seed": summary.get("seed"), "config": cfg, "episodes_data": ep,
            **c, "start_gains": start,
            "in_place_gains": None if i is None else gains_run_by(ep, i, start),
            "result_gains": summary.get("result_gains"), "final_gains": summary.get("final_gains"),
            "result_episode": summary.get("result_episode")}  # fmt: skip


def fig4(rows: list[dict], draw: dict, path: Path, window: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cpgrl.viz.curves import smooth

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    n = max(r["episodes"] for r in rows)  # runs of different lengths: NaN past a run's end
    for ax, key, label in zip(axes, ("return", "distance_m", "episode_length_s"),
                              ("return", "distance walked (m)", "episode length (s)")):  # fmt: skip
        ax.plot(np.arange(1, draw["episodes"] + 1), draw["episodes_data"][key], color="0.7",
                lw=0.4, label=f"seed {draw['seed']}, per episode")  # fmt: skip
        m = np.full((len(rows), n), np.nan)
        for j, r in enumerate(rows):
            m[j, :r["episodes"]] = smooth(r["episodes_data"][key], window)
        x = np.arange(1, n + 1)
        ax.fill_between(x, np.nanmin(m, 0), np.nanmax(m, 0), color="tab:blue", alpha=0.2,
                        label=f"range over the seeds still running (mean of {window})")  # fmt: skip
        ax.plot(x, np.nanmedian(m, 0), color="tab:blue", lw=1.2, label="median over them")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("episode")
    axes[0].set_title("algo=paper: the course of learning (cf. Sato et al. 2002, Fig. 4)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig5(draw: dict, out: Path) -> dict:
    """Stick figures of the drawn run's gains before learning, at its first run in place
    and at the end (noise-free 5 s runs of its own world); returns each stage's gains."""
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
    from cpgrl.evaluate import rollout_controller
    from cpgrl.viz.gait import stick_figure

    cfg = draw["config"]
    stages = {"before": draw["start_gains"], "in_place": draw["in_place_gains"],
              "after": draw["final_gains"]}  # fmt: skip
    for name, g in stages.items():
        if g is None:
            (out / f"fig5_gait_{name}.png").unlink(missing_ok=True)  # no stale figure of it
            continue
        actor = FeedbackActor(ActorConfig(gains=g))
        traj = rollout_controller(cfg.env, cfg.cpg, actor, cfg.env.episode_s, seed=cfg.seed)
        stick_figure(traj, out / f"fig5_gait_{name}.png",
                     title=f"seed {draw['seed']}, {name.replace('_', ' ')}: gains "
                           f"{[round(x, 2) for x in g]}")  # fmt: skip
    return stages


def _med(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def markdown(rows: list[dict], window: int = 100) -> str:
    def g(v):
        return "-" if v is None else "(" + ", ".join(f"{x:.1f}" for x in v) + ")"

    lines = ["| seed | first run in place | first walk | walk tests passed after it | collapses | "
             "whole episodes without a fall (their distance, m) | mean episode length, first / "
             f"last 1000 episodes (s) | mean distance, last {window} episodes (m) | result gains | "
             "final gains |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        w = r["walk_tests_after_first_walk"]
        w = "-" if w is None else f"{w['passed']}/{w['of']}"
        lines.append(f"| {r['seed']} | {r['first_in_place'] if r['first_in_place'] is not None else 'never'} "
                     f"| {r['first_walk'] if r['first_walk'] is not None else 'never'} "
                     f"| {w} "
                     f"| {'-' if r['collapses_after_first_walk'] is None else r['collapses_after_first_walk']} "
                     f"| {r['whole_episodes']}" + ("" if r["whole_episode_distance_m"] is None else
                        " ({:.1f}-{:.1f})".format(*r["whole_episode_distance_m"])) +
                     f" | {r['length_first_1000_s']:.2f} / {r['length_last_1000_s']:.2f} "
                     f"| {r['final_distance_mean_m']:.2f} | {g(r['result_gains'])} | {g(r['final_gains'])} |")  # fmt: skip
    walked = sum(r["first_walk"] is not None for r in rows)
    lines += ["", f"Runs that walked (a walk test passed): {walked}/{len(rows)}; median first run "
              f"in place {_med([r['first_in_place'] for r in rows])}, median first walk (of those "
              f"that walked) {_med([r['first_walk'] for r in rows])}. The paper (one run): runs in "
              f"place after about 4000 episodes, walks after about 5800; its learned gains in this "
              f"model's scale {g(PAPER_GAINS)}."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("folders", nargs="+", type=Path, help="run folders (or folders of them)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--draw-seed", type=int, default=None, help="the run drawn per episode and "
                   "as stick figures (default: the lowest seed)")  # fmt: skip
    p.add_argument("--in-place-m", type=float, default=1.0)
    p.add_argument("--window", type=int, default=100)
    a = p.parse_args(argv)
    found = [run for f in a.folders for run in runs_in(f)]
    if not found:
        raise SystemExit(f"no run folders under {[str(f) for f in a.folders]}")
    rows = sorted((read_run(r, a.in_place_m, a.window) for r in found), key=lambda r: r["seed"])
    seeds = [r["seed"] for r in rows]
    draw_seed = seeds[0] if a.draw_seed is None else a.draw_seed
    if draw_seed not in seeds:
        raise SystemExit(f"--draw-seed {draw_seed}: no run of that seed (seeds {seeds})")
    draw = rows[seeds.index(draw_seed)]
    a.out.mkdir(parents=True, exist_ok=True)
    fig4(rows, draw, a.out / "fig4_learning.png", a.window)
    stages = fig5(draw, a.out)
    md = markdown(rows, a.window)
    (a.out / "paper_report.md").write_text(md)
    keep = [{k: v for k, v in r.items() if k not in ("config", "episodes_data")} for r in rows]
    res = {"runs": keep, "paper_gains": list(PAPER_GAINS), "draw_seed": draw_seed,
           "fig5_gains": stages, "in_place_m": a.in_place_m, "window": a.window,
           "control_interval_s": rows[0]["config"].env.control_dt,
           "env": dataclasses.asdict(rows[0]["config"].env)["backend"]}  # fmt: skip
    (a.out / "paper_report.json").write_text(json.dumps(res, indent=1))
    sys.stdout.write(md)
    print(dumps({k: v for k, v in res.items() if k != "runs"} | {"seeds": seeds}), flush=True)


if __name__ == "__main__":
    main()
