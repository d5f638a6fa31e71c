"""CMA-ES over the eight feedback gains: the derivative-free yardstick.

One candidate = one noise-free episode of the virtual system from the reference initial
condition (the same reward and episode limit as the CPG-actor-critic); the fitness is
the episode's return. A generation's candidates run side by side in one batched env
(:class:`~cpgrl.cpg.feedback.FeedbackPopulation`: each row acts exactly as that
candidate alone, so the search is the same as one episode at a time). The walk test
(:mod:`cpgrl.gait`) runs on the distribution mean after every generation, so "episodes to
walk" counts the training episodes spent before the mean first passes; the mean's walk
tests feed the benchmark's result tracker (:class:`cpgrl.protocol.ResultTracker`, the
learner's own rule), and every simulated second is spent on the run's budget ledger,
which records the result at the protocol's marks. The search goes on past its first walk
until the ledger's last mark (or ``cmaes.episodes``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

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
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import Ledger, ProtocolConfig, ResultState, ResultTracker, controller_walk_test
from cpgrl.validation import check_float, check_int

log = logging.getLogger(__name__)


@dataclass
class CMAESConfig:
    """Args:
    episodes: a cap on the training episodes (candidates evaluated); the protocol's
        last budget mark ends the run first at the default.
    sigma0: initial step size (gain units, this model's scale).
    popsize: candidates per generation (``None``: CMA-ES's default, 10 for 8 dims).
    bound: box on the gains, as for the actor.
    stop_on_walk: stop at the first passed walk test.
    result_every, settle_after, stop_when_settled: the result tracker's, as the
        learner's (``algo.*``, the same defaults).
    """

    episodes: int = 100_000
    sigma0: float = 1.0
    popsize: int | None = None
    bound: float = 10.0
    stop_on_walk: bool = False
    result_every: int = 100
    settle_after: int = 20
    stop_when_settled: bool = True

    def __post_init__(self):
        check_int("cmaes.episodes", self.episodes, 1)
        check_float("cmaes.sigma0", self.sigma0, 0.0, lo_open=True)
        if self.popsize is not None:  # None is cma's own default; 0 is not a size
            check_int("cmaes.popsize", self.popsize, 2, 10_000)
        check_float("cmaes.bound", self.bound, 0.0, lo_open=True)
        check_int("cmaes.result_every", self.result_every, 1)
        check_int("cmaes.settle_after", self.settle_after, 1)
        if self.sigma0 > 2 * self.bound:
            raise ValueError(f"cmaes.sigma0={self.sigma0:g} is wider than the whole box "
                             f"[-{self.bound:g}, {self.bound:g}] (cmaes.bound): lower it")  # fmt: skip


# the per-episode metrics of a run (one row per candidate; the walk test's columns on a
# generation's last row): episodes.csv's header
METRICS = ("episode", "return", "distance_m", "episode_length_s", *[f"a{i}" for i in range(1, 9)],
           "eval_walks", "eval_distance_m", "eval_speed_mps", "eval_time_s", "select_fraction",
           "result_episode", "train_sim_s", "eval_sim_s", "wall_s")  # fmt: skip



def population_returns(env: VirtualBipedEnv, gains: np.ndarray) -> list[dict]:
    """One noise-free episode of each row of ``gains`` ``(P, 8)``, side by side on ``env``
    (a batch of ``P`` sub-envs; one compiled call per interval with the native backend):
    return, distance and length of each (each cut at its own end)."""
    policy = make_actor_module(FeedbackPopulation(torch.as_tensor(gains)))
    with torch.no_grad():
        td = env.fast_rollout(policy, env.config.max_steps, until="all")
    if not env.batch_size:
        td = td[None]
    out = []
    for i in range(len(gains)):
        done = td["next", "done"][i, :, 0]
        end = int(torch.nonzero(done)[0]) + 1 if done.any() else td.shape[1]
        ep = td[i, :end]
        out.append({"return": float(ep["next", "reward"].double().sum()),  # (any layout: the same)
                    "distance_m": float(ep["next", "hip_pos"][-1, 0] - ep["hip_pos"][0, 0]),
                    "episode_length_s": float(ep["next", "time"][-1])})  # fmt: skip
    return out


def run_cmaes(
    env_cfg: VirtualEnvConfig,
    cpg_cfg: CPGConfig,
    actor_cfg: ActorConfig,
    cfg: CMAESConfig,
    seed: int,
    criterion: WalkCriterion | None = None,
    progress: Callable[[dict], None] | None = None,
    protocol: ProtocolConfig | None = None,
) -> dict:
    """Minimise -return over the gains from ``actor_cfg``'s initial gains; each
    generation's candidates are one batched rollout.

    Returns:
        ``{"walked", "episodes_to_walk", "episodes", "final_gains", "result", "settled",
        "budget", "anytime", "history"}`` with one history row per episode (candidate).
    """
    import cma

    criterion = criterion or WalkCriterion()
    protocol = protocol or ProtocolConfig()
    ledger = Ledger(protocol.budgets_s())
    track = ResultState()
    tracker = ResultTracker(protocol, criterion, env_cfg, cpg_cfg, cfg.result_every,
                            cfg.settle_after, batch=1)  # fmt: skip
    current = lambda: tracker.current(track)  # noqa: E731
    actor = FeedbackActor(actor_cfg)
    x0 = initial_gains(actor_cfg).double().numpy()
    opts = {"seed": seed + 1, "bounds": [-cfg.bound, cfg.bound], "verbose": -9}
    if cfg.popsize is not None:
        opts["popsize"] = cfg.popsize
    es = cma.CMAEvolutionStrategy(x0, cfg.sigma0, opts)
    env = VirtualBipedEnv(dataclasses.replace(env_cfg, init_noise=0.0), cpg_cfg,
                          batch_size=(es.popsize,), seed=seed)  # fmt: skip
    history, first_walk, first_walk_gains, n = [], None, None, 0

    def stop() -> bool:
        return (n >= cfg.episodes or ledger.exhausted
                or (cfg.stop_on_walk and first_walk is not None)
                or (cfg.stop_when_settled and track.settled is not None))  # fmt: skip

    while not stop():
        cands = es.ask()
        t0 = time.perf_counter()
        results = population_returns(env, np.asarray(cands))
        wall = (time.perf_counter() - t0) / len(cands)
        fits = []
        for x, info in zip(cands, results):
            if n >= cfg.episodes or ledger.exhausted:
                break
            ledger.spend("train", info["episode_length_s"], current, episodes=1)
            fits.append(-info["return"])
            row = {"episode": n, **info, "wall_s": wall,
                   **{f"a{i + 1}": float(g) for i, g in enumerate(x)}}  # fmt: skip
            history.append(row)
            n += 1
            if progress is not None:
                progress(row)
        if len(fits) < len(cands):
            break
        t0 = time.perf_counter()
        es.tell(cands, fits)
        with torch.no_grad():  # the mean, in the same box as the candidates and the actor
            actor.gains.copy_(
                torch.as_tensor(np.clip(es.mean, -cfg.bound, cfg.bound), dtype=torch.float32)
            )
        if ledger.exhausted:  # the budget's last mark is reached: nothing more is spent
            break
        ev, _ = controller_walk_test(env_cfg, cpg_cfg, actor, criterion, protocol)
        ledger.spend("eval", ev["sim_s"], current)
        last = history[-1]
        last.update(eval_walks=ev["walks"], eval_distance_m=ev["distance_m"],
                    eval_speed_mps=ev["mean_speed_mps"], eval_time_s=ev["time_survived_s"])  # fmt: skip
        first = ev["walks"] and first_walk is None
        if first:
            first_walk = n
            first_walk_gains = [float(g) for g in actor.gains.detach()]
        tracker.track(track, actor, ev, first, n - 1, last, ledger)
        last.update(train_sim_s=ledger.train_s, eval_sim_s=ledger.eval_s)
        last["wall_s"] += time.perf_counter() - t0
    ledger.finish(current)
    res = tracker.current(track)
    return {
        "walked": first_walk is not None,
        "episodes_to_walk": first_walk,
        "episodes": n,
        "first_walk_gains": first_walk_gains,
        "final_gains": [float(g) for g in np.clip(es.mean, -cfg.bound, cfg.bound)],
        "result": None if res is None else {**res, "selection": track.result["evaluation"]},
        "settled": track.settled,
        "budget": ledger.summary(),
        "anytime": ledger.anytime,
        "history": history,
        "state": {"es": es, "episodes": n, "first_walk": first_walk},  # picklable, for a checkpoint
    }
