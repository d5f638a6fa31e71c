"""The robust-walk benchmark's table and figure (docs/protocol.md).

    python experiments/benchmark.py --method cpg_actor_critic multirun/bench/cpg_actor_critic \\
        --method cmaes multirun/bench/cmaes --out docs/benchmark

Each ``--method NAME FOLDER...`` names a method and its run folders (a folder of run
folders, such as a Hydra multirun, counts as all of them). For every run the report set
runs on each result it recorded at a budget mark (``report.json`` in the run folder,
reused while nothing changed; ``--backend`` re-runs them on another physics backend), and
the table gives per method: the runs that reached a robust walker within the budget
(at some mark) with a 95 % Wilson interval, the runs whose last mark's result is one, the median budget to a robust walk with a bootstrap 95 % interval, the ratio
of medians to the baseline (``--baseline``; default: the method with the smallest median)
and the probability that a run needs less budget than one of the baseline's, each with
its interval; the simulated seconds spent (training, evaluation, total), and Taga's
hand-tuned gains under the report set as the reference row. A second table gives each
method's success fraction at every budget mark with its interval, and the median wall
time of one run (``summary.json``'s ``wall_s``). Writes ``benchmark.md``,
``benchmark.json`` and ``success_vs_budget.png`` (success fraction against total
simulated seconds, one line per method, with its interval) into ``--out``; the last
stdout line is the JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
from pathlib import Path

from cpgrl import runs
from cpgrl.benchmark import budget_to_robust, method_stats, report_run, versus
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import ProtocolConfig
from cpgrl.recipes.runfolder import dumps
from cpgrl.recipes.summarize import runs_in


def taga_row(protocol: ProtocolConfig, criterion: WalkCriterion, backend: str,
             trial_set: str = "report") -> dict:  # fmt: skip
    """The report set (or ``trial_set``) on Taga's hand-tuned gains (the reference row; no
    budget)."""
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
    from cpgrl.cpg.network import CPGConfig
    from cpgrl.envs.virtual import VirtualEnvConfig
    from cpgrl.protocol import controller_trials

    env = dataclasses.replace(VirtualEnvConfig(), backend=backend)
    r = controller_trials(env, CPGConfig(), FeedbackActor(ActorConfig(preset="taga")), protocol,
                          criterion, trial_set)  # fmt: skip
    return {k: v for k, v in r.items() if k != "per_trial"}


def _s(x) -> str:
    return "beyond" if x is None else f"{x:,.0f}"


def table(methods: dict[str, list[Path]], baseline: str | None = None, backend: str | None = None,
          protocol: ProtocolConfig | None = None, trial_set: str = "report") -> dict:  # fmt: skip
    protocol = protocol or ProtocolConfig()
    criterion = WalkCriterion()
    marks = protocol.budgets_s()
    rows, budgets = {}, {}
    for name, folders in methods.items():
        folders_ = [run for f in folders for run in runs_in(f)]
        pairs = sorted(((report_run(run, protocol, criterion, backend, trial_set),
                         runs.read_summary(run).get("wall_s")) for run in folders_),
                       key=lambda p: p[0]["seed"])  # in seed order: budget_to_robust_s[i]  # fmt: skip
        reports, walls = [p[0] for p in pairs], [p[1] for p in pairs]
        if not reports:
            raise SystemExit(f"--method {name}: no run folders under {[str(f) for f in folders]}")
        b = [budget_to_robust(r) for r in reports]
        budgets[name] = b
        # what each run had spent when its last mark was recorded (a run that stopped
        # sooner: all it spent), the same however the run ended
        spent = [{"train_sim_s": r["marks"][-1]["train_s"], "eval_sim_s": r["marks"][-1]["eval_s"],
                  "total_sim_s": r["marks"][-1]["train_s"] + r["marks"][-1]["eval_s"],
                  "episodes": r["marks"][-1]["episodes"]} for r in reports]  # fmt: skip
        rows[name] = {**method_stats(b, marks),
                      "seeds": sorted(r["seed"] for r in reports),
                      "backends": sorted({r["backend"] for r in reports}),
                      "final_fraction_median": statistics.median(r["marks"][-1]["fraction"] for r in reports),
                      "robust_at_last_mark": sum(r["marks"][-1]["robust"] for r in reports),
                      **{f"{k}_median": statistics.median(s[k] for s in spent)
                         for k in ("train_sim_s", "eval_sim_s", "total_sim_s", "episodes")},
                      "wall_s_median": (statistics.median(w for w in walls if w is not None)
                                        if any(w is not None for w in walls) else None),
                      # the runs' budgets to a robust walk, in the order of "seeds"
                      "budget_to_robust_s": [None if math.isinf(x) else x for x in b]}  # fmt: skip
    finite = {n: r["median_budget_s"] for n, r in rows.items()}
    if baseline is None:
        baseline = min(finite, key=lambda n: math.inf if finite[n] is None else finite[n])
    if baseline not in rows:
        raise SystemExit(f"--baseline {baseline!r} is not one of the methods {sorted(rows)}")
    for name in rows:
        rows[name]["versus_baseline"] = (None if name == baseline else
                                         versus(budgets[name], budgets[baseline], marks))  # fmt: skip
    be = backend or (rows[next(iter(rows))]["backends"][0])
    return {"protocol": dataclasses.asdict(protocol), "criterion": dataclasses.asdict(criterion),
            "baseline": baseline, "methods": rows, "taga": taga_row(protocol, criterion, be, trial_set),
            "backend": be}  # fmt: skip


def markdown(res: dict) -> str:
    base = res["baseline"]
    lines = ["| method | runs (seeds) | a robust walker within the budget [95 % CI] | robust at the "
             "last mark | median budget to a robust walk, s [95 % CI] | median ratio to " + base +
             " [95 % CI] | P(less budget than " + base + ") [95 % CI] | simulated s spent at the last mark: train / "
             "eval / total (medians) |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in res["methods"].items():
        seeds = r["seeds"]
        v = r["versus_baseline"]
        if v is None:
            ratio = "-"
        elif v["median_ratio"] is None:
            ratio = "beyond the budget"
        else:
            ci = v["median_ratio_ci"]
            ratio = f"{v['median_ratio']:.2f} " + (
                "[not estimable: a resampled median lies beyond the budget]" if ci is None
                else f"[{ci[0]:.2f}, {ci[1]:.2f}]")  # fmt: skip
        p = "-" if v is None else (f"{v['p_less_budget']:.2f} [{v['p_less_budget_ci'][0]:.2f}, "
                                   f"{v['p_less_budget_ci'][1]:.2f}]")  # fmt: skip
        lo, hi = r["median_budget_ci"]
        lines.append(
            f"| {name} | {r['runs']} ({seeds[0]}-{seeds[-1]}) | {r['robust']}/{r['runs']} "
            f"[{r['success_ci'][0]:.2f}, {r['success_ci'][1]:.2f}] | {r['robust_at_last_mark']}/{r['runs']} "
            f"| {_s(r['median_budget_s'])} "
            f"[{_s(lo)}, {_s(hi)}] | {ratio} | {p} | {r['train_sim_s_median']:,.0f} / "
            f"{r['eval_sim_s_median']:,.0f} / {r['total_sim_s_median']:,.0f} |")  # fmt: skip
    marks = [c["budget_s"] for c in next(iter(res["methods"].values()))["curve"]]
    lines += ["", "A robust walker by each budget mark (total simulated seconds), with its 95 % "
              "bootstrap interval (rliable), and the median wall time of one run (its machine's "
              "load included):", "",
              "| method | " + " | ".join(f"{m:,.0f} s" for m in marks) + " | wall per run, s |",
              "|---|" + "---|" * (len(marks) + 1)]  # fmt: skip
    for name, r in res["methods"].items():
        cells = [f"{c['success']:.2f} [{c['ci'][0]:.2f}, {c['ci'][1]:.2f}]" for c in r["curve"]]
        wall = "-" if r.get("wall_s_median") is None else f"{r['wall_s_median']:,.0f}"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {wall} |")
    t = res["taga"]
    if res.get("trial_set", "report") != "report":
        lines.insert(0, f"Judged on the {res['trial_set']} set (a tuning screen), not the report "
                        "set.\n")  # fmt: skip
    lines.append(f"\nReference: Taga's hand-tuned gains pass {t['passed']}/{t['trials']} {t['set']} "
                 f"trials ({t['fraction']:.2f}; robust: {t['robust']}); the largest push survived "
                 f"at every phase: +{t['largest_push_every_phase_forward_ns']:g} / "
                 f"-{t['largest_push_every_phase_backward_ns']:g} N s. Backend: {res['backend']}. "
                 "\"beyond\": past the last budget mark.")  # fmt: skip
    return "\n".join(lines) + "\n"


def figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, r in res["methods"].items():
        x = [c["budget_s"] for c in r["curve"]]
        y = [c["success"] for c in r["curve"]]
        ax.plot(x, y, marker="o", label=f"{name} ({r['runs']} runs)")
        ax.fill_between(x, [c["ci"][0] for c in r["curve"]], [c["ci"][1] for c in r["curve"]],
                        alpha=0.2)  # fmt: skip
    ax.set_xscale("log")
    ax.set_xlabel("total simulated seconds (training + evaluation)")
    ax.set_ylabel("fraction of runs with a robust walker")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("robust walk (report set) against budget, 95 % bootstrap intervals", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--method", nargs="+", action="append", required=True,
                   metavar=("NAME", "FOLDER"), help="a method's name and its run folders")  # fmt: skip
    p.add_argument("--baseline", default=None)
    p.add_argument("--backend", default=None, choices=("native", "bullet"))
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--trial-set", default="report", choices=("report", "selection"),
                   help="selection: judge each mark's result on the selection set (a tuning "
                        "screen's table; the report set is for the benchmark's tables only)")  # fmt: skip
    p.add_argument("--marks", type=int, nargs="+", default=None, metavar="EPISODES",
                   help="budget marks in episodes of simulated time (default: the benchmark's, "
                        "protocol.budgets_episodes); runs are read at these marks, and a run's own "
                        "marks must begin with them: --marks 250 500 1000 2000 3000 6000 12000 "
                        "reads algo=paper's runs at the paper's budget")  # fmt: skip
    a = p.parse_args(argv)
    protocol = ProtocolConfig() if a.marks is None else ProtocolConfig(budgets_episodes=a.marks)
    methods = {}
    for spec in a.method:
        if len(spec) < 2:
            p.error(f"--method {spec[0]}: give the method's run folders after its name")
        methods[spec[0]] = [Path(f) for f in spec[1:]]
    res = table(methods, a.baseline, a.backend, protocol=protocol, trial_set=a.trial_set)
    res["trial_set"] = a.trial_set
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "benchmark.md").write_text(markdown(res))
    (a.out / "benchmark.json").write_text(json.dumps(res, indent=1))
    figure(res, a.out / "success_vs_budget.png")
    sys.stdout.write(markdown(res))
    print(dumps({k: v for k, v in res.items() if k != "protocol"}), flush=True)


if __name__ == "__main__":
    main()
