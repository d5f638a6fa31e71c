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

import logging
from collections.abc import Callable
from dataclasses import dataclass

from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import ProtocolConfig
from cpgrl.search import METRICS, SearchLoopConfig, build_search, population_returns, run_search
from cpgrl.search.methods import CMAESMethodConfig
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


__all__ = ["CMAESConfig", "METRICS", "population_returns", "run_cmaes"]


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
    generation's candidates are one batched rollout: :func:`cpgrl.search.run_search`
    with ``search=cmaes`` (no restarts) and this config's loop keys.

    Returns:
        ``{"walked", "episodes_to_walk", "episodes", "final_gains", "result", "settled",
        "budget", "anytime", "history", "state"}`` with one history row per episode
        (candidate); ``state``: the search's state dict (picklable, for a checkpoint).
    """
    loop = SearchLoopConfig(episodes=cfg.episodes, bound=cfg.bound, stop_on_walk=cfg.stop_on_walk,
                            result_every=cfg.result_every, settle_after=cfg.settle_after,
                            stop_when_settled=cfg.stop_when_settled)  # fmt: skip
    method = CMAESMethodConfig(sigma0=cfg.sigma0, popsize=cfg.popsize)
    state = build_search(method, actor_cfg, loop, seed, protocol)
    out = run_search(state, env_cfg, cpg_cfg, loop, seed, criterion, protocol, progress)
    return {**out, "state": state.state_dict()}
