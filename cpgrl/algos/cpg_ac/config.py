"""The learner's config: the loop's own choices, and the two parts it selects by kind
(``algo/exploration``, ``algo/update``); the critic has its own group (``critic``).
The 2002 paper leaves these choices open; docs/learning.md measures them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from cpgrl.algos.cpg_ac.exploration import EXPLORATIONS
from cpgrl.algos.cpg_ac.parts import typed_part
from cpgrl.algos.cpg_ac.updates import UPDATES
from cpgrl.validation import check_float, check_int


@dataclass
class AlgoConfig:
    """The CPG-actor-critic's loop.

    Args:
        exploration: how a rollout explores, ``algo/exploration=action`` (the paper's:
            noise on u) or ``gains`` (:mod:`cpgrl.algos.cpg_ac.exploration`): a mapping
            ``{kind: ..., <its keys>}`` or its config dataclass; None: ``action``.
        update: the actor update, ``algo/update=dq_du`` (the paper's eq. 9),
            ``advantage``, ``pair``, ``natural`` or ``compatible``
            (:mod:`cpgrl.algos.cpg_ac.updates`, each with its own keys); None: ``dq_du``.
        episodes: the budget.
        gamma: discount per RL step (0.985 per 30 ms: a horizon of about 2 s).
        nstep: the critic's target: 1 is the paper's Sarsa, n > 1 the n-step return.
        critic_warmup: episodes of critic learning before the actor moves.
        episodes_per_update: one actor step per this many episodes (each episode's
            share taken with the critic as it was after that episode).
        rollout_batch: roll this many episodes out side by side (one batched env, the
            same actor, each its own noise), then learn from them in turn, as for
            sequential episodes. ``episodes_per_update`` must be a multiple of it (the
            actor cannot change inside a batch). 1 (the paper's loop): one at a time.
        step_after_walk: once the walk test first passes, the update's step (a torch
            optimiser's learning rate, or the natural step) is multiplied by this.
        episode_s_after_walk: once the walk test first passes, training episodes last
            this long (s; 0: ``env.episode_s`` throughout): the walk test runs 20 s while
            a training episode runs 5 s, and a learner climbing the 5 s return can move a
            walking controller to one that falls after 5 s.
        eval_every: run the walk test every this many episodes, and also after any
            episode that reaches the time limit (at most once per ``eval_min_gap``).
        result_every, settle_after: the result tracker's
            (:class:`cpgrl.protocol.ResultTracker`): a controller that passes the walk
            test is put through the protocol's selection set at its first pass and then
            at most every ``result_every`` episodes (each costs budget); a walking result
            not beaten for ``settle_after`` walk tests in a row is settled. Only which
            controller is kept changes, never the learning.
        stop_when_settled: end training there (False: run the whole budget).
        stop_on_walk: end training at the first passed walk test.
        checkpoint_every: call the checkpoint callback every this many episodes.
    """

    exploration: Any = None
    update: Any = None
    PARTS: ClassVar[tuple[str, ...]] = ("exploration", "update")  # chosen by kind
    episodes: int = 3000
    gamma: float = 0.985
    nstep: int = 10
    critic_warmup: int = 0
    episodes_per_update: int = 1
    rollout_batch: int = 1
    step_after_walk: float = 1.0
    episode_s_after_walk: float = 0.0
    eval_every: int = 10
    eval_min_gap: int = 10
    result_every: int = 100
    settle_after: int = 20
    stop_when_settled: bool = True
    stop_on_walk: bool = False
    checkpoint_every: int = 50

    def __post_init__(self):
        self.exploration = typed_part("algo.exploration", self.exploration, EXPLORATIONS, "action")
        self.update = typed_part("algo.update", self.update, UPDATES, "dq_du")
        check_int("algo.episodes", self.episodes, 1)
        check_float("algo.gamma", self.gamma, 0.0, 1.0, lo_open=True)
        check_int("algo.nstep", self.nstep, 1)
        check_float("algo.step_after_walk", self.step_after_walk, 0.0, lo_open=True)
        check_float("algo.episode_s_after_walk", self.episode_s_after_walk, 0.0)
        check_int("algo.critic_warmup", self.critic_warmup, 0)
        check_int("algo.episodes_per_update", self.episodes_per_update, 1)
        check_int("algo.rollout_batch", self.rollout_batch, 1)
        check_int("algo.eval_every", self.eval_every, 1)
        check_int("algo.eval_min_gap", self.eval_min_gap, 0)
        check_int("algo.result_every", self.result_every, 1)
        check_int("algo.settle_after", self.settle_after, 1)
        check_int("algo.checkpoint_every", self.checkpoint_every, 1)
        if self.exploration.antithetic and (self.rollout_batch < 2 or self.rollout_batch % 2):
            raise ValueError(f"algo.exploration.antithetic=true pairs rollouts of one batch: set "
                             f"algo.rollout_batch to an even number (got {self.rollout_batch})")  # fmt: skip
        if self.exploration.antithetic and self.critic_warmup % self.rollout_batch:
            raise ValueError(f"algo.exploration.antithetic=true: algo.critic_warmup "
                             f"({self.critic_warmup}) must be a multiple of algo.rollout_batch "
                             f"({self.rollout_batch}), or the actor's updates would split a "
                             "mirrored pair")  # fmt: skip
        if self.episodes_per_update % self.rollout_batch:
            raise ValueError(
                f"algo.rollout_batch ({self.rollout_batch}) must divide "
                f"algo.episodes_per_update ({self.episodes_per_update}): the actor is "
                "updated only between batches; set algo.episodes_per_update="
                f"{self.rollout_batch} for one update per batch"
            )
        self.update_class.check(self.update, self)

    @property
    def update_class(self):
        return UPDATES[self.update.kind]

    @property
    def method(self) -> str:
        """The method a run reports: ``cpg_actor_critic``, or ``cpg_nac`` for the
        natural-gradient updates."""
        return self.update_class.method

    @property
    def variant(self) -> str:
        """The parts, as a run record names them: ``<update>/<exploration>``."""
        return f"{self.update.kind}/{self.exploration.kind}"


# --- run folders written before the learner had parts (their config.yaml's algo is flat)

# the flat keys each part took over, as (old key, new key)
_LEGACY_EXPLORATION = (("noise_sigma", "sigma"), ("noise_decay", "decay"), ("noise_min", "min"),
                       ("noise_antithetic", "antithetic"), ("noise_after_walk", "after_walk"))  # fmt: skip
_LEGACY_UPDATE = {
    "dq_du": (("actor_lr", "lr"), ("optimizer", "optimizer"), ("w_act_lr_scale", "w_act_lr_scale"),
              ("grad_normalize", "normalize"), ("grad_at", "at")),
    "advantage": (("actor_lr", "lr"), ("optimizer", "optimizer"),
                  ("w_act_lr_scale", "w_act_lr_scale"), ("grad_normalize", "normalize")),
    "pair": (("actor_lr", "lr"), ("optimizer", "optimizer")),
    "natural": (("natural_step", "step"), ("fisher_damping", "fisher_damping"), ("grad_at", "at"),
                ("grad_normalize", "normalize")),
    "compatible": (("natural_step", "step"), ("fisher_damping", "fisher_damping"),
                   ("nac_window", "window")),
}  # fmt: skip
LEGACY_KEYS = frozenset({"name", "actor_signal", "baseline", "nac_critic", "noise_corr",
                         *(o for o, _ in _LEGACY_EXPLORATION),
                         *(o for keys in _LEGACY_UPDATE.values() for o, _ in keys)})  # fmt: skip


def is_legacy(algo: Mapping) -> bool:
    """An ``algo`` mapping in the flat layout of the learner before its parts."""
    return any(k in LEGACY_KEYS for k in algo)


def from_legacy(algo: Mapping) -> dict:
    """The flat ``algo`` of a run folder written before the learner had parts, in today's
    layout: the same learner (the identity test's golden config.yaml files, written by
    that code, type to the configs that reproduce their runs). A flag its variant ignored
    then (the natural step's ``actor_lr``, the paper's ``baseline``) is dropped; so is the
    compatible critic's ``grad_at``, which moved only its logged ``dq_du_norm``.

    Raises:
        ValueError: ``name=cpg_nac`` with ``actor_signal=advantage``, which ran a natural
            step of the likelihood-ratio gradient: an update with no counterpart today."""
    old = dict(algo)
    name, signal = old.pop("name", "cpg_actor_critic"), old.pop("actor_signal", "dq_du")
    baseline, nac = old.pop("baseline", "critic"), old.pop("nac_critic", "ngnet")
    if name == "cpg_nac" and signal == "advantage":
        raise ValueError("algo.name=cpg_nac with algo.actor_signal=advantage (a run from before "
                         "the learner had parts) ran a natural step of the likelihood-ratio "
                         "gradient, an update that has no counterpart now: this folder cannot "
                         "be read by this cpgrl")  # fmt: skip
    if name == "cpg_nac":
        kind = "compatible" if nac == "compatible" else "natural"
    elif signal == "advantage":
        kind = "pair" if baseline == "pair" else "advantage"
    else:
        kind = "dq_du"
    ex_kind = old.pop("exploration", "action")
    exploration = {"kind": ex_kind, **{new: old[o] for o, new in _LEGACY_EXPLORATION if o in old}}
    corr = old.pop("noise_corr", 0.0)
    if ex_kind == "action":
        exploration["corr"] = corr
    update = {"kind": kind, **{new: old[o] for o, new in _LEGACY_UPDATE[kind] if o in old}}
    rest = {k: v for k, v in old.items() if k not in LEGACY_KEYS}
    return {"exploration": exploration, "update": update, **rest}
