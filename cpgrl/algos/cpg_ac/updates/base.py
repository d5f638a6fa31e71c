"""The actor update's interface: what phase 2 of each episode does with the actor.

An update accumulates one episode at a time (:meth:`ActorUpdate.accumulate`, after the
critic's pass over it) and steps when the loop says an update group of
``algo.episodes_per_update`` episodes is complete (:meth:`ActorUpdate.step`); it owns
whatever it needs between the two (an optimiser, a Fisher matrix, a window of scores)
and saves it (:meth:`state_dict`). A new update is one module with a subclass
registered in :data:`UPDATES` and one preset yaml that selects it (docs/architecture.md).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDictBase

from cpgrl.algos.cpg_ac.parts import Registry
from cpgrl.algos.critics import Critic
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.validation import check_choice, check_float

UPDATES = Registry("update")


class ActorUpdate(ABC):
    """One actor update rule.

    Class attributes:
        kind: its name in ``algo/update=<kind>``; Config: its config dataclass (a
            ``kind`` field defaulting to ``kind``, then its own keys only).
        method: the method a run of it reports (``summary.json``'s ``method``).
        metrics: the per-episode metric names it reports (episodes.csv's columns).

    Args:
        cfg: its ``Config``; actor, critic, noise: the run's parts; algo: the loop's
            config (``gamma``, ``nstep``, ``rollout_batch`` where an update needs them).
    """

    kind: ClassVar[str]
    Config: ClassVar[type]
    method: ClassVar[str] = "cpg_actor_critic"
    metrics: ClassVar[tuple[str, ...]] = ()

    def __init__(self, cfg, actor: FeedbackActor, critic: Critic, noise, algo):
        self.cfg, self.actor, self.critic, self.noise, self.algo = cfg, actor, critic, noise, algo

    @classmethod
    def check(cls, cfg, algo) -> None:
        """Refuse a combination with the loop's config or its exploration (``algo``:
        the ``AlgoConfig`` being built) that this update cannot learn from."""
        return None  # (a hook: none by default)

    @classmethod
    def check_actor(cls, cfg, algo, actor: ActorConfig) -> None:
        """Refuse an actor this update cannot learn (e.g. a ``W_act`` it gets no
        gradient for)."""
        return None

    def start_batch(self) -> None:
        """A batch of ``algo.rollout_batch`` rollouts begins."""
        return None

    @abstractmethod
    def accumulate(self, td: TensorDictBase, bootstrap: TensorDictBase | None, k: int) -> dict:
        """Take one episode (its critic pass done): add its share (``1/k``) to the
        update. Returns its metrics (floats)."""

    @abstractmethod
    def step(self) -> dict:
        """End an update group: move the actor (the loop then clips it to its box) and
        clear what was accumulated. Returns its metrics."""

    @abstractmethod
    def scale_step(self, factor: float) -> None:
        """Multiply the step size by ``factor`` from now on (``algo.step_after_walk``)."""

    @abstractmethod
    def state_dict(self) -> dict: ...

    @abstractmethod
    def load_state_dict(self, sd: dict) -> None: ...

    def zero_grad(self) -> None:
        for p in self.actor.parameters():
            p.grad = None


def learned(actor: FeedbackActor) -> dict:
    """The actor's learned parameters, by name (``named_parameters`` order)."""
    return {n: p for n, p in actor.named_parameters() if p.requires_grad}


@dataclass
class StepConfig:
    """An update that moves the actor with a torch optimiser.

    Args:
        lr: the step size; optimizer: ``"adam"`` or ``"sgd"``.
    """

    kind: str = ""
    lr: float = 0.03
    optimizer: str = "adam"

    def __post_init__(self):
        check_float("algo.update.lr", self.lr, 0.0, lo_open=True)
        check_choice("algo.update.optimizer", self.optimizer, ("sgd", "adam"))


@dataclass
class GradientConfig(StepConfig):
    """A gradient in every learned parameter, ``W_act`` included.

    Args:
        w_act_lr_scale: a learned ``W_act``'s step size is ``lr`` times this.
        normalize: ``"mean"`` (divide the summed gradient by the trajectory length) or
            ``"sum"`` (the paper's eq. 9 as written).
    """

    w_act_lr_scale: float = 1.0
    normalize: str = "mean"

    def __post_init__(self):
        super().__post_init__()
        check_float("algo.update.w_act_lr_scale", self.w_act_lr_scale, 0.0, lo_open=True)
        check_choice("algo.update.normalize", self.normalize, ("mean", "sum"))


class OptimizerUpdate(ActorUpdate):
    """An update whose step is a torch optimiser's (the gradients accumulate in the
    actor's ``.grad`` over the group, ``1/k`` each)."""

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        scale = getattr(cfg, "w_act_lr_scale", 1.0)
        if actor.config.learn_w_act and scale != 1.0:  # W_act its own step size
            params = [{"params": [actor.gains]},
                      {"params": [actor.w_act], "lr": cfg.lr * scale}]  # fmt: skip
        else:
            params = [p for p in actor.parameters() if p.requires_grad]
        opt_cls = torch.optim.SGD if cfg.optimizer == "sgd" else torch.optim.Adam
        self.optimizer = opt_cls(params, lr=cfg.lr)

    def step(self) -> dict:
        self.optimizer.step()
        self.optimizer.zero_grad()
        return {}

    def scale_step(self, factor: float) -> None:  # the lr is saved with the optimiser
        for group in self.optimizer.param_groups:
            group["lr"] *= factor

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        self.optimizer.load_state_dict(sd["optimizer"])
