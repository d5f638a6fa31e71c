"""CPG-actor-critic (Sato, Nakamura & Ishii 2002): the two-phase episode loop.

Phase 1 rolls out the virtual system with the actor fixed plus Gaussian exploration noise
on u (TorchRL's ``env.rollout``: one episode), then runs the NGnet Q-critic's on-line EM
over the episode in time order towards the Sarsa target ``r + gamma Q(z')`` (the critic
does not act, so this equals updating during the rollout). Phase 2 is gradient ascent
on ``sum_t Q(z_t)`` through u: the actor objective is a TorchRL ``LossModule``
(:class:`CPGActorLoss`) with ``dQ/du`` from the critic and ``du/dpsi`` by autograd,
stepped by a torch optimiser.

:func:`train` returns metrics; it writes no files. Logging, progress and checkpoint I/O
are injected (a TorchRL logger, a progress callback, a checkpoint callback).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torch.nn import functional as F
from torchrl.objectives import LossModule

from cpgrl.algos.critics import Critic, CriticConfig, make_critic
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import EvalConfig, evaluate_walk
from cpgrl.gait import WalkCriterion
from cpgrl.validation import check_choice, check_float, check_int, choice_enum

AlgoName = choice_enum("AlgoName", ("cpg_actor_critic", "cpg_nac"))

log = logging.getLogger(__name__)


@dataclass
class AlgoConfig:
    """The learner's choices (the 2002 paper leaves them open; see docs/learning.md).

    Args:
        name: ``"cpg_actor_critic"`` (the paper's: the actor ascends ``sum_t dQ/du .
            du/dpsi`` with a torch optimiser) or ``"cpg_nac"`` (the natural-gradient
            CPG-actor-critic of Nakamura, Mori, Sato & Ishii 2005/2007: the same
            gradient preconditioned by the inverse Fisher information of the Gaussian
            exploration on u, ``F = E[J^T J] / sigma^2`` with ``J = d mu_flexor / dpsi``,
            and a step of fixed length ``natural_step`` in that metric).
        episodes: the budget.
        gamma: discount per RL step (0.985 per 30 ms: a horizon of about 2 s).
        nstep: the critic's target: 1 is the paper's Sarsa, n > 1 the n-step return.
        noise_sigma: exploration: standard deviation of the Gaussian noise on each of the
            six flexor inputs (the extensor gets the negative, as in the feedback).
            With ``exploration="gains"`` it is the standard deviation of the noise on
            each of the eight gains instead (gain units).
        exploration: where the exploration noise goes: ``"action"`` (the paper's: fresh
            noise on u at every RL step, :class:`FlexorNoise`) or ``"gains"`` (parameter
            space: each rollout runs the gains ``a + delta``, ``delta ~ N(0, sigma^2 I_8)``
            drawn once per episode, :class:`GainNoise`; the executed u then differs from
            pi(S) by ``J_t delta``, state-dependent and held for the episode, as CMA-ES's
            candidates are; with ``actor_signal=advantage`` the score is
            ``delta / sigma^2``).
        noise_decay, noise_min: per-episode decay of sigma, and its floor (applied after
            each batch of ``rollout_batch`` rollouts, as ``noise_decay**rollout_batch``:
            the rollouts of a batch all draw with its first sigma and are scored with it).
        noise_corr: the exploration's correlation from one RL step to the next (0: white,
            the paper's; rho: an AR(1) process with the same sigma, see ``FlexorNoise``).
        noise_antithetic: with ``rollout_batch`` even, the second half of a batch's
            rollouts explores with the first half's noise negated, step for step (with
            ``exploration="gains"``: the first half's ``delta``, for the episode) (mirrored
            sampling: each rollout's noise is still N(0, sigma^2), so every per-episode
            gradient is unchanged in expectation). Meant for the likelihood-ratio signals
            (``actor_signal=advantage``, ``cpg_nac``'s compatible critic), which multiply
            each rollout's return by its own noise: the pair's sum cancels the part of the
            return that is even in the noise, as far as the two rollouts stay alike (they
            start in the same state: the virtual env's start is deterministic).
        actor_lr: actor step size; optimizer: ``"sgd"`` or ``"adam"``.
        step_after_walk: once the walk test first passes, the actor's step (Adam's or
            SGD's learning rate, or ``cpg_nac``'s natural step) is multiplied by this (1:
            unchanged). A large step finds a walk sooner but keeps moving the gains after
            it; a smaller one after the first walk lets the late phase settle.
        noise_after_walk: once the walk test first passes, the exploration's sigma is
            multiplied by this (1: unchanged; ``noise_min`` still floors it): exploration
            as wide as the search needed keeps moving a walking controller.
        episode_s_after_walk: once the walk test first passes, training episodes last
            this long (s; 0: ``env.episode_s`` throughout). The walk test runs 20 s while
            a training episode runs 5 s: a learner climbing the 5 s return can move a
            walking controller to one that falls after 5 s; episodes as long as the test
            make the late phase climb the return the test asks for.
        w_act_lr_scale: a learned ``W_act``'s step size is ``actor_lr`` times this (1: the
            same as the gains'; the natural step ignores it).
        grad_normalize: ``"mean"`` (divide the summed gradient by the trajectory length)
            or ``"sum"`` (the paper's eq. 9 as written).
        grad_at: where dQ/du is taken, ``"executed"`` or ``"policy"`` (see CPGActorLoss).
        actor_signal: what tells the actor which way to go: ``"dq_du"`` (the paper's eq. 9,
            the critic's dQ/du through du/dpsi, :class:`CPGActorLoss`) or ``"advantage"``
            (the likelihood-ratio actor-critic, :class:`CPGAdvantageLoss`: the n-step
            return the critic trains on, minus the critic's value of the state at the
            actor's own action, times the score of the executed exploration; it uses the
            critic only as a baseline and a bootstrap, not its action dependence).
        baseline: what ``actor_signal=advantage`` subtracts from the n-step return
            ``G_t``: ``"critic"`` (``V(S_t)``, the critic at the actor's own action) or
            ``"pair"`` (exploring in the gains with mirrored pairs only: the mean of the
            pair's two returns at the same step, ``(G_t(a + delta) + G_t(a - delta)) / 2``,
            zero past a fallen episode's end). The pair's mean is even in ``delta``, so it
            is a zero-mean baseline for the score ``delta / sigma^2``, which ``V(S_t)`` is
            not (the state ``S_t`` the perturbed gains led to depends on ``delta``). Each
            pair then gives the step ``mean_t (G_t^+ - G_t^-) delta / sigma^2`` (the mean
            over the longer episode), with both returns computed by the critic as it is
            after the batch's passes: the critic enters only through the bootstraps.
        critic_warmup: episodes of critic learning before the actor moves.
        episodes_per_update: average the actor gradient over this many episodes (each
            with the critic as it was after that episode) before one optimiser step.
        rollout_batch: roll this many episodes out side by side (one batched env of as
            many PyBullet clients, the same actor, each its own noise), then learn from
            them in turn: the critic's on-line EM over each episode and its actor
            gradient, as for sequential episodes. ``episodes_per_update`` must be a
            multiple of it (the actor cannot change inside a batch). 1 (the default,
            the paper's loop) rolls out one episode at a time.
        eval_every: run the walk test every this many episodes, and also after any
            episode that reaches the time limit (at most once per ``eval_min_gap``).
        result_every: a controller that passes the walk test is also put through the push
            protocol (``cpgrl.evaluate``) at its first pass and then at most every this
            many episodes: the run's *result* is the best controller so far by the walk
            test, then the pushes it survives (the largest each way, ranked as
            ``result_rank`` says), then the walk test's distance; ties keep the earlier.
        result_rank: how the pushes rank walking controllers: ``sum`` (the largest
            survived forward plus backward) or ``weaker`` (the smaller of the two first,
            then the sum: a controller that survives +-60 N s beats one that survives
            +100 / -20). Only which controller is kept changes, never the learning.
        settle_after: a walking result that has held (not been beaten) for this many walk
            tests in a row is *settled*: the run records the episode and that result.
        stop_when_settled: end training there (False: run the whole budget; the settled
            point and result are recorded either way).
        stop_on_walk: end training at the first passed walk test.
        checkpoint_every: call the checkpoint callback every this many episodes.
        natural_step: ``cpg_nac``'s step, ``sqrt(dpsi^T E[J^T J] dpsi)``: the RMS change
            of the actor's mean flexor input per update (u units; the noise is
            ``noise_sigma``).
        fisher_damping: ``cpg_nac`` adds this times the mean of F's diagonal to F's
            diagonal (directions the noise does not excite, e.g. W_act's extensor rows).
        nac_critic: ``cpg_nac``'s gradient: ``"ngnet"`` (the NGnet's dQ/du, as the paper's
            actor, then preconditioned) or ``"compatible"`` (Peters & Schaal's episodic
            natural actor-critic: the episode returns regressed by least squares on the
            episodes' compatible features ``sum_t J_t^T eps_t / sigma^2`` and a constant;
            the weights are the natural gradient itself, no F^-1 to apply).
        nac_window: ``compatible``: the regression's episodes, the latest (0: the
            update's own ``episodes_per_update``; more reuses older, slightly off-policy
            episodes). It needs more episodes than learned parameters.
    """

    name: AlgoName = AlgoName.cpg_actor_critic
    episodes: int = 3000
    gamma: float = 0.985
    nstep: int = 10
    noise_sigma: float = 0.5
    noise_decay: float = 1.0
    noise_min: float = 0.1
    noise_corr: float = 0.0
    noise_antithetic: bool = False
    exploration: str = "action"
    actor_lr: float = 0.03
    w_act_lr_scale: float = 1.0
    step_after_walk: float = 1.0
    noise_after_walk: float = 1.0
    episode_s_after_walk: float = 0.0
    optimizer: str = "adam"
    grad_normalize: str = "mean"
    grad_at: str = "executed"
    actor_signal: str = "dq_du"
    baseline: str = "critic"
    critic_warmup: int = 0
    episodes_per_update: int = 1
    rollout_batch: int = 1
    natural_step: float = 0.1
    fisher_damping: float = 1e-3
    nac_critic: str = "ngnet"
    nac_window: int = 0
    eval_every: int = 10
    eval_min_gap: int = 10
    result_every: int = 100
    result_rank: str = "sum"
    settle_after: int = 20
    stop_when_settled: bool = True
    stop_on_walk: bool = False
    checkpoint_every: int = 50

    def __post_init__(self):
        check_choice("algo.name", self.name, ("cpg_actor_critic", "cpg_nac"))
        check_int("algo.episodes", self.episodes, 1)
        check_float("algo.natural_step", self.natural_step, 0.0, lo_open=True)
        check_float("algo.fisher_damping", self.fisher_damping, 0.0)
        check_choice("algo.nac_critic", self.nac_critic, ("ngnet", "compatible"))
        check_int("algo.nac_window", self.nac_window, 0)
        check_float("algo.gamma", self.gamma, 0.0, 1.0, lo_open=True)
        check_int("algo.nstep", self.nstep, 1)
        check_float("algo.noise_sigma", self.noise_sigma, 0.0)
        check_float("algo.noise_decay", self.noise_decay, 0.0, 1.0, lo_open=True)
        check_float("algo.noise_min", self.noise_min, 0.0)
        check_float("algo.noise_corr", self.noise_corr, 0.0, 1.0, hi_open=True)
        check_float("algo.actor_lr", self.actor_lr, 0.0, lo_open=True)
        check_float("algo.w_act_lr_scale", self.w_act_lr_scale, 0.0, lo_open=True)
        check_float("algo.step_after_walk", self.step_after_walk, 0.0, lo_open=True)
        check_float("algo.noise_after_walk", self.noise_after_walk, 0.0, lo_open=True)
        check_float("algo.episode_s_after_walk", self.episode_s_after_walk, 0.0)
        check_choice("algo.optimizer", self.optimizer, ("sgd", "adam"))
        check_choice("algo.grad_normalize", self.grad_normalize, ("mean", "sum"))
        check_choice("algo.grad_at", self.grad_at, ("executed", "policy"))
        check_choice("algo.actor_signal", self.actor_signal, ("dq_du", "advantage"))
        check_choice("algo.exploration", self.exploration, ("action", "gains"))
        check_choice("algo.baseline", self.baseline, ("critic", "pair"))
        if self.baseline == "pair" and not (self.actor_signal == "advantage" and
                                            self.exploration == "gains" and
                                            self.noise_antithetic):  # fmt: skip
            raise ValueError("algo.baseline=pair is the mean return of a mirrored pair of gain "
                             "perturbations: it needs algo.actor_signal=advantage, "
                             "algo.exploration=gains and algo.noise_antithetic=true")  # fmt: skip
        if self.exploration == "gains" and self.noise_corr > 0:
            raise ValueError("algo.exploration=gains holds its noise for the whole episode: "
                             "algo.noise_corr applies to the action noise only; set "
                             "algo.noise_corr=0")  # fmt: skip
        if self.exploration == "gains" and self.name == "cpg_nac":
            raise ValueError("algo=cpg_nac's Fisher information is that of the noise on u: "
                             "use algo.exploration=action with it")  # fmt: skip
        if self.actor_signal == "advantage" and self.noise_corr > 0:
            raise ValueError("algo.actor_signal=advantage scores white exploration noise: with "
                             "algo.noise_corr > 0 its J^T eps / sigma^2 is not the score of "
                             "the AR(1) noise; set algo.noise_corr=0")  # fmt: skip
        if self.actor_signal == "advantage" and self.noise_sigma <= 0:
            raise ValueError("algo.actor_signal=advantage learns from the exploration noise: "
                             "algo.noise_sigma must be above 0")  # fmt: skip
        check_int("algo.critic_warmup", self.critic_warmup, 0)
        check_int("algo.episodes_per_update", self.episodes_per_update, 1)
        check_int("algo.rollout_batch", self.rollout_batch, 1)
        check_int("algo.eval_every", self.eval_every, 1)
        check_int("algo.eval_min_gap", self.eval_min_gap, 0)
        check_int("algo.result_every", self.result_every, 1)
        check_choice("algo.result_rank", self.result_rank, ("sum", "weaker"))
        check_int("algo.settle_after", self.settle_after, 1)
        check_int("algo.checkpoint_every", self.checkpoint_every, 1)
        if self.noise_antithetic and (self.rollout_batch < 2 or self.rollout_batch % 2):
            raise ValueError(f"algo.noise_antithetic=true pairs rollouts of one batch: set "
                             f"algo.rollout_batch to an even number (got {self.rollout_batch})")  # fmt: skip
        if self.noise_antithetic and self.critic_warmup % self.rollout_batch:
            raise ValueError(f"algo.noise_antithetic=true: algo.critic_warmup ({self.critic_warmup}) "
                             f"must be a multiple of algo.rollout_batch ({self.rollout_batch}), or "
                             "the actor's updates would split a mirrored pair")  # fmt: skip
        if self.episodes_per_update % self.rollout_batch:
            raise ValueError(
                f"algo.rollout_batch ({self.rollout_batch}) must divide "
                f"algo.episodes_per_update ({self.episodes_per_update}): the actor is "
                "updated only between batches; set algo.episodes_per_update="
                f"{self.rollout_batch} for one update per batch"
            )


class FlexorNoise(nn.Module):
    """Adds ``kron(eps, (1, -1))``, ``eps ~ N(0, sigma^2 I_6)``, to the 12 actor outputs
    (the extensor's noise mirrors the flexor's, as its feedback does). Owns its generator.

    With ``corr = rho > 0`` the noise is an AR(1) process in time, ``eps_t = rho eps_{t-1}
    + sqrt(1 - rho^2) xi_t`` (the same marginal ``sigma``; correlation time ``-dt / ln rho``),
    restarted by :meth:`restart` at each episode's start.

    With ``antithetic=True`` and a batch of even size ``2m``, rollouts ``m..2m-1`` get the
    negated noise of rollouts ``0..m-1`` (mirrored sampling; with ``corr`` the AR(1) state
    stays mirrored). An action without an even batch dimension (a single step's, such as
    the bootstrap's after a surviving episode) gets plain noise."""

    def __init__(self, sigma: float, seed: int, corr: float = 0.0, antithetic: bool = False):
        super().__init__()
        self.sigma = float(sigma)
        self.corr = float(corr)
        self.antithetic = bool(antithetic)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.register_buffer("sign", torch.tensor([1.0, -1.0]))
        self._z = None  # the AR(1) state in units of sigma

    def restart(self) -> None:
        self._z = None

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        if self.sigma <= 0:
            return action
        if self.antithetic and action.dim() >= 2 and action.shape[0] % 2 == 0:
            half = torch.randn(
                action.shape[0] // 2, *action.shape[1:-1], 6, generator=self.generator
            )
            xi = torch.cat([half, -half])
        else:
            xi = torch.randn(*action.shape[:-1], 6, generator=self.generator)
        if self.corr > 0:
            z = self._z
            fresh = z is None or z.shape != xi.shape
            xi = xi if fresh else self.corr * z + math.sqrt(1.0 - self.corr**2) * xi
            self._z = xi
        eps = xi * self.sigma
        return action + (eps[..., :, None] * self.sign).reshape(action.shape).to(action.dtype)


class GainNoise(nn.Module):
    """Parameter-space exploration: ``delta ~ N(0, sigma^2 I_8)`` on the eight gains, one
    draw per rollout, held from :meth:`restart` (each episode's start) to the next.

    :meth:`draw` returns the held ``delta`` for the batch shape it was drawn with (the
    first call after :meth:`restart`, the rollout's first step, draws and holds it; a
    call with another batch shape draws and holds anew). :meth:`hold` sets the held
    ``delta`` (the bootstrap step after an episode of a batch acts with that episode's
    own ``a + delta_j``, as its rollout did). With ``antithetic=True`` and an even batch ``2m``,
    rollouts ``m..2m-1`` run ``-delta`` of rollouts ``0..m-1``. Owns its generator."""

    def __init__(self, sigma: float, seed: int, antithetic: bool = False):
        super().__init__()
        self.sigma = float(sigma)
        self.antithetic = bool(antithetic)
        self.generator = torch.Generator().manual_seed(int(seed))
        self._delta = None

    def restart(self) -> None:
        self._delta = None

    def hold(self, delta: torch.Tensor) -> None:
        self._delta = delta

    def draw(self, batch_shape) -> torch.Tensor:
        batch_shape = tuple(batch_shape)
        if self._delta is not None and tuple(self._delta.shape[:-1]) == batch_shape:
            return self._delta
        if self.antithetic and batch_shape and batch_shape[0] % 2 == 0:
            half = torch.randn(batch_shape[0] // 2, *batch_shape[1:], 8, generator=self.generator)
            xi = torch.cat([half, -half])
        else:
            xi = torch.randn(*batch_shape, 8, generator=self.generator)
        self._delta = xi * self.sigma
        return self._delta


class _NoisyActor(nn.Module):
    """pi(S) and pi(S) plus the exploration noise, in one call (with :class:`GainNoise`,
    also the rollout's gain noise ``delta``)."""

    def __init__(self, actor: FeedbackActor, noise: FlexorNoise | GainNoise):
        super().__init__()
        self.actor = actor
        self.noise = noise

    def forward(self, sensors: torch.Tensor, y: torch.Tensor):
        mean = self.actor(sensors, y)
        if isinstance(self.noise, GainNoise):
            delta = self.noise.draw(sensors.shape[:-1])
            return mean, self.actor.with_gains(sensors, y, self.actor.gains + delta), delta
        return mean, self.noise(mean)


def exploration_policy(actor: FeedbackActor, noise: FlexorNoise | GainNoise) -> TensorDictModule:
    """``("sensors", ("cpg", "y")) -> ("action_mean", "action")``: the actor's pi(S) and
    pi(S) plus the noise (with :class:`GainNoise`, also ``"gain_noise"``: the rollout's
    ``delta``, the same at every step). One ``TensorDictModule`` (a
    ``TensorDictSequential`` of the two cost twice the tensordict overhead per step,
    ``docs/speed.md``)."""
    gains = isinstance(noise, GainNoise)
    return TensorDictModule(
        _NoisyActor(actor, noise),
        in_keys=["sensors", ("cpg", "y")],
        out_keys=["action_mean", "action", *(["gain_noise"] if gains else [])],
    )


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


class CPGAdvantageLoss(LossModule):
    """The likelihood-ratio actor's objective: ``-(1/T) sum_t A_t (mu_t . eps_t) / sigma^2``
    with ``mu_t`` the actor's six flexor inputs, ``eps_t`` the executed flexor noise and
    ``A_t`` the ``"advantage"`` entry of the trajectory (held constant; written by
    :func:`nstep_advantage`, as torchrl's value estimators write theirs before a loss).
    Its gradient is ``-(1/T) sum_t A_t J_t^T eps_t / sigma^2``, ``J_t = d mu_t / dpsi``:
    the policy gradient of the Gaussian exploration with the critic as baseline. With a
    ``"gain_noise"`` entry (``exploration="gains"``: one ``delta`` per episode) it is
    ``-(1/T) sum_t A_t (a . delta) / sigma^2`` instead, of gradient ``-(1/T) sum_t A_t
    delta / sigma^2`` in the gains ``a`` (the score of ``N(a, sigma^2 I)`` at ``a +
    delta``). There ``V(S_t)`` for ``t > 0`` depends on ``delta`` (the state the perturbed
    gains led to), so ``A_t`` is not a zero-mean control variate: the step follows the
    gradient of the summed advantages, the true one to first order in ``delta`` as far as
    the critic is the unperturbed policy's.

    Args:
        actor: the :class:`FeedbackActor`; noise: the :class:`FlexorNoise` or
            :class:`GainNoise` (its sigma); normalize: ``"mean"`` or ``"sum"`` over time.
    """

    def __init__(
        self, actor: FeedbackActor, noise: FlexorNoise | GainNoise, normalize: str = "mean"
    ):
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
        return TensorDict({"loss_actor": -total, "q_mean": td["value"].mean().float(),
                           "advantage_mean": adv.abs().mean()}, batch_size=[])  # fmt: skip

    # (``q_mean`` here is V, the critic at the actor's own action; ``advantage_mean`` the
    # mean of |A_t|)


@torch.no_grad()
def nstep_advantage(critic: Critic, td: TensorDictBase, bootstrap: TensorDictBase | None,
                    gamma: float, nstep: int) -> TensorDictBase:  # fmt: skip
    """Writes ``"advantage"`` and ``"value"`` ``(T,)`` into the trajectory ``td``:
    ``A_t = G_t - V(S_t)`` with ``G_t`` the n-step target the critic trains on
    (:func:`~cpgrl.algos.critics.nstep_target`; its ``Q`` is the critic's after its pass
    over the episode, not before each step as in the update; bootstrapped with ``Q`` of the executed
    ``z_{t+n}``, or of ``bootstrap`` past the end unless terminal) and ``V(S_t) = Q(S_t,
    pi(S_t))``, the critic at the actor's own action (no exploration). Returns ``td``."""
    from cpgrl.algos.critics import nstep_target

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


def pair_backward(state: TrainState, algo: AlgoConfig, k: int) -> float:
    """``algo.baseline=pair``: the actor gradient of a batch's mirrored pairs, accumulated
    (``/ k``, as each episode's loss is). ``state.pending`` holds the batch's ``(td,
    bootstrap)`` in rollout order (rollout ``j + m`` ran ``-delta_j``); the returns ``G_t``
    of both are taken with the critic as it is now, after the batch's passes, and the
    shorter (fallen) episode's are zero past its end. Per pair: the loss ``-mean_t (G^+_t -
    G^-_t) (a . delta) / sigma^2 / k``, the two episodes' advantage losses with
    ``A_t = +-(G^+_t - G^-_t) / 2``. Returns the mean ``|A_t|`` over the pairs."""
    pend, sigma2 = state.pending, max(state.noise.sigma, 1e-12) ** 2
    m = len(pend) // 2
    sizes = []
    for (tp, bp), (tm, bm) in zip(pend[:m], pend[m:]):
        delta = tp[0]["gain_noise"]
        if not torch.equal(tm[0]["gain_noise"], -delta):
            raise RuntimeError("algo.baseline=pair: rollouts j and j + m of a batch must run "
                               "+delta and -delta (GainNoise with antithetic=True)")  # fmt: skip
        gp = nstep_advantage(state.critic, tp, bp, algo.gamma, algo.nstep)["return"]
        gm = nstep_advantage(state.critic, tm, bm, algo.gamma, algo.nstep)["return"]
        n = max(len(gp), len(gm))
        d = F.pad(gp, (0, n - len(gp))) - F.pad(gm, (0, n - len(gm)))
        dot = (state.actor.gains * delta.detach()).sum()
        (-d.mean() * dot / sigma2 / k).backward()
        sizes.append(float(d.abs().mean()) / 2)
    return sum(sizes) / len(sizes)


@dataclass
class TrainState:
    """Everything a run needs to continue exactly where it stopped."""

    actor: FeedbackActor
    critic: Critic
    optimizer: torch.optim.Optimizer
    noise: FlexorNoise | GainNoise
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
    fisher: torch.Tensor | None = None  # cpg_nac: sum of E[J^T J] over the update's episodes
    scores: list = dataclasses.field(default_factory=list)  # compatible: [(psi_ep, R_ep)]
    step_scale: float = 1.0  # algo.step_after_walk once the first walk test passed
    # algo.baseline=pair: the batch's (td, bootstrap) so far (empty between batches, where
    # checkpoints are taken: not saved)
    pending: list = dataclasses.field(default_factory=list)

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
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
            "fisher": None if self.fisher is None else self.fisher.clone(),
            "scores": [(a.clone(), r) for a, r in self.scores],
            "step_scale": self.step_scale,
        }

    def load_state_dict(self, sd: dict) -> None:
        self.actor.load_state_dict(sd["actor"])
        self.critic.load_state_dict(sd["critic"])
        self.optimizer.load_state_dict(sd["optimizer"])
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
        self.first_walk_gains = sd.get("first_walk_gains")
        self.last_eval = sd["last_eval"]
        self.result = sd["result"]
        self.first_walk_actor = sd["first_walk_actor"]
        self.held = sd["held"]
        self.settled = sd["settled"]
        self.fisher = sd["fisher"]
        self.scores = list(sd["scores"])
        self.step_scale = sd.get("step_scale", 1.0)  # absent from older checkpoints


def build(env_cfg: VirtualEnvConfig, cpg_cfg: CPGConfig, actor_cfg: ActorConfig,
          critic_cfg: CriticConfig, algo: AlgoConfig, seed: int) -> TrainState:  # fmt: skip
    """Construct a fresh run: env, actor, critic, optimiser, noise (all seeded)."""
    if algo.name == "cpg_nac" and actor_cfg.learn_w_act and actor_cfg.w_act_entries != "all":
        raise ValueError("algo=cpg_nac takes its natural step over every learned parameter; "
                         "with actor.w_act_entries=couplings the projection afterwards would "
                         "change its direction and length: use algo=cpg_actor_critic, or "
                         "actor.w_act_entries=all")  # fmt: skip
    if algo.exploration == "gains" and algo.actor_signal == "advantage" and actor_cfg.learn_w_act:
        raise ValueError("algo.exploration=gains explores the gains only: the advantage actor "
                         "would get no gradient for W_act; use algo.exploration=action with "
                         "actor.learn_w_act=true")  # fmt: skip
    if 0 < algo.episode_s_after_walk < env_cfg.episode_s:
        raise ValueError(f"algo.episode_s_after_walk={algo.episode_s_after_walk} lengthens the "
                         f"training episodes after the first walk: set it above "
                         f"env.episode_s={env_cfg.episode_s}, or 0 (off)")  # fmt: skip
    torch.manual_seed(seed)
    bs = (algo.rollout_batch,) if algo.rollout_batch > 1 else ()
    env = VirtualBipedEnv(env_cfg, cpg_cfg, batch_size=bs, seed=seed)
    actor = FeedbackActor(actor_cfg)
    critic = make_critic(critic_cfg)
    if actor_cfg.learn_w_act and algo.w_act_lr_scale != 1.0:  # W_act its own step size
        params = [{"params": [actor.gains]},
                  {"params": [actor.w_act], "lr": algo.actor_lr * algo.w_act_lr_scale}]  # fmt: skip
    else:
        params = [p for p in actor.parameters() if p.requires_grad]
    opt_cls = torch.optim.SGD if algo.optimizer == "sgd" else torch.optim.Adam
    optimizer = opt_cls(params, lr=algo.actor_lr)
    if algo.exploration == "gains":
        noise = GainNoise(
            algo.noise_sigma, seed=10_007 * seed + 1, antithetic=algo.noise_antithetic
        )
    else:
        noise = FlexorNoise(
            algo.noise_sigma,
            seed=10_007 * seed + 1,
            corr=algo.noise_corr,
            antithetic=algo.noise_antithetic,
        )
    return TrainState(actor, critic, optimizer, noise, env)


def train(
    state: TrainState,
    algo: AlgoConfig,
    criterion: WalkCriterion | None = None,
    protocol: EvalConfig | None = None,
    logger=None,
    progress: Callable[[dict], None] | None = None,
    checkpoint: Callable[[TrainState], None] | None = None,
) -> dict:
    """Run episodes ``state.episode .. algo.episodes - 1``.

    Args:
        state: from :func:`build` (or resumed with ``state.load_state_dict``).
        algo: :class:`AlgoConfig` (the walk tests run on the state's env: its config and
            its basic CPG, given once when the env was built).
        criterion: the walk criterion; protocol: the evaluation protocol (pushes) that
            ranks the walking controllers for the result.
        logger: a TorchRL logger (``log_scalar(name, value, step)``), optional.
        progress: called with each episode's metrics.
        checkpoint: called with the state every ``algo.checkpoint_every`` episodes and at
            the end.

    Returns:
        ``{"walked", "episodes_to_walk", "episodes", "final_gains", "first_walk_gains",
        "result", "settled", "stopped_early", "history"}``: the learning is not
        monotone (a run that walked may stop walking later), so the first passing
        controller and the run's result (the best by the evaluation, see
        :class:`AlgoConfig`) are kept beside the final one. ``result`` is ``{"episode",
        "gains", "w_act", "evaluation", "score"}`` (None if no walk test ran).
    """
    criterion = criterion or WalkCriterion()
    protocol = protocol or EvalConfig()
    env, actor, critic = state.env, state.actor, state.critic
    n_par = sum(q.numel() for q in _learned(actor).values())
    if algo.name == "cpg_nac" and algo.nac_critic == "compatible":
        if max(algo.nac_window, algo.episodes_per_update) <= n_par:
            raise ValueError(f"algo.nac_critic=compatible regresses the returns on {n_par} "
                             f"learned parameters and a constant: set algo.nac_window or "
                             f"algo.episodes_per_update above {n_par}")  # fmt: skip
    if algo.actor_signal == "advantage":
        loss_fn = CPGAdvantageLoss(actor, state.noise, algo.grad_normalize)
    else:
        loss_fn = CPGActorLoss(actor, critic, algo.grad_normalize, algo.grad_at)
    policy = exploration_policy(actor, state.noise)
    n_batch = algo.rollout_batch
    # a resumed run that had already stopped (its first walk, or settled) learns no more
    while state.episode < algo.episodes and not _should_stop(state, algo):
        _set_episode_length(state, algo)  # from the state: a resumed run gets it back
        max_steps = env.config.max_steps
        t0 = time.perf_counter()
        # --- phase 1: roll out episodes with the actor fixed, plus exploration noise
        # (env.fast_rollout: torchrl's env.rollout to the bit, without its per-step cost)
        state.noise.restart()  # each episode's (batch's) noise starts afresh
        state.pending = []
        with torch.no_grad():
            if n_batch == 1:
                episodes = [env.fast_rollout(policy, max_steps)]
            else:  # side by side; a finished sub-env waits (torchrl's partial steps)
                tds = env.fast_rollout(policy, max_steps, until="all")
                done = tds["next", "done"][..., 0]
                ends = [int(torch.nonzero(d)[0]) + 1 if d.any() else len(d) for d in done]
                episodes = [tds[j, :end] for j, end in enumerate(ends)]
        wall_rollout = (time.perf_counter() - t0) / len(episodes)
        start = state.episode
        any_survived = any(not bool(td[-1]["next", "terminated"]) for td in episodes)
        for td in episodes:
            if state.episode >= algo.episodes:
                break
            t1 = time.perf_counter()
            m = _learn(state, algo, loss_fn, policy, td, criterion, protocol, any_survived)
            m["wall_s"] = wall_rollout + time.perf_counter() - t1
            state.history.append(m)
            state.episode += 1
            if logger is not None:
                for k, v in m.items():
                    if isinstance(v, (int, float, bool)) and k != "episode" and v is not None:
                        fv = float(v)
                        if math.isfinite(fv):
                            logger.log_scalar(k, fv, step=m["episode"])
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
        checkpoint(state)
    result = None
    if state.result is not None:
        r = state.result
        result = {"episode": r["episode"], "score": r["score"], "evaluation": r["evaluation"],
                  "gains": [float(g) for g in r["actor"]["gains"]],
                  "w_act": r["actor"]["w_act"].tolist() if algo_learns_w(state) else None}  # fmt: skip
    return {
        "walked": state.first_walk is not None,
        "episodes_to_walk": state.first_walk,
        "episodes": state.episode,
        "final_gains": [float(g) for g in actor.gains.detach()],
        "final_w_act": actor.w_act.detach().tolist() if algo_learns_w(state) else None,
        "first_walk_gains": state.first_walk_gains,
        "first_walk_w_act": (
            state.first_walk_actor["w_act"].tolist()
            if algo_learns_w(state) and state.first_walk_actor
            else None
        ),  # fmt: skip
        "result": result,
        "settled": state.settled,
        "stopped_early": _should_stop(state, algo) and state.episode < algo.episodes,
        "history": state.history,
    }


def _set_episode_length(state: TrainState, algo: AlgoConfig) -> None:
    """``algo.episode_s_after_walk``: the training episodes' length once the walk test
    first passed (the env's time limit; the walk test and the evaluations set their own)."""
    s = algo.episode_s_after_walk
    if s > 0 and state.first_walk is not None and state.env.config.episode_s != s:
        state.env.config = dataclasses.replace(state.env.config, episode_s=s)


def algo_learns_w(state: TrainState) -> bool:
    return bool(state.actor.config.learn_w_act)


def _should_stop(state: TrainState, algo: AlgoConfig) -> bool:
    if algo.stop_on_walk and state.first_walk is not None:
        return True
    return algo.stop_when_settled and state.settled is not None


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


def _learn(state: TrainState, algo: AlgoConfig, loss_fn: CPGActorLoss, policy, td,
           criterion: WalkCriterion, protocol: EvalConfig, batch_survived: bool) -> dict:  # fmt: skip
    """Learn from one rolled-out episode: the critic's pass, the actor's gradient (and
    step, at the end of an ``episodes_per_update`` group), the walk test when due (at
    the end of a batch of rollouts: when it crossed a multiple of ``eval_every``, or
    when an episode of the batch (``batch_survived``) reached the time limit).
    Returns the episode's metrics."""
    ep = state.episode
    actor, critic = state.actor, state.critic
    last = td[-1]["next"]
    bootstrap = _bootstrap(state, policy, td)
    # critic: on-line EM over the episode in time order
    cstats = critic.update(td, bootstrap, algo.gamma, algo.nstep)
    # --- phase 2: actor step on the saved trajectory
    lstats = {"q_mean": float("nan"), "dq_du_norm": float("nan")}
    if ep >= algo.critic_warmup:
        k = algo.episodes_per_update
        compatible = algo.name == "cpg_nac" and algo.nac_critic == "compatible"
        if algo.actor_signal == "advantage":  # with the critic as it is after its pass
            nstep_advantage(critic, td, bootstrap, algo.gamma, algo.nstep)
        if algo.baseline == "pair":  # the pairs' step once the batch's critic passes are done
            state.pending.append((td, bootstrap))
            losses = {"q_mean": td["value"].mean()}
            if len(state.pending) == algo.rollout_batch:
                losses["advantage_mean"] = pair_backward(state, algo, k)
        else:
            losses = loss_fn(td)
            if compatible:  # the episode's compatible features and return, for the regression
                state.scores.append(
                    (score(actor, td, state.noise.sigma), float(td["next", "reward"].sum()))
                )
                del state.scores[: -max(algo.nac_window, k)]
            else:
                (losses["loss_actor"] / k).backward()  # gradients accumulate over k episodes
        if algo.name == "cpg_nac":
            f = fisher(actor, td) / k
            state.fisher = f if state.fisher is None else state.fisher + f
        if (ep - algo.critic_warmup + 1) % k == 0:
            if compatible:  # until the window has more episodes than parameters, wait
                n_par = sum(q.numel() for q in _learned(actor).values())
                lstats_nat = ({} if len(state.scores) <= n_par else
                              compatible_step(actor, state.scores, state.fisher, algo,
                                              state.step_scale))  # fmt: skip
                state.fisher = None
            elif algo.name == "cpg_nac":
                lstats_nat = natural_step(actor, state.fisher, algo, state.step_scale)
                state.fisher = None
            else:
                state.optimizer.step()
                lstats_nat = {}
            state.optimizer.zero_grad()
            actor.clip_()
        lstats = {
            k: float(losses[k])
            for k in ("q_mean", "dq_du_norm", "advantage_mean")
            if k in losses.keys()
        }
        if (ep - algo.critic_warmup + 1) % k == 0:
            lstats.update(lstats_nat)
    n = algo.rollout_batch  # a batch's rollouts all drew with its first sigma: decay after
    if (ep + 1) % n == 0:  # the batch (by decay^n: the same schedule), so the score divides by it
        state.noise.sigma = max(algo.noise_min, state.noise.sigma * algo.noise_decay**n)
    # --- metrics
    hip_x = td["next", "hip_pos"][:, 0]
    length = float(td["next", "time"][-1])
    m = {
        "episode": ep,
        "return": float(td["next", "reward"].sum()),
        "distance_m": float(hip_x[-1] - td["hip_pos"][0, 0]),
        "episode_length_s": length,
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
    if (ep + 1) % n == 0 and (due or (batch_survived and gap_ok)):
        ev = evaluate_walk(state.env.config, state.env.cpg_config, actor, criterion)
        state.last_eval = ep
        m.update(eval_walks=ev["walks"], eval_distance_m=ev["distance_m"],
                 eval_speed_mps=ev["mean_speed_mps"], eval_time_s=ev["time_survived_s"])  # fmt: skip
        first = ev["walks"] and state.first_walk is None
        if first:
            state.first_walk = ep + 1  # episodes of learning before the passed test
            if algo.step_after_walk != 1.0:  # the optimiser's lr is saved with its state
                state.step_scale = algo.step_after_walk
                for group in state.optimizer.param_groups:
                    group["lr"] *= algo.step_after_walk
            if algo.noise_after_walk != 1.0:  # sigma is saved with the state
                state.noise.sigma = max(algo.noise_min, state.noise.sigma * algo.noise_after_walk)
            state.first_walk_gains = [float(g) for g in actor.gains.detach()]
            state.first_walk_actor = _actor_copy(actor)
            log.info("walks after %d episodes: gains %s", ep + 1, actor.gains.tolist())
        _track_result(state, algo, ev, first, ep, criterion, protocol, m)
    return m


def _learned(actor: FeedbackActor) -> dict:
    return {n: p for n, p in actor.named_parameters() if p.requires_grad}


def fisher(actor: FeedbackActor, td: TensorDictBase) -> torch.Tensor:
    """``E_t[J_t^T J_t]`` over a trajectory, ``J_t = d mu_flexor(S_t, y_t) / dpsi``
    ``(6, P)`` (the exploration noise is on the six flexor inputs, the extensors
    mirrored), the learned parameters flattened in ``named_parameters`` order: the
    Fisher information of the Gaussian policy on u, times sigma^2."""
    from torch.func import functional_call, jacrev

    params = _learned(actor)

    def mean_flexor(p):
        return functional_call(actor, p, (td["sensors"], td["cpg", "y"]))[..., 0::2]

    jac = jacrev(mean_flexor)(params)  # {name: (T, 6, *shape)}
    j = torch.cat([v.reshape(v.shape[0], 6, -1) for v in jac.values()], dim=-1)  # (T, 6, P)
    return torch.einsum("tip,tiq->pq", j.double(), j.double()) / len(j)


def natural_step(actor: FeedbackActor, f: torch.Tensor, algo: AlgoConfig,
                 scale: float = 1.0) -> dict:  # fmt: skip
    """``psi += natural_step * F^-1 g / sqrt(g^T F^-1 g)`` with ``g`` the ascent direction
    (minus the accumulated loss gradient) and ``F`` damped: a step of fixed length in
    the Fisher metric. Returns its diagnostics."""
    params = list(_learned(actor).values())
    g = -torch.cat([p.grad.reshape(-1) for p in params]).double()
    damp = algo.fisher_damping * float(torch.diagonal(f).mean()) + 1e-12
    fd = f + damp * torch.eye(len(f), dtype=f.dtype)
    nat = torch.linalg.solve(fd, g)
    norm = float(torch.sqrt(torch.clamp(g @ nat, min=1e-30)))
    _add_flat(actor, scale * algo.natural_step * nat / norm)
    return {"natural_gradient_norm": norm}


def score(actor: FeedbackActor, td: TensorDictBase, sigma: float) -> torch.Tensor:
    """An episode's compatible features ``sum_t d log pi(u_t | S_t) / dpsi = sum_t J_t^T
    eps_t / sigma^2`` (``eps_t`` the flexor noise it executed), flattened as :func:`fisher`."""
    params = _learned(actor)
    eps = (td["action"] - td["action_mean"])[..., 0::2].detach()
    mean = actor(td["sensors"], td["cpg", "y"])[..., 0::2]
    grads = torch.autograd.grad((mean * eps).sum(), list(params.values()))
    return torch.cat([g.reshape(-1) for g in grads]).double() / max(sigma, 1e-12) ** 2


def compatible_step(actor: FeedbackActor, scores: list, f: torch.Tensor, algo: AlgoConfig,
                    scale: float = 1.0) -> dict:  # fmt: skip
    """Episodic natural actor-critic (Peters & Schaal 2008): least squares ``R_ep ~
    psi_ep . w + b`` over the kept episodes; ``w`` is the natural gradient, and the step
    ``natural_step * w / sqrt(w^T F w)`` (the same length in the same metric as
    :func:`natural_step`'s)."""
    x = torch.stack([a for a, _ in scores])
    n, p = x.shape
    if n <= p:
        raise ValueError(f"algo.nac_critic=compatible regresses {n} episodes on {p} learned "
                         f"parameters and a constant: raise algo.nac_window or "
                         f"algo.episodes_per_update above {p}")  # fmt: skip
    y = torch.tensor([r for _, r in scores], dtype=torch.float64)
    xb = torch.cat([x, torch.ones(n, 1, dtype=x.dtype)], dim=1)
    gram = xb.T @ xb
    gram += 1e-9 * float(torch.diagonal(gram).mean()) * torch.eye(p + 1, dtype=x.dtype)
    w = torch.linalg.solve(gram, xb.T @ y)[:p]
    norm = float(torch.sqrt(torch.clamp(w @ f @ w, min=1e-30)))
    _add_flat(actor, scale * algo.natural_step * w / norm)
    return {"natural_gradient_norm": norm}


def _add_flat(actor: FeedbackActor, step: torch.Tensor) -> None:
    """The learned parameters (``named_parameters`` order, flattened) += ``step``."""
    with torch.no_grad():
        i = 0
        for q in _learned(actor).values():
            q.add_(step[i : i + q.numel()].reshape(q.shape).to(q.dtype))
            i += q.numel()


def _actor_copy(actor: FeedbackActor) -> dict:
    return {"gains": actor.gains.detach().clone(), "w_act": actor.w_act.detach().clone()}


def result_score(
    walks: bool, forward_ns: float, backward_ns: float, tie: float, rank: str = "sum"
) -> list:
    """The result's ranking key, compared as a tuple (higher is better): whether the
    controller walks, then the pushes it survives (``rank="sum"``: forward + backward;
    ``"weaker"``: the smaller of the two, then the sum), then ``tie`` (the walk test's
    distance for a walking controller, the time survived for one that fell)."""
    pushes = [min(forward_ns, backward_ns)] if rank == "weaker" else []
    return [int(walks), *pushes, forward_ns + backward_ns, tie]


def _track_result(state, algo, ev, first, ep, criterion, protocol, m) -> None:
    """Keep the run's result: the best controller by the walk test, then the pushes it
    survives, then the walk test's distance (ties keep the earlier); count how long a
    walking result has held."""
    from cpgrl.evaluate import evaluate_controller

    res = state.result
    walking_result = res is not None and res["score"][0] == 1
    if ev["walks"]:
        due = first or not walking_result or (ep + 1) % algo.result_every < algo.rollout_batch
        if not due:  # a walking controller, but not ranked this time
            _held(state, algo, ep)
            return
        full = evaluate_controller(state.env.config, state.env.cpg_config, state.actor,
                                   protocol, criterion)  # fmt: skip
        fwd = full["largest_push_forward_ns"] or 0.0
        back = full["largest_push_backward_ns"] or 0.0
        score = result_score(True, fwd, back, ev["distance_m"], algo.result_rank)
        m.update(eval_push_forward_ns=fwd, eval_push_backward_ns=back)
        evaluation = full
    else:
        score = result_score(False, 0.0, 0.0, ev["time_survived_s"], algo.result_rank)
        evaluation = None
    if res is None or tuple(score) > tuple(res["score"]):
        state.result = {"episode": ep + 1, "score": score, "actor": _actor_copy(state.actor),
                        "evaluation": None if evaluation is None else _flat(evaluation)}  # fmt: skip
        state.held = 0
        m["result_episode"] = ep + 1
    else:
        _held(state, algo, ep)


def _held(state, algo, ep) -> None:
    if state.result is None or state.result["score"][0] != 1:
        return
    state.held += 1
    if state.held >= algo.settle_after and state.settled is None:
        state.settled = {"episode": ep + 1, "result_episode": state.result["episode"],
                         "result_gains": [float(g) for g in state.result["actor"]["gains"]],
                         "result_evaluation": state.result["evaluation"]}  # fmt: skip


def _flat(evaluation: dict) -> dict:
    from cpgrl.evaluate import summary

    return summary(evaluation)
