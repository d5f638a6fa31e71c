"""A test double of a new actor update, kept outside the package: the paper's dQ/du
gradient with its sign flipped (descent on sum_t Q), stepped by plain SGD. It is the
whole of what a new update needs (tests/test_learner_parts.py): a registered subclass
with a kind, a config, its metric names and the two phase-2 calls."""

from __future__ import annotations

from dataclasses import dataclass

from cpgrl.algos.cpg_ac.updates import UPDATES, CPGActorLoss, OptimizerUpdate
from cpgrl.algos.cpg_ac.updates.base import StepConfig


@dataclass
class FlipConfig(StepConfig):
    kind: str = "dq_du_flipped"
    optimizer: str = "sgd"


@UPDATES.register
class FlipUpdate(OptimizerUpdate):
    kind = "dq_du_flipped"
    Config = FlipConfig
    metrics = ("q_mean", "flipped_norm")

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.loss = CPGActorLoss(actor, critic)

    def accumulate(self, td, bootstrap, k):
        losses = self.loss(td)
        (-losses["loss_actor"] / k).backward()
        return {"q_mean": float(losses["q_mean"]), "flipped_norm": float(losses["dq_du_norm"])}
