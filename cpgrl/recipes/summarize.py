"""Summarise training run folders (train.py, train_cmaes.py or train_ppo.py) as a Markdown table.

    python experiments/summarize.py multirun/train/<date> [more folders ...] [--json out.json]

Each argument is a run folder or a folder of run folders (a Hydra multirun). One row a
run: seed, episodes run, episodes and training wall seconds to the first passed walk
test (a PPO run's rows are its batches: its counts are the batch's where the walk test
first passed, wall seconds from the start, rollouts included), then for the result and the final controller (the evaluation protocol of
``cpgrl.evaluate``): whether it walks, its speed over the 30 s run and the largest hip
push it survives each way, the walk tests passed over the run's last 500 episodes, and the
episode at which the result settled (held for ``algo.settle_after`` walk tests: where a
run with ``algo.stop_when_settled=true``, the default, ends).
A run still in progress is read from its episodes.csv. Below the table: counts, medians
and ranges; the last stdout line is the same aggregate as one JSON object. ``--json``'s
rows also carry each run's whole wall and simulated seconds (``wall_s``, ``sim_s``); a
run that never walked has ``null`` for its seconds to a walk.

    python experiments/summarize.py <folders A ...> --versus <folders B ...>

also tests whether A's first walks come sooner than B's (:func:`rank_test`: the
Mann-Whitney U and a two-sided permutation p; a run that never walked ranks last), in
the aggregate as ``"versus"``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
from pathlib import Path

import numpy as np

from cpgrl import runs as runs_reader
from cpgrl.recipes.runfolder import dumps  # strict JSON: null for NaN


def runs_in(path: Path) -> list[Path]:
    if (path / "episodes.csv").is_file():
        return [path]
    return sorted(p.parent for p in path.glob("*/episodes.csv"))


def read_run(run: Path) -> dict:
    """One table row of the run folder ``run``, from its record (``cpgrl.runs.read_record``:
    the one reader of run folders, which compare.py's curves read too)."""
    rec = runs_reader.read_record(run)  # a damaged file: RunFolderError, naming it
    rows, summary = rec.rows, rec.summary

    def spent(i: int | None) -> tuple[float | None, float | None]:
        """Wall and simulated seconds up to row ``i`` (None: no such row)."""
        if i is None:
            return None, None
        sim = None if rec.sim_s is None else round(float(rec.sim_s[i]), 1)
        return round(float(rec.wall_s[i]), 1), sim

    # a run that never walked has no time to its walk (None), not its whole run's time
    at = spent(rec.first)
    whole = spent(len(rows) - 1) if rows else (0.0, None if rec.per_batch else 0.0)
    counts = {
        "episodes": int(rec.episodes[-1]) if rows else 0,
        "episodes_to_walk": rec.episodes_to_walk,
        "wall_s_to_walk": at[0], "sim_s_to_walk": at[1], "wall_s": whole[0], "sim_s": whole[1],
    }  # fmt: skip
    return {
        "run": run.name,
        "seed": summary.get("seed", ""),
        "method": rec.method,
        **counts,
        "frames": int(rows[-1]["frames"]) if rows and "frames" in rows[0] else None,
        # the last row's return: PPO's batch mean per episode, else the last episode's
        "last_return": float(rec.ret[-1]) if rows else None,
        "done": rec.done,
        "result": summary.get("result"),
        "final": summary.get("final"),
        "walk_tests_last_500": summary.get("walk_tests_last_500"),
        "settled_episode": (summary.get("settled") or {}).get("episode"),
    }


def _controller(ev: dict | None) -> str:
    """``walks, speed, +fwd/-back`` of one evaluated controller, or blanks."""
    if not ev:
        return " | | "
    speed = ev.get("speed_mps")
    push = f"+{ev['largest_push_forward_ns']:g} / -{ev['largest_push_backward_ns']:g}"
    return f"{'yes' if ev['walks'] else 'no'} | {'' if speed is None else f'{speed:.2f}'} | {push}"


def survives(ev: dict | None, ns: float) -> bool:
    return bool(ev) and ev["walks"] and min(ev["largest_push_forward_ns"],
                                            ev["largest_push_backward_ns"]) >= ns  # fmt: skip


def _span(xs: list) -> dict:
    if not xs:
        return {"median": None, "range": None}
    med = statistics.median(xs)
    return {"median": round(med, 3) if isinstance(med, float) else med, "range": [min(xs), max(xs)]}


def aggregate(runs: list[dict]) -> dict:
    walked = [r for r in runs if r["episodes_to_walk"]]
    last = [r["walk_tests_last_500"] for r in runs if r["walk_tests_last_500"]]
    return {
        "runs": len(runs), "walked": len(walked),
        "episodes_to_walk": _span([r["episodes_to_walk"] for r in walked]),
        "wall_s_to_walk": _span([r["wall_s_to_walk"] for r in walked]),
        **{f"{c}_walks": sum(bool(r[c] and r[c]["walks"]) for r in runs) for c in ("result", "final")},
        **{f"{c}_survives_60": sum(survives(r[c], 60) for r in runs) for c in ("result", "final")},
        "walk_test_pass_rate_last_500": _span([round(x["passed"] / x["of"], 3) for x in last if x["of"]]),
        "settled_episode": _span([r["settled_episode"] for r in runs if r["settled_episode"]]),
    }  # fmt: skip


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks from 1, ties given their mean rank (a value's last rank, minus half its ties)."""
    _, inv, counts = np.unique(x, return_inverse=True, return_counts=True)
    return (np.cumsum(counts) - (counts - 1) / 2)[inv]


def rank_test(a: list, b: list, n_perm: int = 200_000, seed: int = 0) -> dict:
    """Whether the episodes to the first walk ``a`` come sooner than ``b`` (None: never
    walked, ranked after every walk). ``u``: the pairs (x in a, y in b) with x < y, a tie
    counting one half, of ``pairs`` = len(a) len(b) (the Mann-Whitney U; ``pairs / 2``:
    no difference). ``p``: two-sided permutation p of the rank sum of ``a`` over every
    split of the pooled runs into groups of len(a) and len(b) (exact up to ``n_perm``
    splits, ten against ten included; else ``n_perm`` random ones, seeded)."""
    if not a or not b:
        raise ValueError("rank_test needs runs on both sides")
    x = np.array([math.inf if v is None else float(v) for v in [*a, *b]])
    n = len(a)
    u = float(sum((p < q) + 0.5 * (p == q) for p in x[:n] for q in x[n:]))
    r = _ranks(x)
    mean = n * (len(x) + 1) / 2
    obs = abs(r[:n].sum() - mean)
    if math.comb(len(x), n) <= n_perm:
        sums = np.array([r[list(c)].sum() for c in itertools.combinations(range(len(x)), n)])
        exact = True
    else:
        rng = np.random.default_rng(seed)
        sums = np.array([r[rng.permutation(len(x))[:n]].sum() for _ in range(n_perm)])
        exact = False
    p = float(np.mean(np.abs(sums - mean) >= obs - 1e-9))
    return {"u": u, "pairs": n * (len(x) - n), "p": round(p, 4), "exact": exact}


def main(argv: list[str] | None = None) -> dict:
    try:
        return _main(argv)
    except runs_reader.RunFolderError as err:  # a damaged run file: one line, naming it
        raise SystemExit(f"summarize.py: {err}") from None


def _main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="run folders or folders of run folders")
    ap.add_argument("--json", help="also write the rows and the aggregate to this file")
    ap.add_argument("--versus", nargs="+", metavar="FOLDER",
                    help="run folders to test the first walks against (rank_test)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.json:  # never over a run's own files
        from cpgrl.recipes.runfolder import recipe_of, whose

        held = recipe_of(Path(args.json).parent)
        if held is not None:
            raise SystemExit(f"summarize.py: --json {args.json} is in a folder that holds {whose(held)}: "
                             "write it elsewhere")  # fmt: skip
    found = [r for a in args.folders for r in runs_in(Path(a))]
    if not found:
        raise SystemExit(f"no run folders (with episodes.csv) under {args.folders}")
    others = [r for a in args.versus or [] for r in runs_in(Path(a))]
    if args.versus and not others:
        raise SystemExit(f"no run folders (with episodes.csv) under --versus {args.versus}")
    runs = [read_run(r) for r in found]
    print("| run | seed | episodes | first walk (episodes) | wall s to it | result walks | "
          "result speed (m/s) | result pushes (N s) | final walks | final speed (m/s) | "
          "final pushes (N s) | walk tests passed, last 500 episodes | settled (episode) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        to_walk = r["episodes_to_walk"] or ("not yet" if not r["done"] else "no")
        last = r["walk_tests_last_500"]
        last = f"{last['passed']}/{last['of']}" if last else ""
        print(f"| {r['run']} | {r['seed']} | {r['episodes']}{'' if r['done'] else ' (running)'} | "
              f"{to_walk} | {r['wall_s_to_walk'] if r['episodes_to_walk'] else ''} | "
              f"{_controller(r['result'])} | {_controller(r['final'])} | "
              f"{last} | {r['settled_episode'] or ''} |")  # fmt: skip
    agg = aggregate(runs)
    e, w = agg["episodes_to_walk"], agg["wall_s_to_walk"]
    print(f"\n{agg['walked']}/{agg['runs']} walked; episodes to the first walk: median "
          f"{e['median']}, range {e['range']}; wall s: median {w['median']}, range {w['range']}; "
          f"result walks {agg['result_walks']}/{agg['runs']}, survives +-60 N s "
          f"{agg['result_survives_60']}/{agg['runs']}; final walks {agg['final_walks']}/"
          f"{agg['runs']}, survives +-60 N s {agg['final_survives_60']}/{agg['runs']}")  # fmt: skip
    if others:
        theirs = [read_run(r) for r in others]
        if not all(r["done"] for r in runs + theirs):
            raise SystemExit("--versus: a run is still in progress (its first walk may come)")
        agg["versus"] = rank_test([r["episodes_to_walk"] for r in runs],
                                  [r["episodes_to_walk"] for r in theirs])  # fmt: skip
        t = agg["versus"]
        print(f"first walks against {len(theirs)} runs of --versus: U = {t['u']:g} of "
              f"{t['pairs']} pairs sooner ({t['pairs'] / 2:g}: no difference), two-sided "
              f"permutation p = {t['p']:.2f} ({'exact' if t['exact'] else 'sampled'})")  # fmt: skip
    if args.json:
        Path(args.json).write_text(dumps({"runs": runs, "aggregate": agg}, indent=1))
    print(dumps(agg))
    return agg


if __name__ == "__main__":
    main()
