"""``algo/update=natural``: the natural-gradient CPG-actor-critic (Nakamura, Mori, Sato &
Ishii 2005/2007).

The paper's gradient (the NGnet's dQ/du through du/dpsi) preconditioned by the inverse
Fisher information of the Gaussian exploration on u, ``F = E[J^T J] / sigma^2`` with
``J = d mu_flexor / dpsi``, and a step of fixed length ``step`` in that metric.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from cpgrl.algos.cpg_ac.updates.base import UPDATES, ActorUpdate, learned
from cpgrl.algos.cpg_ac.updates.dq_du import CPGActorLoss, dq_du_share
from cpgrl.cpg.feedback import FeedbackActor
from cpgrl.validation import check_choice, check_float


def fisher(actor: FeedbackActor, td: TensorDictBase) -> torch.Tensor:
    """``E_t[J_t^T J_t]`` over a trajectory, ``J_t = d mu_flexor(S_t, y_t) / dpsi``
    ``(6, P)`` (the exploration noise is on the six flexor inputs, the extensors
    mirrored), the learned parameters flattened in ``named_parameters`` order: the
    Fisher information of the Gaussian policy on u, times sigma^2."""
    from torch.func import functional_call, jacrev

    params = learned(actor)

    def mean_flexor(p):
        return functional_call(actor, p, (td["sensors"], td["cpg", "y"]))[..., 0::2]

    jac = jacrev(mean_flexor)(params)  # {name: (T, 6, *shape)}
    j = torch.cat([v.reshape(v.shape[0], 6, -1) for v in jac.values()], dim=-1)  # (T, 6, P)
    return torch.einsum("tip,tiq->pq", j.double(), j.double()) / len(j)


def natural_step(actor: FeedbackActor, f: torch.Tensor, step: float, damping: float,
                 scale: float = 1.0) -> dict:  # fmt: skip
    """``psi += scale * step * F^-1 g / sqrt(g^T F^-1 g)`` with ``g`` the ascent
    direction (minus the accumulated loss gradient) and ``F`` damped (``damping`` times
    the mean of its diagonal): a step of fixed length in the Fisher metric. Returns its
    diagnostics."""
    params = list(learned(actor).values())
    g = -torch.cat([p.grad.reshape(-1) for p in params]).double()
    damp = damping * float(torch.diagonal(f).mean()) + 1e-12
    fd = f + damp * torch.eye(len(f), dtype=f.dtype)
    nat = torch.linalg.solve(fd, g)
    norm = float(torch.sqrt(torch.clamp(g @ nat, min=1e-30)))
    add_flat(actor, scale * step * nat / norm)
    return {"natural_gradient_norm": norm}


def add_flat(actor: FeedbackActor, step: torch.Tensor) -> None:
    """The learned parameters (``named_parameters`` order, flattened) += ``step``."""
    with torch.no_grad():
        i = 0
        for q in learned(actor).values():
            q.add_(step[i : i + q.numel()].reshape(q.shape).to(q.dtype))
            i += q.numel()


@dataclass
class FisherConfig:
    """A step of fixed length in the Fisher metric of the exploration on u.

    Args:
        step: ``sqrt(dpsi^T E[J^T J] dpsi)``, the RMS change of the actor's mean flexor
            input per update (u units; the noise is ``algo.exploration.sigma``).
        fisher_damping: adds this times the mean of F's diagonal to F's diagonal
            (directions the noise does not excite, e.g. W_act's extensor rows).
    """

    kind: str = ""
    step: float = 0.1
    fisher_damping: float = 1e-3

    def __post_init__(self):
        check_float("algo.update.step", self.step, 0.0, lo_open=True)
        check_float("algo.update.fisher_damping", self.fisher_damping, 0.0)


@dataclass
class NaturalConfig(FisherConfig):
    """``algo/update=natural``. ``at``: where the NGnet's dQ/du is taken (as for
    ``dq_du``); ``normalize``: each episode's gradient is its ``"mean"`` over time or its
    ``"sum"`` (the step's length is fixed, but with ``algo.episodes_per_update`` > 1 the
    sum weights longer episodes more, which turns the step)."""

    kind: str = "natural"
    at: str = "executed"
    normalize: str = "mean"

    def __post_init__(self):
        super().__post_init__()
        check_choice("algo.update.at", self.at, ("executed", "policy"))
        check_choice("algo.update.normalize", self.normalize, ("mean", "sum"))


class FisherUpdate(ActorUpdate):
    """What the two natural-gradient updates share: the Fisher information summed over
    the update group, a step in its metric, the action exploration it is the Fisher
    information of."""

    method = "cpg_nac"
    metrics = ("q_mean", "dq_du_norm", "natural_gradient_norm")

    @classmethod
    def check(cls, cfg, algo) -> None:
        if algo.exploration.kind != "action":
            raise ValueError(f"algo/update={cls.kind}'s Fisher information is that of the "
                             "noise on u: use algo/exploration=action with it")  # fmt: skip

    @classmethod
    def check_actor(cls, cfg, algo, actor) -> None:
        if actor.learn_w_act and actor.w_act_entries != "all":
            raise ValueError(f"algo/update={cls.kind} takes its natural step over every "
                             "learned parameter; with actor.w_act_entries=couplings the "
                             "projection afterwards would change its direction and length: "
                             "use algo/update=dq_du, or actor.w_act_entries=all")  # fmt: skip

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.fisher = None  # sum of E[J^T J] / k over the group's episodes
        self.step_scale = 1.0  # algo.step_after_walk once the first walk test passed

    def add_fisher(self, td, k: int) -> None:
        f = fisher(self.actor, td) / k
        self.fisher = f if self.fisher is None else self.fisher + f

    def scale_step(self, factor: float) -> None:
        self.step_scale *= factor

    def state_dict(self) -> dict:
        return {"fisher": None if self.fisher is None else self.fisher.clone(),
                "step_scale": self.step_scale}  # fmt: skip

    def load_state_dict(self, sd: dict) -> None:
        self.fisher = sd["fisher"]
        self.step_scale = sd["step_scale"]


@UPDATES.register
class NaturalUpdate(FisherUpdate):
    kind = "natural"
    Config = NaturalConfig

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.loss = CPGActorLoss(actor, critic, cfg.normalize, cfg.at)

    def accumulate(self, td, bootstrap, k):
        stats = dq_du_share(self.loss, td, k)  # the NGnet's gradient, then its metric
        self.add_fisher(td, k)
        return stats

    def step(self) -> dict:
        stats = natural_step(self.actor, self.fisher, self.cfg.step, self.cfg.fisher_damping,
                             self.step_scale)  # fmt: skip
        self.fisher = None
        self.zero_grad()
        return stats
