"""The CPG-actor-critic's loop (Sato, Nakamura & Ishii 2002): the two phases per batch.

Phase 1 rolls out the virtual system with the actor fixed plus the exploration (TorchRL's
``env.rollout``, to the bit: ``env.fast_rollout``). Phase 2 learns from each episode in
turn: the critic's on-line EM over it in time order towards its n-step target (the critic
does not act, so this equals updating during the rollout), then the actor update's share
(:mod:`cpgrl.algos.cpg_ac.updates`), a step at the end of each update group, the walk
test when due and the result tracker after it. Every simulated second (the episodes, the
walk tests, the result tracker's selection trials) is spent on the run's budget ledger
(:class:`cpgrl.protocol.Ledger`), which records the result at the protocol's budget marks;
the run stops at the last mark.

:func:`train` returns metrics; it writes no files. Logging, progress and checkpoint I/O
are injected (a TorchRL logger, a progress callback, a checkpoint callback).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from cpgrl.algos.cpg_ac.config import AlgoConfig
from cpgrl.algos.cpg_ac.exploration import Exploration, exploration_policy, make_exploration
from cpgrl.algos.cpg_ac.updates import ActorUpdate
from cpgrl.algos.critics import Critic, CriticConfig, make_critic
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import Ledger, ProtocolConfig, ResultTracker, actor_copy, controller_walk_test

log = logging.getLogger(__name__)

# the per-episode metrics of the loop and the walk test (the critic and the update add theirs)
EPISODE_METRICS = ("episode", "return", "distance_m", "episode_length_s", "fell", "blew_up")
EVAL_METRICS = ("eval_walks", "eval_distance_m", "eval_speed_mps", "eval_time_s",
                "select_fraction", "result_episode", "train_sim_s", "eval_sim_s")  # fmt: skip


def metric_names(algo: AlgoConfig, critic: Critic) -> list[str]:
    """Every per-episode metric a run of ``algo`` with ``critic`` reports (the loop's,
    the critic's ``metrics``, the update's ``metrics``, the gains, the walk test's), in
    episodes.csv's order."""
    return [*EPISODE_METRICS, *critic.metrics, *algo.update_class.metrics, "noise_sigma",
            *[f"a{i}" for i in range(1, 9)], *EVAL_METRICS, "wall_s"]  # fmt: skip


@dataclass
class TrainState:
    """Everything a run needs to continue exactly where it stopped."""

    actor: FeedbackActor
    critic: Critic
    update: ActorUpdate
    noise: Exploration
    env: VirtualBipedEnv
    episode: int = 0
    history: list = dataclasses.field(default_factory=list)
    first_walk: int | None = None
    first_walk_gains: list | None = None
    last_eval: int = -(10**9)
    result: dict | None = None  # {"episode", "score", "actor": state dict, "evaluation"}
    first_walk_actor: dict | None = None
    held: int = 0  # walk tests in a row that did not beat a walking result
    settled: dict | None = None  # {"episode", "result_episode"}: where the result settled
    ledger: Ledger | None = None  # the budget spent, and the results at its marks

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "update": self.update.state_dict(),
            # gradients part-way through an episodes_per_update accumulation
            "actor_grads": {
                n: (p.grad.clone() if p.grad is not None else None)
                for n, p in self.actor.named_parameters()
            },  # fmt: skip
            "noise_generator": self.noise.generator.get_state(),
            "noise_sigma": self.noise.sigma,
            "env_rng": self.env._rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "episode": self.episode,
            "history": self.history,
            "first_walk": self.first_walk,
            "first_walk_gains": self.first_walk_gains,
            "last_eval": self.last_eval,
            "result": self.result,
            "first_walk_actor": self.first_walk_actor,
            "held": self.held,
            "settled": self.settled,
            "ledger": self.ledger.state_dict(),
        }

    def load_state_dict(self, sd: dict) -> None:
        if "update" not in sd or "ledger" not in sd:
            raise ValueError("this checkpoint predates the benchmark protocol (issue 33: no "
                             "'ledger' entry); resume it with the cpgrl it was written by")  # fmt: skip
        self.actor.load_state_dict(sd["actor"])
        self.critic.load_state_dict(sd["critic"])
        self.update.load_state_dict(sd["update"])
        for n, p in self.actor.named_parameters():
            g = sd["actor_grads"].get(n)
            p.grad = None if g is None else g.clone()
        self.noise.generator.set_state(sd["noise_generator"])
        self.noise.sigma = sd["noise_sigma"]
        self.env._rng.bit_generator.state = sd["env_rng"]
        torch.set_rng_state(sd["torch_rng"])
        self.episode = sd["episode"]
        self.history = list(sd["history"])
        self.first_walk = sd["first_walk"]
        self.first_walk_gains = sd["first_walk_gains"]
        self.last_eval = sd["last_eval"]
        self.result = sd["result"]
        self.first_walk_actor = sd["first_walk_actor"]
        self.held = sd["held"]
        self.settled = sd["settled"]
        self.ledger.load_state_dict(sd["ledger"])


def build(env_cfg: VirtualEnvConfig, cpg_cfg: CPGConfig, actor_cfg: ActorConfig,
          critic_cfg: CriticConfig, algo: AlgoConfig, seed: int,
          protocol: ProtocolConfig | None = None) -> TrainState:  # fmt: skip
    """Construct a fresh run: env, actor, critic, exploration, update (all seeded), and
    the budget ledger of ``protocol``'s marks."""
    algo.update_class.check_actor(algo.update, algo, actor_cfg)
    if 0 < algo.episode_s_after_walk < env_cfg.episode_s:
        raise ValueError(f"algo.episode_s_after_walk={algo.episode_s_after_walk} lengthens the "
                         f"training episodes after the first walk: set it above "
                         f"env.episode_s={env_cfg.episode_s}, or 0 (off)")  # fmt: skip
    torch.manual_seed(seed)
    bs = (algo.rollout_batch,) if algo.rollout_batch > 1 else ()
    env = VirtualBipedEnv(env_cfg, cpg_cfg, batch_size=bs, seed=seed)
    actor = FeedbackActor(actor_cfg)
    critic = make_critic(critic_cfg)
    noise = make_exploration(algo.exploration, seed)
    update = algo.update_class(algo.update, actor, critic, noise, algo)
    ledger = Ledger((protocol or ProtocolConfig()).budgets_s())
    return TrainState(actor, critic, update, noise, env, ledger=ledger)


def train(
    state: TrainState,
    algo: AlgoConfig,
    criterion: WalkCriterion | None = None,
    protocol: ProtocolConfig | None = None,
    logger=None,
    progress: Callable[[dict], None] | None = None,
    checkpoint: Callable[[TrainState], None] | None = None,
) -> dict:
    """Run episodes ``state.episode .. algo.episodes - 1``.

    Args:
        state: from :func:`build` (or resumed with ``state.load_state_dict``).
        algo: :class:`AlgoConfig` (the walk tests run on the state's env: its config and
            its basic CPG, given once when the env was built).
        criterion: the walk test; protocol: the benchmark protocol (its selection set
            ranks the walking controllers for the result; its budget marks are the
            ledger's, given at :func:`build`).
        logger: a TorchRL logger (``log_scalar(name, value, step)``), optional.
        progress: called with each episode's metrics.
        checkpoint: called with the state every ``algo.checkpoint_every`` episodes and at
            the end.

    Returns:
        ``{"walked", "episodes_to_walk", "episodes", "final_gains", "first_walk_gains",
        "result", "settled", "stopped_early", "budget", "anytime", "history"}``: the
        learning is not
        monotone (a run that walked may stop walking later), so the first passing
        controller and the run's result (the best by the evaluation, see
        :class:`~cpgrl.algos.cpg_ac.result.ResultTracker`) are kept beside the final
        one. ``result`` is ``{"episode", "gains", "w_act", "evaluation", "score"}``
        (None if no walk test ran).
    """
    tracker = ResultTracker(protocol or ProtocolConfig(), criterion or WalkCriterion(),
                            state.env.config, state.env.cpg_config, algo.result_every,
                            algo.settle_after, algo.rollout_batch)  # fmt: skip
    policy = exploration_policy(state.actor, state.noise)
    # a resumed run that had already stopped (its first walk, or settled) learns no more
    while state.episode < algo.episodes and not _should_stop(state, algo):
        _set_episode_length(state, algo)  # from the state: a resumed run gets it back
        t0 = time.perf_counter()
        episodes = _rollout(state, algo, policy)  # --- phase 1
        wall_rollout = (time.perf_counter() - t0) / len(episodes)
        start = state.episode
        any_survived = any(not bool(td[-1]["next", "terminated"]) for td in episodes)
        for td in episodes:  # --- phase 2, an episode at a time
            if state.episode >= algo.episodes:
                break
            t1 = time.perf_counter()
            m = _learn(state, algo, tracker, policy, td, any_survived)
            m["wall_s"] = wall_rollout + time.perf_counter() - t1
            state.history.append(m)
            state.episode += 1
            _log(logger, m)
            if progress is not None:
                progress(m)
            if _should_stop(state, algo):
                break
        # checkpoints only between batches (a resumed run then re-rolls nothing)
        every = algo.checkpoint_every
        if checkpoint is not None and state.episode // every > start // every:
            checkpoint(state)
        if _should_stop(state, algo):
            break
    if checkpoint is not None:
        checkpoint(state)  # the ledger as spent: a resume with a larger budget goes on
    ledger = copy.deepcopy(state.ledger)
    ledger.finish(lambda: tracker.current(state))  # a run that stopped early keeps its result
    return _outcome(state, algo, ledger)


def _rollout(state: TrainState, algo: AlgoConfig, policy) -> list[TensorDictBase]:
    """Phase 1: a batch of ``algo.rollout_batch`` episodes with the actor fixed, plus the
    exploration; each episode's (the batch's) noise starts afresh."""
    env = state.env
    state.noise.restart()
    state.update.start_batch()
    with torch.no_grad():
        if algo.rollout_batch == 1:
            return [env.fast_rollout(policy, env.config.max_steps)]
        # side by side; a finished sub-env waits (torchrl's partial steps)
        tds = env.fast_rollout(policy, env.config.max_steps, until="all")
        done = tds["next", "done"][..., 0]
        ends = [int(torch.nonzero(d)[0]) + 1 if d.any() else len(d) for d in done]
        return [tds[j, :end] for j, end in enumerate(ends)]


def _learn(state: TrainState, algo: AlgoConfig, tracker: ResultTracker, policy, td,
           batch_survived: bool) -> dict:  # fmt: skip
    """Phase 2 on one rolled-out episode: the critic's pass, the actor update's share (and
    its step, at the end of an ``episodes_per_update`` group), the walk test when due (at
    the end of a batch of rollouts: when it crossed a multiple of ``eval_every``, or
    when an episode of the batch (``batch_survived``) reached the time limit).
    Returns the episode's metrics."""
    ep = state.episode
    actor, critic, update = state.actor, state.critic, state.update
    last = td[-1]["next"]
    bootstrap = _bootstrap(state, policy, td)
    cstats = critic.update(td, bootstrap, algo.gamma, algo.nstep)  # on-line EM, in time order
    if ep >= algo.critic_warmup:
        k = algo.episodes_per_update
        lstats = update.accumulate(td, bootstrap, k)
        if (ep - algo.critic_warmup + 1) % k == 0:
            lstats.update(update.step())
            actor.clip_()
    else:  # the actor waits: the critic's view of the episode is not computed (NaN), as before
        lstats = {k: float("nan") for k in ("q_mean", "dq_du_norm") if k in update.metrics}
    current = lambda: tracker.current(state)  # noqa: E731
    state.ledger.spend("train", float(td["next", "time"][-1]), current, episodes=1)
    n = algo.rollout_batch  # a batch's rollouts all drew with its first sigma: decay after
    if (ep + 1) % n == 0:  # the batch (by decay^n: the same schedule), so the score divides by it
        ex = algo.exploration
        state.noise.sigma = max(ex.min, state.noise.sigma * ex.decay**n)
    hip_x = td["next", "hip_pos"][:, 0]
    m = {
        "episode": ep,
        "return": float(td["next", "reward"].sum()),
        "distance_m": float(hip_x[-1] - td["hip_pos"][0, 0]),
        "episode_length_s": float(td["next", "time"][-1]),
        "fell": bool(last["fall"]),
        "blew_up": bool(last["nonfinite"]),
        **cstats,
        **lstats,
        "noise_sigma": state.noise.sigma,
        **{f"a{i + 1}": float(g) for i, g in enumerate(actor.gains.detach())},
    }
    # with a batch of rollouts the actor only changes between batches: test there
    due = (ep + 1) % algo.eval_every < n
    gap_ok = ep - state.last_eval >= algo.eval_min_gap
    # once the budget's last mark is reached nothing more is spent (the result stays the
    # one recorded there)
    if (ep + 1) % n == 0 and (due or (batch_survived and gap_ok)) and not state.ledger.exhausted:
        ev, _ = controller_walk_test(state.env.config, state.env.cpg_config, actor,
                                     tracker.criterion, tracker.protocol)  # fmt: skip
        state.ledger.spend("eval", ev["sim_s"], current)
        state.last_eval = ep
        m.update(eval_walks=ev["walks"], eval_distance_m=ev["distance_m"],
                 eval_speed_mps=ev["mean_speed_mps"], eval_time_s=ev["time_survived_s"])  # fmt: skip
        first = ev["walks"] and state.first_walk is None
        if first:
            _first_walk(state, algo, ep)
        tracker.track(state, actor, ev, first, ep, m, state.ledger)
    m.update(train_sim_s=state.ledger.train_s, eval_sim_s=state.ledger.eval_s)
    return m


def _first_walk(state: TrainState, algo: AlgoConfig, ep: int) -> None:
    """The walk test passed for the first time after episode ``ep``: record it, and
    change the step and the exploration as ``algo`` says (both saved with the state)."""
    state.first_walk = ep + 1  # episodes of learning before the passed test
    if algo.step_after_walk != 1.0:
        state.update.scale_step(algo.step_after_walk)
    ex = algo.exploration
    if ex.after_walk != 1.0:
        state.noise.sigma = max(ex.min, state.noise.sigma * ex.after_walk)
    state.first_walk_gains = [float(g) for g in state.actor.gains.detach()]
    state.first_walk_actor = actor_copy(state.actor)
    log.info("walks after %d episodes: gains %s", ep + 1, state.actor.gains.tolist())


def _bootstrap(state: TrainState, policy, td: TensorDictBase) -> TensorDictBase | None:
    """The step after an episode's last (None where it terminated), with the actor's
    action and its exploration: exploring in the gains, that episode's own ``a + delta_j``
    (the behaviour policy of its rollout), whatever the batch it ran in."""
    last = td[-1]["next"]
    if bool(last["terminated"]):
        return None
    with torch.no_grad():
        if "gain_noise" in td.keys():
            state.noise.hold(td[-1]["gain_noise"])
        return policy(last.clone())


def _log(logger, m: dict) -> None:
    if logger is None:
        return
    for k, v in m.items():
        if isinstance(v, (int, float, bool)) and k != "episode" and v is not None:
            fv = float(v)
            if math.isfinite(fv):
                logger.log_scalar(k, fv, step=m["episode"])


def _set_episode_length(state: TrainState, algo: AlgoConfig) -> None:
    """``algo.episode_s_after_walk``: the training episodes' length once the walk test
    first passed (the env's time limit; the walk test and the evaluations set their own)."""
    s = algo.episode_s_after_walk
    if s > 0 and state.first_walk is not None and state.env.config.episode_s != s:
        state.env.config = dataclasses.replace(state.env.config, episode_s=s)


def _should_stop(state: TrainState, algo: AlgoConfig) -> bool:
    if state.ledger.exhausted:  # the budget's last mark is spent
        return True
    if algo.stop_on_walk and state.first_walk is not None:
        return True
    return algo.stop_when_settled and state.settled is not None


def _outcome(state: TrainState, algo: AlgoConfig, ledger: Ledger) -> dict:
    learns_w = bool(state.actor.config.learn_w_act)
    result = None
    if state.result is not None:
        r = state.result
        result = {"episode": r["episode"], "score": r["score"], "evaluation": r["evaluation"],
                  "gains": [float(g) for g in r["actor"]["gains"]],
                  "w_act": r["actor"]["w_act"].tolist() if learns_w else None}  # fmt: skip
    return {
        "walked": state.first_walk is not None,
        "episodes_to_walk": state.first_walk,
        "episodes": state.episode,
        "final_gains": [float(g) for g in state.actor.gains.detach()],
        "final_w_act": state.actor.w_act.detach().tolist() if learns_w else None,
        "first_walk_gains": state.first_walk_gains,
        "first_walk_w_act": (
            state.first_walk_actor["w_act"].tolist()
            if learns_w and state.first_walk_actor
            else None
        ),  # fmt: skip
        "result": result,
        "settled": state.settled,
        "stopped_early": _should_stop(state, algo) and state.episode < algo.episodes,
        "budget": ledger.summary(),
        "anytime": ledger.anytime,
        "history": state.history,
    }
