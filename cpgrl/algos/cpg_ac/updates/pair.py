"""``algo/update=pair``: the likelihood-ratio actor with a mirrored pair's mean return as
its baseline (exploring in the gains, ``algo.exploration.antithetic=true``).

Each pair ``(a + delta, a - delta)`` steps the gains by ``mean_t (G_t^+ - G_t^-) delta /
sigma^2``, ``G_t`` the n-step return the critic bootstraps. The pair's mean is even in
``delta``, so it is a zero-mean baseline for the score ``delta / sigma^2``, which the
critic's ``V(S_t)`` is not (the state the perturbed gains led to depends on ``delta``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn import functional as F

from cpgrl.algos.cpg_ac.updates.advantage import check_scored, nstep_advantage
from cpgrl.algos.cpg_ac.updates.base import UPDATES, OptimizerUpdate, StepConfig


def pair_backward(pending: list, actor, critic, sigma: float, gamma: float, nstep: int,
                  k: int) -> float:  # fmt: skip
    """The actor gradient of a batch's mirrored pairs, accumulated (``/ k``, as each
    episode's loss is). ``pending`` holds the batch's ``(td, bootstrap)`` in rollout
    order (rollout ``j + m`` ran ``-delta_j``); the returns ``G_t`` of both are taken with
    the critic as it is now, after the batch's passes, and the shorter (fallen)
    episode's are zero past its end. Per pair: the loss ``-mean_t (G^+_t - G^-_t) (a .
    delta) / sigma^2 / k``, the two episodes' advantage losses with ``A_t = +-(G^+_t -
    G^-_t) / 2``. Returns the mean ``|A_t|`` over the pairs."""
    sigma2 = max(sigma, 1e-12) ** 2
    m = len(pending) // 2
    sizes = []
    for (tp, bp), (tm, bm) in zip(pending[:m], pending[m:]):
        delta = tp[0]["gain_noise"]
        if not torch.equal(tm[0]["gain_noise"], -delta):
            raise RuntimeError("algo/update=pair: rollouts j and j + m of a batch must run "
                               "+delta and -delta (GainNoise with antithetic=True)")  # fmt: skip
        gp = nstep_advantage(critic, tp, bp, gamma, nstep)["return"]
        gm = nstep_advantage(critic, tm, bm, gamma, nstep)["return"]
        n = max(len(gp), len(gm))
        d = F.pad(gp, (0, n - len(gp))) - F.pad(gm, (0, n - len(gm)))
        dot = (actor.gains * delta.detach()).sum()
        (-d.mean() * dot / sigma2 / k).backward()
        sizes.append(float(d.abs().mean()) / 2)
    return sum(sizes) / len(sizes)


@dataclass
class PairConfig(StepConfig):
    """``algo/update=pair``: ``lr`` and ``optimizer`` (the gains only; the step is a
    mean over the longer episode of each pair)."""

    kind: str = "pair"


@UPDATES.register
class PairUpdate(OptimizerUpdate):
    kind = "pair"
    Config = PairConfig
    metrics = ("q_mean", "advantage_mean")

    @classmethod
    def check(cls, cfg, algo) -> None:
        ex = algo.exploration
        if not (ex.kind == "gains" and ex.antithetic):
            raise ValueError("algo/update=pair is the mean return of a mirrored pair of gain "
                             "perturbations: it needs algo/exploration=gains and "
                             "algo.exploration.antithetic=true")  # fmt: skip
        check_scored(cls.kind, algo)

    @classmethod
    def check_actor(cls, cfg, algo, actor) -> None:
        if actor.learn_w_act:
            raise ValueError("algo/update=pair steps the gains only (its exploration is in "
                             "the gains): set actor.learn_w_act=false")  # fmt: skip

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.pending = []  # the batch's (td, bootstrap) so far (empty between batches)

    def start_batch(self) -> None:
        self.pending = []

    def accumulate(self, td, bootstrap, k):
        nstep_advantage(self.critic, td, bootstrap, self.algo.gamma, self.algo.nstep)
        self.pending.append((td, bootstrap))
        stats = {"q_mean": float(td["value"].mean())}
        if len(self.pending) == self.algo.rollout_batch:  # the batch's critic passes are done
            stats["advantage_mean"] = pair_backward(
                self.pending, self.actor, self.critic, self.noise.sigma, self.algo.gamma,
                self.algo.nstep, k)  # fmt: skip
        return stats
