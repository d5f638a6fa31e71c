"""``algo/update=dq_du``: the paper's actor (Sato, Nakamura & Ishii 2002, eq. 9).

Gradient ascent on ``sum_t Q(z_t)`` through u: ``dQ/du`` from the critic, ``du/dpsi`` by
autograd through the actor (:class:`CPGActorLoss`, a TorchRL ``LossModule``), stepped by
a torch optimiser.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from cpgrl.algos.cpg_ac.updates.base import UPDATES, GradientConfig, OptimizerUpdate
from cpgrl.algos.critics import Critic
from cpgrl.cpg.feedback import FeedbackActor
from cpgrl.validation import check_choice


class CPGActorLoss(LossModule):
    """Phase 2's objective: ``-(1/T) sum_t dQ/du(z_t) . u_psi(S_t, y_t)``.

    Its gradient in psi is ``-(1/T) sum_t dQ/du . du/dpsi`` (Sato et al. 2002, eq. 9), with
    ``dQ/du`` from the critic (held constant, :meth:`Critic.action_gradient`) and
    ``du/dpsi`` by autograd through the actor. Reads ``"sensors"``, ``("cpg", "y")`` and
    what the critic reads of a trajectory.

    Args:
        actor: the :class:`FeedbackActor`; critic: a :class:`~cpgrl.algos.critics.Critic`;
        normalize: ``"mean"`` or ``"sum"`` over time;
        grad_at: ``"executed"`` (dQ/du at the saved z, noise included: the paper's eq. 9)
            or ``"policy"`` (at u = pi(S), the deterministic policy gradient's point;
            the critic refuses it unless its action block is ``u - pi(S)``).
    """

    def __init__(self, actor: FeedbackActor, critic: Critic, normalize: str = "mean",
                 grad_at: str = "executed"):  # fmt: skip
        super().__init__()
        self.actor = actor
        self.critic = critic
        self.normalize = normalize
        self.grad_at = grad_at

    def forward(self, td: TensorDictBase) -> TensorDict:
        with torch.no_grad():
            g = self.critic.action_gradient(td, at=self.grad_at)  # dQ/du, (T, 12)
            q = self.critic.q(td)
        u = self.actor(td["sensors"], td["cpg", "y"])
        surrogate = (g * u).sum(-1)
        total = surrogate.mean() if self.normalize == "mean" else surrogate.sum()
        return TensorDict(
            {"loss_actor": -total, "q_mean": q.mean().float(), "dq_du_norm": g.norm(dim=-1).mean()},
            batch_size=[],
        )


@dataclass
class DqDuConfig(GradientConfig):
    """``algo/update=dq_du`` (the default).

    Args:
        at: where dQ/du is taken: ``"executed"`` (the paper's) or ``"policy"``
            (see :class:`CPGActorLoss`).
    """

    kind: str = "dq_du"
    at: str = "executed"

    def __post_init__(self):
        super().__post_init__()
        check_choice("algo.update.at", self.at, ("executed", "policy"))


def critic_stats(losses) -> dict:
    """The critic's view of the episode every dQ/du-based update reports."""
    return {"q_mean": float(losses["q_mean"]), "dq_du_norm": float(losses["dq_du_norm"])}


def dq_du_share(loss: CPGActorLoss, td, k: int) -> dict:
    """One episode's share of the paper's gradient: ``1/k`` of it into the actor's
    ``.grad`` (accumulated over an update group of ``k``), and the critic's view."""
    losses = loss(td)
    (losses["loss_actor"] / k).backward()
    return critic_stats(losses)


@UPDATES.register
class DqDuUpdate(OptimizerUpdate):
    kind = "dq_du"
    Config = DqDuConfig
    metrics = ("q_mean", "dq_du_norm")

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.loss = CPGActorLoss(actor, critic, cfg.normalize, cfg.at)

    def accumulate(self, td, bootstrap, k):
        return dq_du_share(self.loss, td, k)
