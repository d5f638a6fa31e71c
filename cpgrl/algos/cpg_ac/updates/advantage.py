"""``algo/update=advantage``: the likelihood-ratio actor-critic.

The actor follows the n-step return the critic trains on, minus the critic's value of
the state at the actor's own action, times the score of the executed exploration
(:class:`CPGAdvantageLoss`); it uses the critic only as a baseline and a bootstrap,
not its action dependence.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from cpgrl.algos.cpg_ac.updates.base import UPDATES, GradientConfig, OptimizerUpdate
from cpgrl.algos.critics import Critic, nstep_target
from cpgrl.cpg.feedback import FeedbackActor


class CPGAdvantageLoss(LossModule):
    """The likelihood-ratio actor's objective: ``-(1/T) sum_t A_t (mu_t . eps_t) / sigma^2``
    with ``mu_t`` the actor's six flexor inputs, ``eps_t`` the executed flexor noise and
    ``A_t`` the ``"advantage"`` entry of the trajectory (held constant; written by
    :func:`nstep_advantage`, as torchrl's value estimators write theirs before a loss).
    Its gradient is ``-(1/T) sum_t A_t J_t^T eps_t / sigma^2``, ``J_t = d mu_t / dpsi``:
    the policy gradient of the Gaussian exploration with the critic as baseline. With a
    ``"gain_noise"`` entry (``exploration=gains``: one ``delta`` per episode) it is
    ``-(1/T) sum_t A_t (a . delta) / sigma^2`` instead, of gradient ``-(1/T) sum_t A_t
    delta / sigma^2`` in the gains ``a`` (the score of ``N(a, sigma^2 I)`` at ``a +
    delta``). There ``V(S_t)`` for ``t > 0`` depends on ``delta`` (the state the perturbed
    gains led to), so ``A_t`` is not a zero-mean control variate: the step follows the
    gradient of the summed advantages, the true one to first order in ``delta`` as far as
    the critic is the unperturbed policy's.

    Args:
        actor: the :class:`FeedbackActor`; noise: the exploration (its sigma);
        normalize: ``"mean"`` or ``"sum"`` over time.
    """

    def __init__(self, actor: FeedbackActor, noise, normalize: str = "mean"):
        super().__init__()
        self.actor = actor
        self.noise = noise
        self.normalize = normalize

    def forward(self, td: TensorDictBase) -> TensorDict:
        adv = td["advantage"].detach().to(torch.float32)
        if "gain_noise" in td.keys():  # parameter space: the score of delta, d/da (a . delta)
            dot = (self.actor.gains * td["gain_noise"].detach()).sum(-1)
        else:
            eps = (td["action"] - td["action_mean"])[..., 0::2].detach()
            dot = (self.actor(td["sensors"], td["cpg", "y"])[..., 0::2] * eps).sum(-1)
        surrogate = adv * dot / max(self.noise.sigma, 1e-12) ** 2
        total = surrogate.mean() if self.normalize == "mean" else surrogate.sum()
        # q_mean: V, the critic at the actor's own action; advantage_mean: the mean |A_t|
        return TensorDict({"loss_actor": -total, "q_mean": td["value"].mean().float(),
                           "advantage_mean": adv.abs().mean()}, batch_size=[])  # fmt: skip


@torch.no_grad()
def nstep_advantage(critic: Critic, td: TensorDictBase, bootstrap: TensorDictBase | None,
                    gamma: float, nstep: int) -> TensorDictBase:  # fmt: skip
    """Writes ``"advantage"``, ``"value"`` and ``"return"`` ``(T,)`` into the trajectory
    ``td``: ``A_t = G_t - V(S_t)`` with ``G_t`` the n-step target the critic trains on
    (:func:`~cpgrl.algos.critics.nstep_target`; its ``Q`` is the critic's after its pass
    over the episode, not before each step as in the update; bootstrapped with ``Q`` of
    the executed ``z_{t+n}``, or of ``bootstrap`` past the end unless terminal) and
    ``V(S_t) = Q(S_t, pi(S_t))``, the critic at the actor's own action (no exploration).
    Returns ``td``."""
    q = critic.q(td).double().reshape(-1)
    at_mean = td.clone(False)  # shallow: the same tensors, "action" replaced in the copy only
    at_mean["action"] = td["action_mean"]
    v = critic.q(at_mean).double().reshape(-1)
    r = td["next", "reward"].double().reshape(-1)
    terminal = bool(td["next", "terminated"][-1])
    q_end = None if bootstrap is None or terminal else critic.q(bootstrap[None]).double()[0]
    powers = gamma ** torch.arange(nstep, dtype=torch.float64)
    n = len(r)
    g = torch.stack([
        nstep_target(r, t, nstep, gamma, powers, q[t + nstep] if t + nstep < n else q_end)
        for t in range(n)
    ])  # fmt: skip
    td["advantage"] = (g - v).float()
    td["value"] = v.float()
    td["return"] = g.float()
    return td


def check_scored(key: str, algo) -> None:
    """A likelihood-ratio update learns from the exploration's score: white noise of a
    positive sigma."""
    ex = algo.exploration
    if ex.kind == "action" and ex.corr > 0:
        raise ValueError(f"algo/update={key} scores white exploration noise: with "
                         "algo.exploration.corr > 0 its J^T eps / sigma^2 is not the score "
                         "of the AR(1) noise; set algo.exploration.corr=0")  # fmt: skip
    if ex.sigma <= 0:
        raise ValueError(f"algo/update={key} learns from the exploration noise: "
                         "algo.exploration.sigma must be above 0")  # fmt: skip


@dataclass
class AdvantageConfig(GradientConfig):
    """``algo/update=advantage``: ``lr``, ``optimizer``, ``w_act_lr_scale``, ``normalize``
    as the gradient updates have them."""

    kind: str = "advantage"


@UPDATES.register
class AdvantageUpdate(OptimizerUpdate):
    kind = "advantage"
    Config = AdvantageConfig
    metrics = ("q_mean", "advantage_mean")

    @classmethod
    def check(cls, cfg, algo) -> None:
        check_scored(cls.kind, algo)

    @classmethod
    def check_actor(cls, cfg, algo, actor) -> None:
        if algo.exploration.kind == "gains" and actor.learn_w_act:
            raise ValueError("algo/exploration=gains explores the gains only: the advantage "
                             "actor would get no gradient for W_act; use "
                             "algo/exploration=action with actor.learn_w_act=true")  # fmt: skip

    def __init__(self, cfg, actor, critic, noise, algo):
        super().__init__(cfg, actor, critic, noise, algo)
        self.loss = CPGAdvantageLoss(actor, noise, cfg.normalize)

    def accumulate(self, td, bootstrap, k):
        # with the critic as it is after its pass
        nstep_advantage(self.critic, td, bootstrap, self.algo.gamma, self.algo.nstep)
        losses = self.loss(td)
        (losses["loss_actor"] / k).backward()  # gradients accumulate over k episodes
        return {
            "q_mean": float(losses["q_mean"]),
            "advantage_mean": float(losses["advantage_mean"]),
        }
