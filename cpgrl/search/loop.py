"""The search loop every black-box method runs (:mod:`cpgrl.search.methods`).

Per generation: ask the method for candidates, roll them out as one batched native
rollout (one noise-free 5 s episode each from the reference start, the learner's reward
and fall rule: :func:`population_returns`), spend each episode on the run's budget
ledger, tell the method the returns, then walk-test its center (skipped when the center
has not moved since its last walk test) and offer it to the result tracker, the
learner's own rule (:class:`cpgrl.protocol.ResultTracker`). Every simulated second is on
the ledger, which records the result at the protocol's marks; the run ends at its last
mark (or ``loop.episodes``, a settled result, the first walk, or a method that is done).

:class:`SearchState` holds everything the loop needs to go on (the method object with
its library state and its own generators, the ledger, the tracker's state, the
history): a checkpoint of it resumes the run exactly.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch

from cpgrl.cpg.feedback import (
    ActorConfig,
    FeedbackActor,
    FeedbackPopulation,
    initial_gains,
    make_actor_module,
)
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.biped_env import noise_free
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import Ledger, ProtocolConfig, ResultState, ResultTracker, controller_walk_test
from cpgrl.search.methods import SEARCHES, SearchMethod
from cpgrl.validation import check_float, check_int

# one row per candidate episode (the walk test's columns on a generation's last row)
METRICS = ("episode", "return", "distance_m", "episode_length_s", *[f"a{i}" for i in range(1, 9)],
           "eval_walks", "eval_distance_m", "eval_speed_mps", "eval_time_s", "select_fraction",
           "result_episode", "train_sim_s", "eval_sim_s", "wall_s")  # fmt: skip


@dataclass
class SearchLoopConfig:
    """The loop's own keys (``loop.*``), the same for every method.

    Args:
        episodes: a cap on the candidate episodes; the protocol's last budget mark ends
            the run first at the default.
        bound: the box on the gains, as for the actor.
        stop_on_walk: stop at the first passed walk test.
        result_every, settle_after, stop_when_settled: the result tracker's, as the
            learner's (``algo.*``, the same defaults).
        checkpoint_every: checkpoint every this many generations (and at the end).
    """

    episodes: int = 100_000
    bound: float = 10.0
    stop_on_walk: bool = False
    result_every: int = 100
    settle_after: int = 20
    stop_when_settled: bool = True
    checkpoint_every: int = 10

    def __post_init__(self):
        check_int("loop.episodes", self.episodes, 1)
        check_float("loop.bound", self.bound, 0.0, lo_open=True)
        check_int("loop.result_every", self.result_every, 1)
        check_int("loop.settle_after", self.settle_after, 1)
        check_int("loop.checkpoint_every", self.checkpoint_every, 1)


def population_returns(env: VirtualBipedEnv, gains: np.ndarray) -> list[dict]:
    """One noise-free episode of each row of ``gains`` ``(P, 8)``, side by side on ``env``
    (a batch of ``P`` sub-envs; one compiled call with the native backend): return,
    distance and length of each (each cut at its own end)."""
    policy = make_actor_module(FeedbackPopulation(torch.as_tensor(gains)))
    with torch.no_grad():
        td = env.fast_rollout(policy, env.config.max_steps, until="all")
    if not env.batch_size:
        td = td[None]
    nxt = td["next"]
    done = nxt["done"][..., 0]
    reward = nxt["reward"][..., 0].double()
    hip_x, hip_x0, time_s = nxt["hip_pos"][..., 0], td["hip_pos"][:, 0, 0], nxt["time"][..., 0]
    out = []
    for i in range(len(gains)):
        end = int(torch.nonzero(done[i])[0]) + 1 if done[i].any() else td.shape[1]
        out.append({"return": float(reward[i, :end].sum()),  # each episode cut at its own end
                    "distance_m": float(hip_x[i, end - 1] - hip_x0[i]),
                    "episode_length_s": float(time_s[i, end - 1])})  # fmt: skip
    return out


@dataclass
class SearchState:
    """Everything a search run needs to continue exactly where it stopped."""

    method: SearchMethod
    ledger: Ledger
    track: ResultState = field(default_factory=ResultState)
    episodes: int = 0
    generations: int = 0
    history: list = field(default_factory=list)
    first_walk: int | None = None
    first_walk_gains: list | None = None
    tested: list | None = None  # the center last walk-tested

    KEYS: ClassVar[tuple] = ("episodes", "generations", "history", "first_walk", "first_walk_gains", "tested")

    def state_dict(self) -> dict:
        s = {k: getattr(self, k) for k in self.KEYS}
        return {"search": s | {"method": self.method, "ledger": self.ledger.state_dict(),
                               "track": dataclasses.asdict(self.track)}}  # fmt: skip

    def load_state_dict(self, sd: dict) -> None:
        s = sd["search"]
        if type(s["method"]) is not type(self.method):
            raise ValueError(f"the checkpoint holds a {type(s['method']).__name__} search, this "
                             f"run is {type(self.method).__name__}")  # fmt: skip
        self.method, self.track = s["method"], ResultState(**s["track"])
        self.ledger.load_state_dict(s["ledger"])
        for k in self.KEYS:
            setattr(self, k, s[k])


def build_search(method_cfg, actor_cfg: ActorConfig, loop: SearchLoopConfig, seed: int,
                 protocol: ProtocolConfig | None = None) -> SearchState:  # fmt: skip
    """A fresh search from ``actor_cfg``'s initial gains."""
    x0 = initial_gains(actor_cfg).double().numpy()
    method = SEARCHES[method_cfg.kind](method_cfg, x0, loop.bound, seed)
    return SearchState(method, Ledger((protocol or ProtocolConfig()).budgets_s()))


def run_search(
    state: SearchState,
    env_cfg: VirtualEnvConfig,
    cpg_cfg: CPGConfig,
    loop: SearchLoopConfig,
    seed: int,
    criterion: WalkCriterion | None = None,
    protocol: ProtocolConfig | None = None,
    progress: Callable[[dict], None] | None = None,
    checkpoint: Callable[[SearchState], None] | None = None,
) -> dict:
    """Run the search in ``state`` (fresh from :func:`build_search` or resumed).

    Returns:
        ``{"walked", "episodes_to_walk", "episodes", "first_walk_gains", "final_gains",
        "result", "settled", "stopped_early", "budget", "anytime", "history"}``: one
        history row per candidate episode; ``final_gains`` the method's center."""
    criterion = criterion or WalkCriterion()
    protocol = protocol or ProtocolConfig()
    ledger, track, method = state.ledger, state.track, state.method
    tracker = ResultTracker(protocol, criterion, env_cfg, cpg_cfg, loop.result_every,
                            loop.settle_after, batch=1)  # fmt: skip
    current = lambda: tracker.current(track)  # noqa: E731
    actor = FeedbackActor(ActorConfig(gains=[float(g) for g in method.center()]))
    envs: dict[int, VirtualBipedEnv] = {}

    def stop() -> bool:
        return (state.episodes >= loop.episodes or ledger.exhausted
                or getattr(state.method, "done", False)
                or (loop.stop_on_walk and state.first_walk is not None)
                or (loop.stop_when_settled and track.settled is not None))  # fmt: skip

    while not stop():
        method = state.method
        cands = method.ask()
        p = len(cands)
        if p not in envs:  # (a restart may change the population size)
            envs[p] = VirtualBipedEnv(noise_free(env_cfg), cpg_cfg, batch_size=(p,), seed=seed)
        t0 = time.perf_counter()
        results = population_returns(envs[p], np.asarray(cands))
        wall = (time.perf_counter() - t0) / p
        returns = []
        for x, info in zip(cands, results):
            if state.episodes >= loop.episodes or ledger.exhausted:
                break
            ledger.spend("train", info["episode_length_s"], current, episodes=1)
            returns.append(info["return"])
            row = {"episode": state.episodes, **info, "wall_s": wall,
                   **{f"a{i + 1}": float(g) for i, g in enumerate(x)}}  # fmt: skip
            state.history.append(row)
            state.episodes += 1
            if progress is not None:
                progress(row)
        if len(returns) < p:  # the budget ended inside the generation: it is not told
            break
        t0 = time.perf_counter()
        method.tell(cands, np.asarray(returns))
        state.generations += 1
        center = method.center()
        with torch.no_grad():  # the center, in the same box as the candidates and the actor
            actor.gains.copy_(torch.as_tensor(center, dtype=torch.float32))
        if ledger.exhausted:  # the budget's last mark is reached: nothing more is spent
            break
        gains = [float(g) for g in actor.gains.detach()]
        last = state.history[-1]
        if gains != state.tested:  # a center that has not moved is not tested again
            state.tested = gains
            ev, _ = controller_walk_test(env_cfg, cpg_cfg, actor, criterion, protocol)
            ledger.spend("eval", ev["sim_s"], current)
            last.update(eval_walks=ev["walks"], eval_distance_m=ev["distance_m"],
                        eval_speed_mps=ev["mean_speed_mps"], eval_time_s=ev["time_survived_s"])  # fmt: skip
            first = ev["walks"] and state.first_walk is None
            if first:
                state.first_walk = state.episodes
                state.first_walk_gains = gains
            tracker.track(track, actor, ev, first, state.episodes - 1, last, ledger)
        last.update(train_sim_s=ledger.train_s, eval_sim_s=ledger.eval_s)
        last["wall_s"] += time.perf_counter() - t0
        if checkpoint is not None and state.generations % loop.checkpoint_every == 0:
            checkpoint(state)
    if checkpoint is not None:
        checkpoint(state)
    finished = copy.deepcopy(ledger)  # (a copy: a resume with a larger budget goes on)
    finished.finish(current)
    res = tracker.current(track)
    return {
        "walked": state.first_walk is not None,
        "episodes_to_walk": state.first_walk,
        "episodes": state.episodes,
        "first_walk_gains": state.first_walk_gains,
        "final_gains": [float(g) for g in state.method.center()],
        "result": None if res is None else {**res, "selection": track.result["evaluation"]},
        "settled": track.settled,
        "stopped_early": stop() and state.episodes < loop.episodes and not ledger.exhausted,
        "budget": finished.summary(),
        "anytime": finished.anytime,
        "history": state.history,
    }
