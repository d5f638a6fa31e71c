"""The robust-walk benchmark (docs/protocol.md): what a result is, how a method may pick
it, what it costs, and how it is reported.

* The **walk test** (:class:`cpgrl.gait.WalkCriterion`): a noise-free 30 s run from the
  reference start, judged over its last 10 s.
* A **trial** is the walk test again, perturbed: from a perturbed start state (the four
  angles and their rates, :func:`cpgrl.envs.body.perturbed_start`), or from the reference
  start with one hip push (+-20, +-40, +-60 N s over 0.1 s) at a phase of the
  controller's own stride. A trial passes when the perturbed run passes the walk test:
  walking again in its last 10 s, not merely upright.
* A **trial set** is ``K`` start states and ``P`` push phases, drawn from a seeded stream
  of its own. The *selection set* is what a method may use to pick its result (and pays
  for, in simulated seconds); the *report set* is what tables report, and no method ever
  sees it. The two are disjoint.
* A controller is a **robust walker** when it passes the walk test and at least
  ``robust_fraction`` of the report set's trials.
* The **budget** is every simulated second a method consumes (:class:`Ledger`): its
  training episodes and every evaluation it runs while training. At each of the
  ``budgets_episodes`` marks (in 5 s episodes' worth) the method's current result is
  recorded before the spending that crosses the mark; the report set runs on each
  recorded result afterwards.

Every trial of a set is one sub-env of one batched rollout.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cpgrl.envs.body import perturbed_start
from cpgrl.envs.perturbations import Perturbation, push
from cpgrl.evaluate import (
    controller_env_factory,
    largest_survived,
    rollout_policy,
    trajectory_metrics,
)
from cpgrl.gait import WalkCriterion, touchdown_indices
from cpgrl.validation import check_float, check_int

# the root of the protocol's random streams: a trial set's stream is (ROOT, its stream)
ROOT = 33_2026
SETS = ("selection", "report")


@dataclass
class TrialSetConfig:
    """Args:
    starts: perturbed start states (K).
    phases: push phases over one stride (P); each phase gets every push.
    stream: the set's own random stream (two sets must not share one).
    """

    starts: int = 4
    phases: int = 4
    stream: int = 1

    def __post_init__(self):
        check_int("protocol.<set>.starts", self.starts, 0, 1000)
        check_int("protocol.<set>.phases", self.phases, 0, 1000)
        check_int("protocol.<set>.stream", self.stream, 0)


@dataclass
class ProtocolConfig:
    """The benchmark's fixed choices (docs/protocol.md says why each).

    Args:
        push_impulses_ns: push sizes (N s), each tried forward and backward.
        push_duration_s: each push's duration (s).
        push_after_s: pushes start one stride phase after the first right touchdown at
            or after this time of the unperturbed walk test (s).
        start_angle_rad, start_rate_radps: a perturbed start moves each of the four
            angles by U(-a, a) and sets each angular rate to U(-b, b).
        selection, report: the two trial sets.
        robust_fraction: a robust walker passes at least this fraction of the report
            set's trials (and the walk test).
        budget_episode_s: the unit of the budget marks (s of simulated time: one
            training episode).
        budgets_episodes: the budget marks, in that unit, at which each method's result
            is recorded; a run stops at the last.
    """

    push_impulses_ns: list[float] = field(default_factory=lambda: [20.0, 40.0, 60.0])
    push_duration_s: float = 0.1
    push_after_s: float = 10.0
    start_angle_rad: float = 0.05
    start_rate_radps: float = 0.5
    selection: TrialSetConfig = field(default_factory=lambda: TrialSetConfig(4, 4, 1))
    report: TrialSetConfig = field(default_factory=lambda: TrialSetConfig(8, 8, 2))
    robust_fraction: float = 0.75
    budget_episode_s: float = 5.0
    budgets_episodes: list[int] = field(default_factory=lambda: [250, 500, 1000, 2000, 3000])

    def __post_init__(self):
        for name in SETS:
            v = getattr(self, name)
            if isinstance(v, dict):
                setattr(self, name, TrialSetConfig(**v))
        for k, j in enumerate(self.push_impulses_ns):
            check_float(f"protocol.push_impulses_ns[{k}]", j, 0.0, lo_open=True)
        check_float("protocol.push_duration_s", self.push_duration_s, 0.0, 1.0, lo_open=True)
        check_float("protocol.push_after_s", self.push_after_s, 0.0)
        check_float("protocol.start_angle_rad", self.start_angle_rad, 0.0, 0.3)
        check_float("protocol.start_rate_radps", self.start_rate_radps, 0.0, 5.0)
        check_float("protocol.robust_fraction", self.robust_fraction, 0.0, 1.0)
        check_float("protocol.budget_episode_s", self.budget_episode_s, 0.0, lo_open=True)
        if not self.budgets_episodes or sorted(set(self.budgets_episodes)) != list(self.budgets_episodes):
            raise ValueError("protocol.budgets_episodes must be increasing and non-empty, got "
                             f"{self.budgets_episodes}")  # fmt: skip
        for k, b in enumerate(self.budgets_episodes):
            check_int(f"protocol.budgets_episodes[{k}]", b, 1)
        if self.selection.stream == self.report.stream:
            raise ValueError("protocol.selection.stream and protocol.report.stream must differ "
                             f"(both {self.report.stream}): the two sets would coincide")  # fmt: skip

    def budgets_s(self) -> list[float]:
        """The budget marks in simulated seconds."""
        return [b * self.budget_episode_s for b in self.budgets_episodes]

    def impulses(self) -> list[float]:
        """The signed pushes of each phase: +20, -20, +40, -40, ..."""
        return [s * j for j in self.push_impulses_ns for s in (1.0, -1.0)]


@dataclass(frozen=True)
class TrialSet:
    """One drawn trial set: ``starts`` ``(K, 8)`` (four angle offsets, four rates) and
    ``phases`` ``(P,)`` in [0, 1), the pushes ``impulses`` at each phase."""

    name: str
    starts: np.ndarray
    phases: np.ndarray
    impulses: tuple[float, ...]

    @property
    def size(self) -> int:
        return len(self.starts) + len(self.phases) * len(self.impulses)


def trial_set(protocol: ProtocolConfig, name: str) -> TrialSet:
    """The ``selection`` or ``report`` set, drawn from its own stream (the same on every
    call and every machine: numpy's PCG64 from a SeedSequence)."""
    if name not in SETS:
        raise ValueError(f"a trial set is one of {SETS}, got {name!r}")
    cfg = getattr(protocol, name)
    rng = np.random.default_rng(np.random.SeedSequence([ROOT, cfg.stream]))
    a, b = protocol.start_angle_rad, protocol.start_rate_radps
    starts = np.concatenate([rng.uniform(-a, a, (cfg.starts, 4)),
                             rng.uniform(-b, b, (cfg.starts, 4))], axis=1)  # fmt: skip
    phases = (np.arange(cfg.phases) + rng.uniform()) / max(cfg.phases, 1)
    return TrialSet(name, starts, phases, tuple(protocol.impulses()))


# ---------------------------------------------------------------- the budget
@dataclass
class Ledger:
    """Simulated seconds a method has consumed, by kind (``train``, ``eval``), and the
    results recorded at the budget marks (:meth:`spend` records before it spends).

    ``anytime`` rows: ``{"budget_s", "train_s", "eval_s", "episodes", "controller"}``
    (``controller``: what ``current()`` returned, None before any result)."""

    marks_s: list[float]
    train_s: float = 0.0
    eval_s: float = 0.0
    episodes: int = 0
    anytime: list[dict] = field(default_factory=list)

    @property
    def total_s(self) -> float:
        return self.train_s + self.eval_s

    @property
    def exhausted(self) -> bool:
        return len(self.anytime) == len(self.marks_s)

    def spend(self, kind: str, seconds: float, current: Callable[[], dict | None],
              episodes: int = 0) -> None:  # fmt: skip
        """Record ``current()`` at every mark this spending reaches, then spend."""
        if kind not in ("train", "eval"):
            raise ValueError(f"a budget kind is 'train' or 'eval', got {kind!r}")
        self.record_due(self.total_s + seconds, current)
        setattr(self, f"{kind}_s", getattr(self, f"{kind}_s") + float(seconds))
        self.episodes += episodes

    def record_due(self, upto_s: float, current: Callable[[], dict | None]) -> None:
        """Record ``current()`` at every unrecorded mark at or below ``upto_s``."""
        while not self.exhausted and self.marks_s[len(self.anytime)] <= upto_s + 1e-9:
            self.anytime.append({"budget_s": self.marks_s[len(self.anytime)],
                                 "train_s": self.train_s, "eval_s": self.eval_s,
                                 "episodes": self.episodes, "controller": current()})  # fmt: skip

    def finish(self, current: Callable[[], dict | None]) -> None:
        """A run that ends before its last mark keeps its result: the remaining marks
        get it, at the budget actually spent."""
        self.record_due(float("inf"), current)

    def state_dict(self) -> dict:
        return dataclasses.asdict(self)

    def load_state_dict(self, sd: dict) -> None:
        if list(sd["marks_s"]) != list(self.marks_s):
            raise ValueError(f"the checkpoint's budget marks {sd['marks_s']} differ from the "
                             f"protocol's {self.marks_s} (protocol.budgets_episodes, "
                             "budget_episode_s): a run keeps the marks it started with")  # fmt: skip
        for k, v in sd.items():
            setattr(self, k, v)

    def summary(self) -> dict:
        return {"train_sim_s": round(self.train_s, 3), "eval_sim_s": round(self.eval_s, 3),
                "total_sim_s": round(self.total_s, 3), "episodes": self.episodes}  # fmt: skip


# ---------------------------------------------------------------- running trials
MakeEnv = Callable[[list[list[Perturbation]], float, list | None], object]


def trial_plan(ts: TrialSet, walk: dict, protocol: ProtocolConfig) -> list[dict]:
    """The trials of ``ts`` for a controller whose unperturbed walk test gave ``walk``
    (:func:`walk_test`'s metrics with ``push_reference_s``): each ``{"kind": "start" |
    "push", "index", "phase", "impulse_ns", "push_time_s", "start": (q, dq) | None}``."""
    plan = [{"kind": "start", "index": k, "phase": None, "impulse_ns": None, "push_time_s": None,
             "start": perturbed_start(s[:4], s[4:])} for k, s in enumerate(ts.starts)]  # fmt: skip
    t_ref, period = walk["push_reference_s"], walk["stride_period_s"]
    for k, phi in enumerate(ts.phases):
        for j in ts.impulses:
            plan.append({"kind": "push", "index": k, "phase": float(phi), "impulse_ns": j,
                         "push_time_s": float(t_ref + phi * period), "start": None})  # fmt: skip
    return plan


def push_reference_s(traj: dict, criterion: WalkCriterion, after_s: float) -> float | None:
    """The first debounced right-foot touchdown at or after ``after_s`` in ``traj``."""
    stance = criterion.debounce(traj["time"], traj["contact"][:, 0])
    td = touchdown_indices(stance)
    td = td[traj["time"][td] >= after_s]
    return float(traj["time"][td[0]]) if len(td) else None


def walk_test(make_env: MakeEnv, policy, criterion: WalkCriterion,
              protocol: ProtocolConfig) -> tuple[dict, dict]:  # fmt: skip
    """The unperturbed walk test: ``(metrics, trajectory)``; the metrics also give
    ``sim_s`` (its simulated seconds) and ``push_reference_s``."""
    (traj,) = rollout_policy(make_env([[]], criterion.duration_s, None), policy,
                             criterion.duration_s)  # fmt: skip
    m = trajectory_metrics(traj, criterion)
    m["sim_s"] = float(traj["time"][-1])
    m["push_reference_s"] = push_reference_s(traj, criterion, protocol.push_after_s)
    return m, traj


def run_trials(make_env: MakeEnv, policy, protocol: ProtocolConfig, criterion: WalkCriterion,
               name: str, walk: dict | None = None) -> dict:  # fmt: skip
    """The trial set ``name`` for one controller, as one batched rollout (one sub-env per
    trial); the unperturbed walk test first (``walk``: its metrics, if already run; its
    cost is then not counted again).

    Returns ``{"set", "walks", "walk_failures", "trials", "passed", "fraction", "robust",
    "starts_passed", "pushes_passed", "largest_push_every_phase_forward_ns",
    "largest_push_every_phase_backward_ns", "sim_s", "per_trial"}``. A controller that
    fails the walk test runs no trial (fraction 0, not robust).
    """
    ts = trial_set(protocol, name)
    sim_s = 0.0
    if walk is None:
        walk, _ = walk_test(make_env, policy, criterion, protocol)
        sim_s += walk["sim_s"]
    out = {"set": name, "walks": bool(walk["walks"]), "walk_failures": walk["walk_failures"],
           "trials": ts.size, "passed": 0, "fraction": 0.0, "robust": False,
           "starts_passed": 0, "pushes_passed": 0,
           "largest_push_every_phase_forward_ns": 0.0,
           "largest_push_every_phase_backward_ns": 0.0, "per_trial": []}  # fmt: skip
    if not walk["walks"] or ts.size == 0:
        out["sim_s"] = sim_s
        return out
    if walk["push_reference_s"] is None or walk["stride_period_s"] is None:
        raise ValueError(f"the walk test ({criterion.duration_s:g} s) gives no stride period or no "
                         f"right-foot touchdown after protocol.push_after_s={protocol.push_after_s:g} "
                         "s to time the pushes from: lengthen criterion.duration_s (or its "
                         "window_s, min_touchdowns) or shorten protocol.push_after_s")  # fmt: skip
    plan = trial_plan(ts, walk, protocol)
    per_env = [[] if p["kind"] == "start" else
               [push(p["impulse_ns"], p["push_time_s"], protocol.push_duration_s)] for p in plan]
    starts = [p["start"] for p in plan]
    env = make_env(per_env, criterion.duration_s, starts)
    trajs = rollout_policy(env, policy, criterion.duration_s)
    for p, traj in zip(plan, trajs):
        m = trajectory_metrics(traj, criterion)
        sim_s += float(traj["time"][-1])
        out["per_trial"].append({k: v for k, v in p.items() if k != "start"} |
                                {"passed": bool(m["walks"]), "why": m["walk_failures"],
                                 "fell_at_s": m["time_survived_s"] if m["fell"] else None})  # fmt: skip
    rows = out["per_trial"]
    out["passed"] = sum(r["passed"] for r in rows)
    out["fraction"] = out["passed"] / len(rows)
    out["starts_passed"] = sum(r["passed"] for r in rows if r["kind"] == "start")
    out["pushes_passed"] = sum(r["passed"] for r in rows if r["kind"] == "push")
    out["robust"] = out["fraction"] >= protocol.robust_fraction - 1e-12
    for sign, key in ((1.0, "forward"), (-1.0, "backward")):
        out[f"largest_push_every_phase_{key}_ns"] = largest_every_phase(rows, sign, ts)
    out["sim_s"] = sim_s
    return out


def largest_every_phase(rows: list[dict], sign: float, ts: TrialSet) -> float:
    """The largest push of this sign survived at every phase, with every smaller push
    of that sign survived there too (0 when the smallest fails at some phase)."""
    best = []
    for k in range(len(ts.phases)):
        got = {abs(j): False for j in ts.impulses if j * sign > 0}
        got.update({abs(r["impulse_ns"]): r["passed"] for r in rows
                    if r["kind"] == "push" and r["index"] == k and r["impulse_ns"] * sign > 0})  # fmt: skip
        best.append(largest_survived(got))
    return float(min(best)) if best else 0.0


def controller_trials(env_config, cpg_config, actor, protocol: ProtocolConfig | None = None,
                      criterion: WalkCriterion | None = None, name: str = "report",
                      walk: dict | None = None) -> dict:  # fmt: skip
    """:func:`run_trials` for a CPG feedback actor on the virtual system."""
    from cpgrl.cpg.feedback import make_actor_module

    return run_trials(controller_env_factory(env_config, cpg_config), make_actor_module(actor),
                      protocol or ProtocolConfig(), criterion or WalkCriterion(), name, walk)  # fmt: skip


def controller_walk_test(env_config, cpg_config, actor, criterion: WalkCriterion | None = None,
                         protocol: ProtocolConfig | None = None) -> tuple[dict, dict]:  # fmt: skip
    """:func:`walk_test` for a CPG feedback actor on the virtual system."""
    from cpgrl.cpg.feedback import make_actor_module

    return walk_test(controller_env_factory(env_config, cpg_config), make_actor_module(actor),
                     criterion or WalkCriterion(), protocol or ProtocolConfig())  # fmt: skip


# ---------------------------------------------------------------- picking a result
def actor_copy(actor) -> dict:
    """A CPG feedback actor's parameters, detached (a recorded controller)."""
    return {"gains": actor.gains.detach().clone(), "w_act": actor.w_act.detach().clone()}


def result_score(walks: bool, fraction: float, tie: float) -> list:
    """The result's ranking key, compared as a tuple (higher is better): whether the
    controller walks, the fraction of the selection set it passes, then ``tie`` (the
    walk test's distance for a walking controller, the time survived for one that
    fell)."""
    return [int(walks), float(fraction), float(tie)]


@dataclass
class ResultState:
    """What :class:`ResultTracker` keeps between walk tests (a method's state holds these
    three fields; a search keeps this object, the learner its ``TrainState``)."""

    result: dict | None = None
    held: int = 0
    settled: dict | None = None


class ResultTracker:
    """How a method picks its result: every walk test it runs is offered; a walking
    controller is put through the *selection set* at its first pass, whenever no walking
    result is held yet, and then at walk tests that fall within ``batch`` episodes after
    a multiple of ``every`` (the selection costs budget: it is spent on the ledger; a
    method whose walk tests never fall there, such as CMA-ES with a population that
    does not divide ``every``, is selected less often); ranked by :func:`result_score`, ties keep
    the earlier. A walking result not beaten for ``settle_after`` walk tests in a row is
    settled. The tracker's state lives in the method's own state (``state.result``,
    ``state.held``, ``state.settled``), which its checkpoint saves."""

    def __init__(self, protocol: ProtocolConfig, criterion: WalkCriterion, env_config,
                 cpg_config, every: int, settle_after: int, batch: int = 1):  # fmt: skip
        self.protocol, self.criterion = protocol, criterion
        self.env_config, self.cpg_config = env_config, cpg_config
        self.every, self.settle_after, self.batch = every, settle_after, batch

    @staticmethod
    def current(state) -> dict | None:
        """The result as the ledger records it at a budget mark."""
        r = state.result
        if r is None:
            return None
        w = r["actor"]["w_act"]
        return {"episode": r["episode"], "walks": bool(r["score"][0]),
                "gains": [float(g) for g in r["actor"]["gains"]],
                "w_act": w.tolist() if bool(w.abs().sum() > 0) else None}  # fmt: skip

    def select(self, actor, ev: dict) -> dict:
        """The selection set on ``actor`` (its walk test ``ev`` already run)."""
        return controller_trials(self.env_config, self.cpg_config, actor, self.protocol,
                                 self.criterion, "selection", walk=ev)  # fmt: skip

    def snapshot(self, actor) -> dict:
        """What a kept result holds of ``actor`` (a copy)."""
        return actor_copy(actor)

    def track(self, state, actor, ev: dict, first: bool, ep: int, m: dict, ledger: Ledger,
              due: bool | None = None) -> None:  # fmt: skip
        """After the walk test ``ev`` (its metrics) of ``actor`` after episode ``ep``
        (``first``: the method's first pass): rank it, keep it if it beats the result,
        count how long a walking result has held. Writes ``select_fraction`` and
        ``result_episode`` into the episode's metrics ``m``. ``due``: whether this walk
        test is one the selection set may run at (None: the ``every`` rule on ``ep``)."""
        if ledger.exhausted:  # past the budget's last mark: nothing more is spent or picked
            return
        res = state.result
        walking_result = res is not None and res["score"][0] == 1
        if ev["walks"]:
            if due is None:
                due = (ep + 1) % self.every < self.batch
            due = first or not walking_result or due
            if not due:  # a walking controller, but not ranked this time
                self._held(state, ep)
                return
            sel = self.select(actor, ev)
            ledger.spend("eval", sel["sim_s"], lambda: self.current(state))
            score = result_score(True, sel["fraction"], ev["distance_m"])
            m["select_fraction"] = sel["fraction"]
            evaluation = {k: v for k, v in sel.items() if k != "per_trial"}
        else:
            score = result_score(False, 0.0, ev["time_survived_s"])
            evaluation = None
        if res is None or tuple(score) > tuple(res["score"]):
            state.result = {"episode": ep + 1, "score": score, "actor": self.snapshot(actor),
                            "evaluation": evaluation}  # fmt: skip
            state.held = 0
            m["result_episode"] = ep + 1
        else:
            self._held(state, ep)

    def _held(self, state, ep: int) -> None:
        if state.result is None or state.result["score"][0] != 1:
            return
        state.held += 1
        if state.held >= self.settle_after and state.settled is None:
            state.settled = {"episode": ep + 1, "result_episode": state.result["episode"],
                             "result_gains": [float(g) for g in state.result["actor"]["gains"]],
                             "result_evaluation": state.result["evaluation"]}  # fmt: skip
