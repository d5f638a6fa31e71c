"""The benchmark's report (docs/protocol.md): the report set on every result a run
recorded at its budget marks, and the statistics of a table.

* :func:`report_run` runs the report set (:func:`cpgrl.protocol.run_trials`) on each
  distinct controller of a run's ``anytime`` records and writes ``report.json`` beside
  its summary (read back while the protocol, the criterion and the run are unchanged).
* :func:`budget_to_robust`: the first budget mark whose recorded result is a robust
  walker (``inf``: none).
* :func:`method_stats`, :func:`versus`: success fractions (runs that reached a robust
  walker at some mark within the budget) with Wilson intervals
  (``scipy.stats.binomtest``), success against budget and the median budget with
  bootstrap intervals (``rliable``'s stratified bootstrap, which here has one task), the
  ratio of two medians (``scipy.stats.bootstrap``, two independent samples) and the
  probability that one method needs less budget than another (``rliable``'s
  ``probability_of_improvement`` with its bootstrap interval).

A run that never reaches a robust walker has budget ``inf``; for the bootstrap it is
replaced by a value past the last mark (:data:`NEVER`), so a median or an interval end at
that value reads "beyond the budget".
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from cpgrl.gait import WalkCriterion
from cpgrl.protocol import ProtocolConfig, run_trials

REPORT_FILE = "report.json"
PPO_METHODS = ("ppo_torque", "ppo_virtual", "cpg_ppo")  # read through their policy.pt
NEVER = 2.0  # a run with no robust result: this many times the last mark, for the bootstrap
REPS = 5000  # bootstrap resamples


def _needs_stats():
    try:
        import scipy.stats  # noqa: F401
        from rliable import library, metrics  # noqa: F401
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError("the benchmark's statistics need rliable and scipy: pip install "
                          "'cpgrl[stats]' (or pip install rliable scipy)") from e  # fmt: skip


# ---------------------------------------------------------------- one run
def report_run(run: str | Path, protocol: ProtocolConfig | None = None,
               criterion: WalkCriterion | None = None, backend: str | None = None,
               trial_set: str = "report") -> dict:  # fmt: skip
    """The report set on each budget mark's result of the run folder ``run`` (its own
    world: env and CPG config; ``backend`` overrides its physics backend). Writes and
    returns ``report.json``: ``{"run", "method", "variant", "seed", "backend",
    "protocol", "criterion", "budget", "marks": [...]}``, each mark with the ledger's
    row and the report's numbers (``walks``, ``fraction``, ``robust``, ...).

    ``trial_set="selection"``: the selection set instead (``selection.json``), what a
    tuning screen judges by: the protocol keeps the report set for the tables."""
    import cpgrl.config
    from cpgrl import runs
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, make_actor_module
    from cpgrl.evaluate import controller_env_factory

    run = Path(run)
    protocol = protocol or ProtocolConfig()
    criterion = criterion or WalkCriterion()
    summary = runs.read_summary(run)
    if "anytime" not in summary:
        raise runs.RunFolderError(f"{run}: no budget marks in summary.json (a run from before "
                                  "the benchmark protocol, or not a CPG-controller run)")  # fmt: skip
    method = summary.get("method", "?")
    ppo = method in PPO_METHODS
    schema = "PPORunConfig" if ppo else runs.SCHEMAS.get(method)
    if schema is None:
        raise runs.RunFolderError(f"{run}: method {method!r} has no benchmark reader")
    saved = runs.run_config(run, getattr(cpgrl.config, schema))
    check_run_protocol(run, saved.protocol, protocol)
    env = saved.env if backend is None else dataclasses.replace(saved.env, backend=backend)
    if trial_set not in ("report", "selection"):
        raise ValueError(f"trial_set must be 'report' or 'selection', got {trial_set!r}")
    anytime = summary["anytime"][:len(protocol.budgets_s())]  # a longer run: the benchmark's marks
    key = {"protocol": dataclasses.asdict(protocol), "criterion": dataclasses.asdict(criterion),
           "backend": env.backend, "anytime": anytime}  # fmt: skip
    if trial_set != "report":
        key["trial_set"] = trial_set
    path = run / (REPORT_FILE if trial_set == "report" else f"{trial_set}.json")
    if path.is_file():
        try:
            old = json.loads(path.read_text())
            if old.get("key") == key:
                return old
        except (OSError, json.JSONDecodeError):
            pass  # a damaged report is run again
    if ppo:  # a mark names a policy snapshot in policy.pt
        from cpgrl.baselines.ppo import load_result_policies, policy_env_factory

        policies = load_result_policies(run, env)

        def tag_of(c) -> str:
            if c["policy"] not in policies:
                raise runs.RunFolderError(f"{run}/policy.pt holds no result {c['policy']!r}, "
                                          "which a budget mark of its summary names")  # fmt: skip
            return c["policy"]

        def trials_of(c) -> dict:
            p = policies[c["policy"]]
            return run_trials(policy_env_factory(p), p.actor, protocol, criterion, trial_set)
    else:  # a mark holds the gains (and W_act) themselves
        make_env = controller_env_factory(env, saved.cpg)

        def tag_of(c) -> str:
            return json.dumps([c["gains"], c["w_act"]])

        def trials_of(c) -> dict:
            actor = FeedbackActor(ActorConfig(gains=c["gains"], w_act=c["w_act"]))
            return run_trials(make_env, make_actor_module(actor), protocol, criterion, trial_set)
    cache: dict[str, dict] = {}
    marks = []
    for row in anytime:
        c = row["controller"]
        rep = None
        if c is not None:
            tag = tag_of(c)
            if tag not in cache:
                r = trials_of(c)
                cache[tag] = {k: v for k, v in r.items() if k != "per_trial"} | {
                    "failed": [t for t in r["per_trial"] if not t["passed"]]}
            rep = cache[tag]
        marks.append({**{k: v for k, v in row.items() if k != "controller"},
                      "controller_episode": None if c is None else c["episode"],
                      "walks": bool(rep and rep["walks"]), "robust": bool(rep and rep["robust"]),
                      "fraction": 0.0 if rep is None else rep["fraction"], "report": rep})  # fmt: skip
    out = {"run": str(run), "method": method, "variant": summary.get("variant"),
           "seed": summary.get("seed"), "backend": env.backend, "budget": summary.get("budget"),
           "marks": marks, "key": key}  # fmt: skip
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(path)
    return out


def check_run_protocol(run, used: ProtocolConfig, benchmark: ProtocolConfig) -> None:
    """A run is reported only if it picked its result on the benchmark's selection set
    (never on its report set) and recorded it at the benchmark's marks. A run whose marks
    go on past the benchmark's last (``algo=paper`` at the paper's budget) is read at the
    benchmark's marks only: up to there it is the same run (the marks only end a run)."""
    from cpgrl.runs import RunFolderError

    if used.selection.stream == benchmark.report.stream:
        raise RunFolderError(f"{run}: its selection set was drawn from the report set's stream "
                             f"({used.selection.stream}): it saw the report set, it cannot be reported")  # fmt: skip
    if dataclasses.asdict(used.selection) != dataclasses.asdict(benchmark.selection):
        raise RunFolderError(f"{run}: its selection set {dataclasses.asdict(used.selection)} is not "
                             f"the benchmark's {dataclasses.asdict(benchmark.selection)}")  # fmt: skip
    n = len(benchmark.budgets_s())
    if used.budgets_s()[:n] != benchmark.budgets_s():
        raise RunFolderError(f"{run}: its budget marks {used.budgets_s()} do not begin with the "
                             f"benchmark's {benchmark.budgets_s()}")  # fmt: skip


def budget_to_robust(report: dict) -> float:
    """The first budget mark (s) whose recorded result is a robust walker; inf: none."""
    for m in report["marks"]:
        if m["robust"]:
            return float(m["budget_s"])
    return math.inf


# ---------------------------------------------------------------- statistics
def wilson(k: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson interval of a fraction k / n (scipy.stats.binomtest)."""
    from scipy.stats import binomtest

    if n == 0:
        return (0.0, 1.0)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _finite(b: np.ndarray, last: float) -> np.ndarray:
    return np.where(np.isinf(b), NEVER * last, b)


def _shown(x: float, last: float) -> float | None:
    """A bootstrap value back in seconds; None where it lies beyond the budget."""
    return None if x > last * (1 + 1e-9) else float(x)


def method_stats(budgets: list[float], marks_s: list[float], seed: int = 0) -> dict:
    """One method's row: ``budgets`` its runs' budgets to a robust walk (inf: never)."""
    _needs_stats()
    from rliable import library as rly

    b = np.asarray(budgets, dtype=float)
    n, last = len(b), float(marks_s[-1])
    k = int(np.isfinite(b).sum())
    x = _finite(b, last)[:, None]  # (runs, 1 task)
    np.random.seed(seed)  # rliable draws from numpy's global generator
    med, med_ci = rly.get_interval_estimates({"m": x}, lambda s: np.array([np.median(s)]), reps=REPS)
    curve = []
    for mark in marks_s:
        np.random.seed(seed)  # each mark's own draw: the same runs give the same interval
        pt, ci = rly.get_interval_estimates({"m": x}, lambda s, m=mark: np.array([np.mean(s <= m)]),
                                            reps=REPS)  # fmt: skip
        curve.append({"budget_s": mark, "success": float(pt["m"][0]),
                      "ci": [float(ci["m"][0, 0]), float(ci["m"][1, 0])]})  # fmt: skip
    return {"runs": n, "robust": k, "success": k / n if n else 0.0, "success_ci": list(wilson(k, n)),
            "median_budget_s": _shown(float(med["m"][0]), last),
            "median_budget_ci": [_shown(float(med_ci["m"][0, 0]), last),
                                 _shown(float(med_ci["m"][1, 0]), last)],
            "curve": curve}  # fmt: skip


def versus(a: list[float], b: list[float], marks_s: list[float], seed: int = 0) -> dict:
    """Method A against method B: the ratio of their median budgets with a bootstrap
    interval (``scipy.stats.bootstrap``; None where a median lies beyond the budget), and
    the probability that a run of A needs less budget than a run of B (``rliable``; ties,
    such as two runs that never succeed, count one half)."""
    _needs_stats()
    from rliable import library as rly
    from rliable import metrics
    from scipy.stats import bootstrap

    last = float(marks_s[-1])
    xa, xb = _finite(np.asarray(a, float), last), _finite(np.asarray(b, float), last)
    ratio = float(np.median(xa) / np.median(xb))
    if min(len(xa), len(xb)) < 2:
        raise ValueError("comparing two methods needs at least two runs of each, got "
                         f"{len(xa)} and {len(xb)}")  # fmt: skip
    def ratio_of_medians(u, v, axis=-1):
        mu, mv = np.median(u, axis=axis), np.median(v, axis=axis)
        return np.where((mu > last) | (mv > last), np.nan, mu / mv)  # beyond: no ratio

    res = bootstrap((xa, xb), ratio_of_medians, n_resamples=REPS, method="percentile",
                    random_state=seed, vectorized=True)  # fmt: skip
    ratio_ci = [float(res.confidence_interval.low), float(res.confidence_interval.high)]
    np.random.seed(seed)
    pt, ci = rly.get_interval_estimates({"ab": (-xa[:, None], -xb[:, None])},
                                        metrics.probability_of_improvement, reps=REPS)  # fmt: skip
    beyond = max(np.median(xa), np.median(xb)) > last
    return {"median_ratio": None if beyond else ratio,
            # None where some resampled median lies beyond the budget (the ratio's interval
            # would then depend on how a run that never succeeds is counted)
            "median_ratio_ci": None if beyond or not all(map(math.isfinite, ratio_ci)) else ratio_ci,
            "p_less_budget": float(np.ravel(pt["ab"])[0]),
            "p_less_budget_ci": [float(v) for v in np.ravel(ci["ab"])]}  # fmt: skip
