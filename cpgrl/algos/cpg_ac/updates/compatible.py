"""``algo/update=compatible``: Peters & Schaal's episodic natural actor-critic (2008).

The episode returns regressed by least squares on the episodes' compatible features
``sum_t J_t^T eps_t / sigma^2`` and a constant; the weights are the natural gradient
itself (no F^-1 to apply), stepped by a fixed length in the Fisher metric.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from cpgrl.algos.cpg_ac.updates.base import UPDATES, learned
from cpgrl.algos.cpg_ac.updates.dq_du import CPGActorLoss, critic_stats
from cpgrl.algos.cpg_ac.updates.natural import FisherConfig, FisherUpdate, add_flat
from cpgrl.cpg.feedback import FeedbackActor
from cpgrl.validation import check_int


def score(actor: FeedbackActor, td: TensorDictBase, sigma: float) -> torch.Tensor:
    """An episode's compatible features ``sum_t d log pi(u_t | S_t) / dpsi = sum_t J_t^T
    eps_t / sigma^2`` (``eps_t`` the flexor noise it executed), flattened as
    :func:`~cpgrl.algos.cpg_ac.updates.natural.fisher`."""
    params = learned(actor)
    eps = (td["action"] - td["action_mean"])[..., 0::2].detach()
    mean = actor(td["sensors"], td["cpg", "y"])[..., 0::2]
    grads = torch.autograd.grad((mean * eps).sum(), list(params.values()))
    return torch.cat([g.reshape(-1) for g in grads]).double() / max(sigma, 1e-12) ** 2


def compatible_step(actor: FeedbackActor, scores: list, f: torch.Tensor, step: float,
                    scale: float = 1.0) -> dict:  # fmt: skip
    """Least squares ``R_ep ~ psi_ep . w + b`` over the kept episodes; ``w`` is the
    natural gradient, and the step ``scale * step * w / sqrt(w^T F w)`` (the same length
    in the same metric as :func:`~cpgrl.algos.cpg_ac.updates.natural.natural_step`'s)."""
    x = torch.stack([a for a, _ in scores])
    n, p = x.shape
    if n <= p:
        raise ValueError(f"algo/update=compatible regresses {n} episodes on {p} learned "
                         f"parameters and a constant: raise algo.update.window or "
                         f"algo.episodes_per_update above {p}")  # fmt: skip
    y = torch.tensor([r for _, r in scores], dtype=torch.float64)
    xb = torch.cat([x, torch.ones(n, 1, dtype=x.dtype)], dim=1)
    gram = xb.T @ xb
    gram += 1e-9 * float(torch.diagonal(gram).mean()) * torch.eye(p + 1, dtype=x.dtype)
    w = torch.linalg.solve(gram, xb.T @ y)[:p]
    norm = float(torch.sqrt(torch.clamp(w @ f @ w, min=1e-30)))
    add_flat(actor, scale * step * w / norm)
    return {"natural_gradient_norm": norm}


@dataclass
class CompatibleConfig(FisherConfig):
    """``algo/update=compatible``. ``window``: the regression's episodes, the latest (0:
    the update's own ``algo.episodes_per_update``; more reuses older, slightly
    off-policy episodes). It needs more episodes than learned parameters."""

    kind: str = "compatible"
    window: int = 0

    def __post_init__(self):
        super().__post_init__()
        check_int("algo.update.window", self.window, 0)


@UPDATES.register
class CompatibleUpdate(FisherUpdate):
    kind = "compatible"
    Config = CompatibleConfig

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.n_par = sum(q.numel() for q in learned(actor).values())
        if max(cfg.window, algo.episodes_per_update) <= self.n_par:
            raise ValueError(f"algo/update=compatible regresses the returns on {self.n_par} "
                             f"learned parameters and a constant: set algo.update.window or "
                             f"algo.episodes_per_update above {self.n_par}")  # fmt: skip
        self.loss = CPGActorLoss(actor, critic)  # the critic's view only, not a gradient
        self.scores = []  # [(compatible features, return)] of the latest episodes

    def accumulate(self, td, bootstrap, k):
        losses = self.loss(td)
        self.scores.append(
            (score(self.actor, td, self.noise.sigma), float(td["next", "reward"].sum()))
        )
        del self.scores[: -max(self.cfg.window, k)]
        self.add_fisher(td, k)
        return critic_stats(losses)

    def step(self) -> dict:
        # until the window has more episodes than parameters, wait
        stats = ({} if len(self.scores) <= self.n_par else
                 compatible_step(self.actor, self.scores, self.fisher, self.cfg.step,
                                 self.step_scale))  # fmt: skip
        self.fisher = None
        self.zero_grad()
        return stats

    def state_dict(self) -> dict:
        return {**super().state_dict(), "scores": [(a.clone(), r) for a, r in self.scores]}

    def load_state_dict(self, sd: dict) -> None:
        super().load_state_dict(sd)
        self.scores = list(sd["scores"])
