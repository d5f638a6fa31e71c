"""CMA-ES over the eight feedback gains: the derivative-free yardstick.

One candidate = one noise-free episode of the virtual system from the reference initial
condition (the same reward and episode limit as the CPG-actor-critic); the fitness is
the episode's return. The walk test (:mod:`cpgrl.gait`) runs on the distribution mean
after every generation, so "episodes to walk" counts the training episodes spent before
the mean first passes.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, initial_gains
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import evaluate_walk
from cpgrl.gait import WalkCriterion

log = logging.getLogger(__name__)


@dataclass
class CMAESConfig:
    """Args:
    episodes: the budget of training episodes (candidates evaluated).
    sigma0: initial step size (gain units, this model's scale).
    popsize: candidates per generation (``None``: CMA-ES's default, 10 for 8 dims).
    bound: box on the gains, as for the actor.
    stop_on_walk: stop at the first passed walk test.
    """

    episodes: int = 1000
    sigma0: float = 1.0
    popsize: int | None = None
    bound: float = 10.0
    stop_on_walk: bool = True


def episode_return(env: VirtualBipedEnv, actor: FeedbackActor) -> tuple[float, dict]:
    """Return and distance of one noise-free episode of ``actor`` on ``env``."""
    from cpgrl.cpg.feedback import make_actor_module

    with torch.no_grad():
        td = env.rollout(env.config.max_steps, policy=make_actor_module(actor))
    ret = float(td["next", "reward"].sum())
    return ret, {
        "distance_m": float(td["next", "hip_pos"][-1, 0] - td["hip_pos"][0, 0]),
        "episode_length_s": float(td["next", "time"][-1]),
    }


def run_cmaes(
    env_cfg: VirtualEnvConfig,
    cpg_cfg: CPGConfig,
    actor_cfg: ActorConfig,
    cfg: CMAESConfig,
    seed: int,
    criterion: WalkCriterion | None = None,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Minimise -return over the gains from ``actor_cfg``'s initial gains.

    Returns:
        ``{"walked", "episodes_to_walk", "episodes", "final_gains", "history"}`` with one
        history row per episode (candidate).
    """
    import cma

    criterion = criterion or WalkCriterion()
    env = VirtualBipedEnv(dataclasses.replace(env_cfg, init_noise=0.0), cpg_cfg, seed=seed)
    actor = FeedbackActor(actor_cfg)
    x0 = initial_gains(actor_cfg).double().numpy()
    opts = {"seed": seed + 1, "bounds": [-cfg.bound, cfg.bound], "verbose": -9}
    if cfg.popsize:
        opts["popsize"] = cfg.popsize
    es = cma.CMAEvolutionStrategy(x0, cfg.sigma0, opts)
    history, first_walk, n = [], None, 0
    while n < cfg.episodes and not (cfg.stop_on_walk and first_walk is not None):
        cands = es.ask()
        fits = []
        for x in cands:
            if n >= cfg.episodes:
                break
            t0 = time.perf_counter()
            with torch.no_grad():
                actor.gains.copy_(torch.as_tensor(x, dtype=torch.float32))
            ret, info = episode_return(env, actor)
            fits.append(-ret)
            row = {"episode": n, "return": ret, **info, "wall_s": time.perf_counter() - t0,
                   **{f"a{i + 1}": float(g) for i, g in enumerate(x)}}  # fmt: skip
            history.append(row)
            n += 1
            if progress is not None:
                progress(row)
        if len(fits) < len(cands):
            break
        es.tell(cands, fits)
        with torch.no_grad():  # the mean, in the same box as the candidates and the actor
            actor.gains.copy_(
                torch.as_tensor(np.clip(es.mean, -cfg.bound, cfg.bound), dtype=torch.float32)
            )
        ev = evaluate_walk(env_cfg, cpg_cfg, actor, criterion)
        history[-1].update(eval_walks=ev["walks"], eval_distance_m=ev["distance_m"],
                           eval_speed_mps=ev["mean_speed_mps"], eval_time_s=ev["time_survived_s"])  # fmt: skip
        if ev["walks"] and first_walk is None:
            first_walk = n
    return {
        "walked": first_walk is not None,
        "episodes_to_walk": first_walk,
        "episodes": n,
        "final_gains": [float(g) for g in np.clip(es.mean, -cfg.bound, cfg.bound)],
        "history": history,
        "state": {"es": es, "episodes": n, "first_walk": first_walk},  # picklable, for a checkpoint
    }
