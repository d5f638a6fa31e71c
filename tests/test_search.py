"""The black-box searches (cpgrl.search): the ask / tell contract of every method, exact
resume of every method from a checkpoint file, a kill -9 of the recipe and its resume,
and CMA-ES on the search loop as the CMA-ES baseline's own recipe runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cpgrl import checkpoint
from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import ProtocolConfig
from cpgrl.search import SEARCHES, SearchLoopConfig, build_search, run_search

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("cmaes", "random", "ars", "pgpe", "bo")
# a cheap protocol: 1.5 s episodes, a 3 s walk test judged on its last 2 s, three
# selection trials, budget marks of a few episodes
ENV = VirtualEnvConfig(backend="native", episode_s=1.5)
CRIT = WalkCriterion(duration_s=3.0, window_s=2.0, min_touchdowns=2, min_stance=0.0,
                     max_stance=1.0, min_alternation=0.0)  # fmt: skip
PROTO = ProtocolConfig(push_after_s=0.5, push_impulses_ns=[20.0],
                       selection={"starts": 1, "phases": 1}, budgets_episodes=[4, 12, 1000],
                       budget_episode_s=1.5)  # fmt: skip


def _cfg(kind, **kw):
    small = {"cmaes": {"popsize": 4}, "random": {"popsize": 4}, "ars": {"directions": 2, "top": 1},
             "pgpe": {"pairs": 2}, "bo": {"popsize": 2, "startup": 3}}[kind]  # fmt: skip
    return SEARCHES[kind].Config(**{**small, **kw})


@pytest.mark.parametrize("kind", KINDS)
def test_ask_tell_contract(kind):
    """Candidates inside the box, the same for the same seed, another for another seed;
    the center inside the box after each tell."""
    x0 = np.full(8, 0.2)
    a, b, c = (SEARCHES[kind](_cfg(kind), x0, 2.0, s) for s in (5, 5, 6))
    for _ in range(3):
        xa, xb, xc = a.ask(), b.ask(), c.ask()
        assert xa.shape[1] == 8 and np.abs(xa).max() <= 2.0
        assert np.array_equal(xa, xb) and not np.array_equal(xa, xc)
        r = -np.square(xa - 1.0).sum(1)  # a concave return, best at 1
        for m, x in ((a, xa), (b, xb), (c, xc)):
            m.tell(x, -np.square(x - 1.0).sum(1) if m is not a else r)
        assert np.abs(a.center()).max() <= 2.0 and np.array_equal(a.center(), b.center())


def test_ars_and_pgpe_climb_a_quadratic():
    """The hand-written updates move towards the optimum of a smooth return (the sign
    and scale of their steps: ARS's top-b reward-scaled step, PGPE's normalised one)."""
    target = np.linspace(-1, 1, 8)
    for kind, cfg in (("ars", {"directions": 4, "top": 2, "step": 0.1, "noise": 0.1}),
                      ("pgpe", {"pairs": 4, "sigma0": 0.5, "lr_mu": 0.2})):  # fmt: skip
        m = SEARCHES[kind](SEARCHES[kind].Config(**cfg), np.zeros(8), 5.0, 0)
        start = np.square(m.center() - target).sum()
        for _ in range(60):
            x = m.ask()
            m.tell(x, -np.square(x - target).sum(1))
        assert np.square(m.center() - target).sum() < 0.2 * start, kind


def test_ipop_restarts_double_the_population():
    """search.restarts=ipop: when CMA-ES stops (here at once: tolfun on a flat return)
    a fresh one starts with twice the population."""
    m = SEARCHES["cmaes"](_cfg("cmaes", restarts="ipop", max_restarts=2), np.zeros(8), 2.0, 0)
    sizes = []
    for _ in range(40):
        x = m.ask()
        sizes.append(len(x))
        m.tell(x, np.zeros(len(x)))
    assert sizes[0] == 4 and 8 in sizes and 16 in sizes and m.restarts == 2


def _run(kind, episodes, state=None, checkpoint_fn=None):
    loop = SearchLoopConfig(episodes=episodes, bound=3.0, checkpoint_every=2,
                            stop_when_settled=False)  # fmt: skip
    if state is None:
        state = build_search(_cfg(kind), ActorConfig(seed=3), loop, 7, PROTO)
    out = run_search(state, ENV, CPGConfig(), loop, 7, CRIT, PROTO, checkpoint=checkpoint_fn)
    return state, out


class _Killed(Exception):
    pass


@pytest.mark.parametrize("kind", KINDS)
def test_resume_from_a_checkpoint_file_is_exact(kind, tmp_path):
    """A run killed right after a checkpoint (the second, after four generations) and
    resumed from the file goes on exactly as the run that was never stopped: the same
    episodes, walk tests, budget ledger and result."""
    _, whole = _run(kind, 24)
    path = tmp_path / "checkpoint.pt"
    saves = []

    def save_then_die(s):
        checkpoint.save(path, "search", "", s.state_dict())
        saves.append(s.episodes)
        if len(saves) == 2:
            raise _Killed

    with pytest.raises(_Killed):
        _run(kind, 24, checkpoint_fn=save_then_die)
    np.random.seed(12345)  # numpy's global generator moved meanwhile: no method reads it
    fresh = build_search(_cfg(kind), ActorConfig(seed=3), SearchLoopConfig(bound=3.0), 7, PROTO)
    fresh.load_state_dict(checkpoint.load(path, "search")["state"])
    assert fresh.episodes == saves[-1] < 24
    _, resumed = _run(kind, 24, state=fresh)

    def same(out):  # (wall times aside)
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in out["history"]]
        return json.dumps({**out, "history": rows}, sort_keys=True, default=str)

    assert same(resumed) == same(whole)
    assert any(r.get("eval_walks") is not None for r in whole["history"])  # walk tests ran


SMALL = ["env.episode_s=1.5", "criterion.duration_s=3", "criterion.window_s=2",
         "criterion.min_touchdowns=2", "criterion.min_stance=0", "criterion.max_stance=1",
         "criterion.min_alternation=0", "protocol.push_after_s=0.5",
         "protocol.push_impulses_ns=[20]", "protocol.selection.starts=1",
         "protocol.selection.phases=1", "protocol.budgets_episodes=[4,12,1000]",
         "protocol.budget_episode_s=1.5", "evaluation.long_s=1",
         "evaluation.push_impulses_ns=[20]", "loop.episodes=24", "loop.checkpoint_every=2",
         "loop.stop_when_settled=false", "search.popsize=4"]  # fmt: skip


def _recipe(out, *extra, env=None):
    cmd = [sys.executable, str(ROOT / "experiments" / "train_search.py"), "search=random", *SMALL,
           f"hydra.run.dir={out}", *extra]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600,
                          env={**os.environ, **(env or {})})  # fmt: skip


@pytest.mark.slow  # three recipe processes (about 30 s); the resume itself is checked above
def test_the_recipe_killed_and_resumed_is_the_uninterrupted_run(tmp_path):
    """``train_search.py``: SIGKILL after its second checkpoint (the ``generation`` fault
    point), then ``resume=true``: episodes.csv and summary.json as the run never killed
    (wall times aside)."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert _recipe(a).returncode == 0
    killed = _recipe(b, env={"CPGRL_FAULT": "generation:2"})
    assert killed.returncode == -9 and not (b / "summary.json").exists()
    done = _recipe(b, "resume=true")
    assert done.returncode == 0, done.stderr[-2000:]
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for s in (sa, sb):
        s.pop("wall_s"), s.pop("run_dir")
    assert sa == sb

    def rows(d):
        import csv

        return [{k: v for k, v in r.items() if k != "wall_s"}
                for r in csv.DictReader(open(d / "episodes.csv"))]  # fmt: skip

    assert rows(a) == rows(b) and len(rows(a)) == 24
