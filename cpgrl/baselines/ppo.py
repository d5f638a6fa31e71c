"""PPO from TorchRL on the same robot: the end-to-end baselines and CPG-PPO.

Three policies, the same robot, episode limit, walk criterion and evaluation protocol as
the CPG-actor-critic (``ppo.env``):

- ``"torque"``: an MLP policy on the body env's six joint torques, at the body env's own
  control interval (``ppo.n_substeps``, 5 ms by default);
- ``"virtual"``: an MLP policy over the virtual system's u (the action the CPG-actor-critic
  learns), in place of the linear feedback actor;
- ``"cpg"`` (CPG-PPO): the CPG feedback actor itself (its eight gains) as the policy's
  mean, a learned log-std on the six flexor inputs with the extensors mirrored (the
  CPG-actor-critic's exploration), an MLP value over the body and CPG state. The same
  policy class and exploration as the CPG-actor-critic, another learning rule.

Built as TorchRL's own PPO recipe for MuJoCo locomotion builds it: ``ProbabilisticActor``
(``TanhNormal`` with a state-independent scale for the MLP policies), ``ValueOperator``,
``ClipPPOLoss`` (l2 critic loss, coefficient 0.25, normalised advantages), ``GAE``, a
``Collector`` over an in-process batched env (``ppo.num_envs`` sub-envs; the native
backend steps them in one compiled call), running observation normalisation
(``VecNorm``), 10 epochs of minibatches, the learning rate annealed linearly to zero.

Every batch is one episode slot per sub-env: the collector resets all sub-envs at the
start of a batch and collects ``num_envs x max_steps`` frames (a sub-env that falls
restarts within the slot). So a batch boundary holds no env state, and a checkpoint
there (models, optimiser, normaliser, random states, counters) resumes exactly.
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
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import distributions as D
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import CatTensors, Compose, TransformedEnv, VecNorm
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv, body_fields, protocol_env
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import EvalConfig, evaluate, set_starts
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import Ledger, ProtocolConfig, ResultState, ResultTracker, run_trials, walk_test
from cpgrl.validation import check_choice, check_float, check_int, choice_enum

log = logging.getLogger(__name__)

BODY_KEYS = ["hip_vel", "theta", "dtheta", "contact", "foot_height"]
VIRTUAL_KEYS = [*BODY_KEYS, ("cpg", "u"), ("cpg", "v")]
KINDS = ("torque", "virtual", "cpg")
PPOEnv = choice_enum("PPOEnv", KINDS)


@dataclass
class PPOConfig:
    """Args:
    env: ``"torque"``, ``"virtual"`` or ``"cpg"`` (see the module docstring).
    n_substeps: physics steps (1 ms) per PPO step; None: 5 for ``torque`` (the body env's
        own 5 ms), the virtual env's 30 for ``virtual`` and ``cpg``.
    num_envs: sub-envs side by side in the collector's batched env.
    frames: the budget in frames (PPO steps, summed over sub-envs).
    episodes: an episode budget as well (whichever is reached first; None: frames only).
    epochs, minibatch_size: passes over each batch, and the minibatch.
    lr, anneal_lr: Adam's step, annealed linearly to zero over the frame budget.
    actor_lr: the policy's own step (None: ``lr``). CPG-PPO's eight gains are of order
        1-10, and the CPG-actor-critic steps them at 0.03: at 3e-4 a run of 500 updates
        moves a gain by at most about 0.15.
    separate_clip: clip the policy's and the value network's gradients each to
        ``max_grad_norm`` (False: one clip over both, so the value's gradient, about 20x
        the policy's at the start, scales every policy update).
    gamma, lmbda: discount per PPO step and GAE's lambda.
    horizon_s, gae_horizon_s: set the discount and GAE's lambda from horizons in
        seconds instead, ``1 - dt / H`` at the control interval ``dt`` (0.99 per 5 ms is
        a 0.5 s horizon, less than half a stride; the CPG-actor-critic's is about 2 s).
        Each replaces ``gamma`` / ``lmbda``, which must then stay at their defaults.
    clip_epsilon, entropy_coef, critic_coef, max_grad_norm: the PPO loss.
    hidden: units of each of the two hidden layers (tanh) of the MLPs.
    orthogonal_init: orthogonal weights and zero biases (gain sqrt 2 in the hidden
        layers, 0.01 on the policy's mean head, 1 on the value head), as the PPO
        implementation studies recommend (Huang et al. 2022; Andrychowicz et al. 2021);
        False: torch's default (initial mean torques up to about +-65 N m).
    init_sigma: the policy's initial standard deviation, as a fraction of the action's
        half-range for the MLP policies and in u units for ``cpg`` (the CPG-actor-critic's
        0.5).
    eval_every_frames: the walk test on the deterministic policy after the batch that
        crosses each multiple of this many frames; None: 1,250 simulated seconds for
        ``torque`` (250,000 frames at 5 ms) and 300 for ``virtual`` and ``cpg`` (10,000
        frames at 30 ms, 60 full episodes), at the control interval in use (250,000
        frames would be 1,500 full episodes of ``cpg``, and a 3000-episode CPG-PPO run
        of short falls, 30-45k frames, would see no walk test before its end). The
        CPG-actor-critic tests every 10 episodes (at most 50
        simulated seconds) and after every full-length episode.
    stop_on_walk: stop at the first passed walk test.
    result_every: the benchmark protocol's result rule (:class:`PolicyTracker`): a
        walking policy is put through the selection set at its first walk, whenever no
        walking result is held, and then at every ``result_every``-th walk test.
    normalize_reward: divide each batch's rewards by the running standard deviation of
        the discounted return before GAE (:class:`ReturnScale`; gymnasium's
        ``NormalizeReward``, Stable-Baselines3's ``VecNormalize(norm_reward=True)``: a
        scale only, the reward is not centred, so an alive bonus stays positive).
        The logged returns are the env's own.
    checkpoint_every: call the checkpoint callback every this many batches.
    """

    env: PPOEnv = PPOEnv.torque
    n_substeps: int | None = None
    num_envs: int = 16
    frames: int = 5_000_000
    episodes: int | None = None
    epochs: int = 10
    minibatch_size: int = 1024
    lr: float = 3e-4
    anneal_lr: bool = True
    actor_lr: float | None = None
    separate_clip: bool = False
    gamma: float = 0.99
    lmbda: float = 0.95
    horizon_s: float | None = None
    gae_horizon_s: float | None = None
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.0
    critic_coef: float = 0.25
    max_grad_norm: float = 0.5
    hidden: int = 64
    orthogonal_init: bool = False
    init_sigma: float = 0.5
    eval_every_frames: int | None = None
    stop_on_walk: bool = False
    result_every: int = 4
    normalize_reward: bool = False
    checkpoint_every: int = 5

    def __post_init__(self):
        check_choice("ppo.env", self.env, KINDS)
        if self.n_substeps is not None:
            check_int("ppo.n_substeps", self.n_substeps, 1)
        check_int("ppo.num_envs", self.num_envs, 1)
        check_int("ppo.frames", self.frames, 1)
        if self.episodes is not None:
            check_int("ppo.episodes", self.episodes, 1)
        check_int("ppo.epochs", self.epochs, 1)
        check_int("ppo.minibatch_size", self.minibatch_size, 1)
        check_float("ppo.lr", self.lr, 0.0, lo_open=True)
        check_float("ppo.gamma", self.gamma, 0.0, 1.0, lo_open=True)
        check_float("ppo.lmbda", self.lmbda, 0.0, 1.0)
        if self.actor_lr is not None:
            check_float("ppo.actor_lr", self.actor_lr, 0.0, lo_open=True)
        for key, default, horizon in (("gamma", 0.99, "horizon_s"), ("lmbda", 0.95, "gae_horizon_s")):
            if getattr(self, horizon) is None:
                continue
            check_float(f"ppo.{horizon}", getattr(self, horizon), 0.0, lo_open=True)
            if getattr(self, key) != default:
                raise ValueError(f"ppo.{horizon} replaces ppo.{key}: set one of them "
                                 f"(got ppo.{key}={getattr(self, key)})")  # fmt: skip
        check_float("ppo.clip_epsilon", self.clip_epsilon, 0.0, lo_open=True)
        check_float("ppo.entropy_coef", self.entropy_coef, 0.0)
        check_float("ppo.critic_coef", self.critic_coef, 0.0)
        check_float("ppo.max_grad_norm", self.max_grad_norm, 0.0, lo_open=True)
        check_int("ppo.hidden", self.hidden, 1)
        check_float("ppo.init_sigma", self.init_sigma, 0.0, lo_open=True)
        if self.eval_every_frames is not None:
            check_int("ppo.eval_every_frames", self.eval_every_frames, 1)
        check_int("ppo.result_every", self.result_every, 1)
        check_int("ppo.checkpoint_every", self.checkpoint_every, 1)

    def discounts(self, control_dt: float) -> tuple[float, float]:
        """``(gamma, lambda)`` per PPO step of ``control_dt`` seconds."""

        def per_step(horizon, value, key):
            if horizon is None:
                return value
            if not horizon > control_dt:
                raise ValueError(f"ppo.{key}={horizon} s must exceed the control interval "
                                 f"({control_dt} s)")  # fmt: skip
            return 1.0 - control_dt / horizon

        return (per_step(self.horizon_s, self.gamma, "horizon_s"),
                per_step(self.gae_horizon_s, self.lmbda, "gae_horizon_s"))  # fmt: skip

    def eval_interval(self, control_dt: float) -> int:
        """Frames between walk tests (``eval_every_frames``, or the kind's default in
        simulated seconds at ``control_dt``)."""
        if self.eval_every_frames is not None:
            return self.eval_every_frames
        return max(1, round((1250.0 if self.env == "torque" else 300.0) / control_dt))


# the per-batch metrics of a run (counts since the start): episodes.csv's header
# mean_episode_return is the sum over a sub-env's slot (which can hold several episodes);
# return_per_episode is over the episodes that ended in the batch. The diagnostics are
# means over the batch's minibatch updates (ClipPPOLoss's own terms) and the batch's sigma
# (the policy's scale, in its distribution's units); value_loss is the value network's
# mean squared error (ClipPPOLoss's loss_critic over critic_coef); a term the loss does
# not report is NaN.
DIAGNOSTICS = ("kl_approx", "clip_fraction", "explained_variance", "value_loss", "sigma")
METRICS = ("batch", "episodes", "frames", "mean_episode_length_s", "mean_episode_return",
           "return_per_episode", "reward_per_step", *DIAGNOSTICS, "eval_walks",
           "eval_distance_m", "eval_time_s", "select_fraction", "result_episode",
           "train_sim_s", "eval_sim_s", "wall_s")  # fmt: skip


# --------------------------------------------------------------------------- the envs

def env_config(kind: str, env_cfg: VirtualEnvConfig, cfg: PPOConfig):
    """The config of ``kind``'s base env: the body env's (``torque``, with its control
    interval) or the virtual env's, from the run's ``env`` settings."""
    if kind == "torque":
        return BipedEnvConfig(**{**body_fields(env_cfg), "n_substeps": cfg.n_substeps or 5})
    return (
        env_cfg
        if cfg.n_substeps is None
        else dataclasses.replace(env_cfg, n_substeps=cfg.n_substeps)
    )


def base_env(kind: str, config, cpg_cfg: CPGConfig, n: int, seed=None):
    batch = (n,) if n > 1 else ()
    if kind == "torque":
        return TagaBipedEnv(config, batch_size=batch, seed=seed)
    return VirtualBipedEnv(config, cpg_cfg, batch_size=batch, seed=seed)


def observation_keys(kind: str) -> list:
    return BODY_KEYS if kind == "torque" else VIRTUAL_KEYS


def make_env(kind: str, config, cpg_cfg: CPGConfig, n: int = 1, seed=None,
             norm: VecNorm | None = None) -> TransformedEnv:  # fmt: skip
    """``kind``'s base env (``n`` sub-envs) with an ``"observation"`` vector, normalised
    by ``norm`` where given (a running ``VecNorm`` for training, a frozen copy for tests)."""
    t = [CatTensors(in_keys=observation_keys(kind), out_key="observation", del_keys=False)]
    return TransformedEnv(
        base_env(kind, config, cpg_cfg, n, seed), Compose(*t, *([norm] if norm else []))
    )


# --------------------------------------------------------------------------- CPG-PPO
class MirroredNormal(D.Distribution):
    """``u = loc + kron(eps, (1, -1))``, ``eps ~ N(0, diag(scale^2))`` over the six flexor
    inputs: the CPG-actor-critic's exploration as a distribution over the 12 u's (the
    density is that of the six flexor entries; the extensors follow)."""

    arg_constraints: dict = {}
    has_rsample = True

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor):
        self.loc, self.scale = loc, scale
        self._flexor = D.Normal(loc[..., 0::2], scale)
        super().__init__(
            batch_shape=loc.shape[:-1], event_shape=loc.shape[-1:], validate_args=False
        )

    def _mirror(self, eps: torch.Tensor) -> torch.Tensor:
        return torch.stack([eps, -eps], -1).reshape(*eps.shape[:-1], 12)

    def rsample(self, sample_shape=()) -> torch.Tensor:
        flex = self._flexor.rsample(torch.Size(sample_shape))
        return self.loc.expand(*flex.shape[:-1], 12) + self._mirror(flex - self.loc[..., 0::2])

    def sample(self, sample_shape=()) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return self._flexor.log_prob(value[..., 0::2]).sum(-1)

    def entropy(self) -> torch.Tensor:
        return self._flexor.entropy().sum(-1)

    @property
    def mean(self) -> torch.Tensor:
        return self.loc

    @property
    def mode(self) -> torch.Tensor:
        return self.loc

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.loc


class CPGPolicyNet(nn.Module):
    """``(sensors, y) -> (loc, scale)``: the feedback actor's u as the mean, a learned
    state-independent scale on the six flexor inputs."""

    def __init__(self, actor: FeedbackActor, init_sigma: float):
        super().__init__()
        self.actor = actor
        self.log_scale = nn.Parameter(torch.full((6,), math.log(init_sigma)))

    def forward(self, sensors: torch.Tensor, y: torch.Tensor):
        loc = self.actor(sensors, y)
        return loc, self.log_scale.exp().expand(*loc.shape[:-1], 6)


# --------------------------------------------------------------------------- modules
def build_modules(env: TransformedEnv, cfg: PPOConfig, actor_cfg: ActorConfig | None = None):
    """The policy and the value network of ``cfg.env`` (lazy shapes initialised)."""
    spec = env.action_spec_unbatched
    n_act = spec.shape[-1]
    if cfg.env == "cpg":
        net = CPGPolicyNet(FeedbackActor(actor_cfg or ActorConfig()), cfg.init_sigma)
        module = TensorDictModule(net, in_keys=["sensors", ("cpg", "y")], out_keys=["loc", "scale"])
        actor = ProbabilisticActor(module, spec=env.full_action_spec_unbatched, in_keys=["loc", "scale"],
                                   distribution_class=MirroredNormal, return_log_prob=True)  # fmt: skip
    else:
        net = nn.Sequential(
            MLP(out_features=n_act, depth=2, num_cells=cfg.hidden, activation_class=nn.Tanh),
            AddStateIndependentNormalScale(
                n_act, scale_lb=1e-4, init_value=math.log(cfg.init_sigma)
            ),  # fmt: skip
        )
        module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
        actor = ProbabilisticActor(
            module, spec=env.full_action_spec_unbatched, in_keys=["loc", "scale"],
            distribution_class=TanhNormal, return_log_prob=True,
            distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        )  # fmt: skip
    value = ValueOperator(MLP(out_features=1, depth=2, num_cells=cfg.hidden, activation_class=nn.Tanh),
                          in_keys=["observation"])  # fmt: skip
    with torch.no_grad():  # lazy shapes
        td = env.fake_tensordict()
        actor(td)
        value(td)
    if cfg.orthogonal_init:
        if cfg.env != "cpg":  # CPG-PPO's mean is the feedback actor: its gains stay as set
            orthogonal_init(net[0], head_gain=0.01)
        orthogonal_init(value.module, head_gain=1.0)
    return actor, value


def orthogonal_init(mlp: nn.Module, head_gain: float) -> None:
    """Orthogonal weights (gain sqrt 2; ``head_gain`` on the last layer) and zero biases
    for every ``nn.Linear`` of ``mlp``."""
    layers = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for k, layer in enumerate(layers):
            nn.init.orthogonal_(layer.weight, gain=head_gain if k == len(layers) - 1 else math.sqrt(2))
            nn.init.zeros_(layer.bias)


def frozen_env_factory(kind: str, config, cpg_cfg: CPGConfig, norm: VecNorm | None):
    """``make_env`` of :func:`cpgrl.evaluate.evaluate` and of :mod:`cpgrl.protocol` for a
    PPO policy: batched, noise-free, the observation normalised by a frozen copy of the
    training statistics; ``starts``: each sub-env's ``(q, dq)`` (None: the reference)."""

    def factory(per_env, duration_s, starts=None):
        cfg = protocol_env(config, episode_s=duration_s)
        env = make_env(
            kind, cfg, cpg_cfg, len(per_env), norm=None if norm is None else norm.frozen_copy()
        )
        env.base_env.set_perturbations([[*cfg.perturbations, *ps] for ps in per_env])
        set_starts(env.base_env, starts)
        return env

    return factory


# --------------------------------------------------------------------------- the protocol
class PolicyTracker(ResultTracker):
    """The benchmark protocol's result rule (:class:`cpgrl.protocol.ResultTracker`) for a
    PPO policy: the selection set runs on the deterministic policy with its observation
    statistics frozen, and a kept result is a snapshot of the policy's weights and those
    statistics (with ``"key"``, the batch it was taken after)."""

    def __init__(self, protocol: ProtocolConfig, criterion: WalkCriterion, make_env_of,
                 norm_of: Callable[[], VecNorm], batch_of: Callable[[], int], settle_after: int,
                 kept: dict):  # fmt: skip
        super().__init__(protocol, criterion, None, None, every=1, settle_after=settle_after)
        self.make_env_of, self.norm_of, self.batch_of = make_env_of, norm_of, batch_of
        self.kept = kept

    def select(self, actor, ev: dict) -> dict:
        return run_trials(self.make_env_of(self.norm_of()), actor, self.protocol, self.criterion,
                          "selection", walk=ev)  # fmt: skip

    def snapshot(self, actor) -> dict:
        return {"key": f"batch{self.batch_of()}", **policy_snapshot(actor, self.norm_of())}

    def current(self, state) -> dict | None:
        """The result as a mark records it (its snapshot put in ``kept`` under its key:
        every mark's result, including one recorded while a selection set is paid for)."""
        r = state.result
        if r is None:
            return None
        snap = r["actor"]
        self.kept.setdefault(snap["key"], {k: v for k, v in snap.items() if k != "key"})
        return {"episode": r["episode"], "walks": bool(r["score"][0]), "policy": snap["key"]}


def policy_snapshot(actor: nn.Module, norm: VecNorm) -> dict:
    """``{"actor", "norm"}``: copies of the policy's weights and of the observation
    statistics (VecNorm's ``state_dict`` holds its live buffers, updated in place as
    training goes on: a snapshot must copy them)."""
    return {"actor": {k: v.clone() for k, v in actor.state_dict().items()},
            "norm": copy.deepcopy(norm.state_dict())}  # fmt: skip


class ReturnScale:
    """Reward scaling by the running standard deviation of the discounted return, as
    gymnasium's ``NormalizeReward`` (Engstrom et al. 2020): per sub-env
    ``G_t = gamma G_{t-1} (1 - done_{t-1}) + r_t`` from each slot's start (the collector
    resets every sub-env there; the return restarts after every done, a time limit's
    included, as Stable-Baselines3's ``VecNormalize``), the running variance of every
    ``G_t`` seen (Chan's parallel update), each batch's rewards divided by
    ``sqrt(var + eps)`` after the batch's returns are counted. State: ``count``, ``mean``, ``var`` (float64)."""

    def __init__(self, gamma: float, eps: float = 1e-8):
        self.gamma, self.eps = gamma, eps
        self.count, self.mean, self.var = 1e-4, 0.0, 1.0  # gymnasium's start

    def __call__(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """``reward``, ``done``: ``(n, T)``; returns the scaled rewards."""
        r = reward.double()
        g = torch.zeros(r.shape[0], dtype=torch.float64)
        returns = torch.empty_like(r)
        for t in range(r.shape[1]):
            g = g * self.gamma + r[:, t]
            returns[:, t] = g
            g = g * (~done[:, t]).double()
        n = returns.numel()
        b_mean, b_var = float(returns.mean()), float(returns.var(unbiased=False))
        delta, tot = b_mean - self.mean, self.count + n
        self.mean += delta * n / tot
        self.var = (self.var * self.count + b_var * n + delta**2 * self.count * n / tot) / tot
        self.count = tot
        return (r / math.sqrt(self.var + self.eps)).to(reward.dtype)

    def state_dict(self) -> dict:
        return {"count": self.count, "mean": self.mean, "var": self.var}

    def load_state_dict(self, sd: dict) -> None:
        self.count, self.mean, self.var = sd["count"], sd["mean"], sd["var"]


# --------------------------------------------------------------------------- training
@dataclass
class PPOState:
    """Everything a PPO run needs to continue exactly at a batch boundary."""

    actor: nn.Module
    value: nn.Module
    optim: torch.optim.Optimizer
    norm: VecNorm
    env: TransformedEnv
    collector: Collector
    batches: int = 0
    frames: int = 0
    episodes: int = 0
    wall_s: float = 0.0
    history: list = dataclasses.field(default_factory=list)
    first_walk: dict | None = None  # {"episodes", "frames", "wall_s", "batch", "actor"}
    ledger: Ledger = dataclasses.field(default_factory=lambda: Ledger(ProtocolConfig().budgets_s()))
    track: ResultState = dataclasses.field(default_factory=ResultState)
    kept: dict = dataclasses.field(default_factory=dict)  # the snapshots the marks recorded
    walk_tests: int = 0
    reward_scale: dict | None = None  # ReturnScale's state (ppo.normalize_reward)

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "value": self.value.state_dict(),
            "optim": self.optim.state_dict(), "norm": self.norm.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "env_rng": self.env.base_env._rng.bit_generator.state,
            "batches": self.batches, "frames": self.frames, "episodes": self.episodes,
            "wall_s": self.wall_s, "history": list(self.history), "first_walk": self.first_walk,
            "ledger": self.ledger.state_dict(), "track": dataclasses.asdict(self.track),
            "kept": self.kept, "walk_tests": self.walk_tests, "reward_scale": self.reward_scale,
        }  # fmt: skip

    def load_state_dict(self, sd: dict) -> None:
        self.actor.load_state_dict(sd["actor"])
        self.value.load_state_dict(sd["value"])
        self.optim.load_state_dict(sd["optim"])
        self.norm.load_state_dict(sd["norm"])
        torch.set_rng_state(sd["torch_rng"])
        self.env.base_env._rng.bit_generator.state = sd["env_rng"]
        for k in ("batches", "frames", "episodes", "wall_s", "first_walk", "kept", "walk_tests",
                  "reward_scale"):  # fmt: skip
            setattr(self, k, sd[k])
        self.history = list(sd["history"])
        self.ledger.load_state_dict(sd["ledger"])
        self.track = ResultState(**sd["track"])


def build(env_cfg: VirtualEnvConfig, cpg_cfg: CPGConfig, cfg: PPOConfig, seed: int,
          actor_cfg: ActorConfig | None = None,
          protocol: ProtocolConfig | None = None) -> PPOState:  # fmt: skip
    """A fresh PPO state (seeded: the same seed gives the same run), its ledger at the
    ``protocol``'s budget marks."""
    torch.manual_seed(seed)
    config = env_config(cfg.env, env_cfg, cfg)
    norm = VecNorm(in_keys=["observation"], decay=0.99999, eps=1e-2)
    env = make_env(cfg.env, config, cpg_cfg, cfg.num_envs, seed=seed, norm=norm)
    actor, value = build_modules(env, cfg, actor_cfg)
    if cfg.actor_lr is None and not cfg.separate_clip:
        optim = torch.optim.Adam([*actor.parameters(), *value.parameters()], lr=cfg.lr, eps=1e-5)
    else:  # one group per network (Adam is per parameter: the same as two Adams)
        optim = torch.optim.Adam([{"params": list(actor.parameters()), "lr": cfg.actor_lr or cfg.lr},
                                  {"params": list(value.parameters()), "lr": cfg.lr}], eps=1e-5)  # fmt: skip
    for g in optim.param_groups:
        g["base_lr"] = g["lr"]
    # built here, before a resumed run loads its state: the collector's set-up resets the
    # env (drawing randomness and feeding the normaliser), which the checkpoint then undoes
    collector = Collector(env, actor, frames_per_batch=cfg.num_envs * env.base_env.config.max_steps,
                          total_frames=-1, reset_at_each_iter=True)  # fmt: skip
    ledger = Ledger((protocol or ProtocolConfig()).budgets_s())
    return PPOState(actor, value, optim, norm, env, collector, ledger=ledger)


def frames_per_batch(state: PPOState, cfg: PPOConfig) -> int:
    """One episode slot per sub-env: ``num_envs x`` the env's steps per episode."""
    return cfg.num_envs * state.env.base_env.config.max_steps


def frame_budget(cfg: PPOConfig, protocol: ProtocolConfig, control_dt: float) -> int:
    """The frames a run trains for at most: ``ppo.frames``, or the frames of the
    protocol's last mark at ``control_dt`` if sooner (what the step anneals over)."""
    return min(cfg.frames, math.ceil(protocol.budgets_s()[-1] / control_dt))


def budget_spent(state: PPOState, cfg: PPOConfig) -> bool:
    """The frame or episode budget reached, the protocol's last budget mark recorded, or
    the first walk with ``stop_on_walk``."""
    return (state.frames >= cfg.frames or (cfg.episodes is not None and state.episodes >= cfg.episodes)
            or state.ledger.exhausted
            or (cfg.stop_on_walk and state.first_walk is not None))  # fmt: skip


def run_ppo(state: PPOState, env_cfg: VirtualEnvConfig, cpg_cfg: CPGConfig, cfg: PPOConfig,
            criterion: WalkCriterion | None = None,
            progress: Callable[[dict], None] | None = None,
            checkpoint: Callable[[PPOState], None] | None = None,
            protocol: ProtocolConfig | None = None) -> dict:  # fmt: skip
    """Train from ``state`` (fresh from :func:`build`, or resumed) to the budget; one
    history row per batch (frames, episodes, wall seconds from the start, rollouts and
    walk tests included).

    Under the benchmark protocol (``protocol``; :mod:`cpgrl.protocol`): every batch's
    frames are simulated seconds spent on training (``frames x`` the control interval,
    the steps after a fall within a slot included), every walk test and selection set
    on evaluation; the result is picked by :class:`PolicyTracker` and recorded at the
    budget marks (its snapshot kept in ``state.kept``); the run ends at the last mark
    (or ``ppo.frames`` / ``ppo.episodes``, whichever comes first).

    Returns ``{"walked", "episodes_to_walk", "frames_to_walk", "wall_s_to_walk",
    "episodes", "frames", "result", "budget", "anytime", "history"}``."""
    criterion = criterion or WalkCriterion()
    protocol = protocol or ProtocolConfig()
    config = env_config(cfg.env, env_cfg, cfg)
    fpb = frames_per_batch(state, cfg)
    n_batches = max(1, math.ceil(frame_budget(cfg, protocol, config.control_dt) / fpb))
    every = cfg.eval_interval(config.control_dt)  # frames between walk tests
    updates_per_batch = cfg.epochs * math.ceil(fpb / cfg.minibatch_size)
    loss = ClipPPOLoss(state.actor, state.value, clip_epsilon=cfg.clip_epsilon,
                       entropy_bonus=cfg.entropy_coef > 0, entropy_coeff=cfg.entropy_coef,
                       critic_coeff=cfg.critic_coef, loss_critic_type="l2", normalize_advantage=True)  # fmt: skip
    gamma, lmbda = cfg.discounts(config.control_dt)
    gae = GAE(gamma=gamma, lmbda=lmbda, value_network=state.value, average_gae=False)
    scale = None
    if cfg.normalize_reward:
        scale = ReturnScale(gamma)
        if state.reward_scale is not None:
            scale.load_state_dict(state.reward_scale)
    t_start = time.perf_counter() - state.wall_s
    n_updates = state.batches * updates_per_batch
    groups = [[p for g in state.optim.param_groups for p in g["params"]]]
    if cfg.separate_clip:
        groups = [list(g["params"]) for g in state.optim.param_groups]
    ledger, track = state.ledger, state.track

    def make_env_of(norm):
        return frozen_env_factory(cfg.env, config, cpg_cfg, norm)

    tracker = PolicyTracker(protocol, criterion, make_env_of, lambda: state.norm,
                            lambda: state.batches - 1, settle_after=10**9, kept=state.kept)  # fmt: skip

    def current():  # the result at a mark (its snapshot kept for the report)
        return tracker.current(track)

    for batch in [] if budget_spent(state, cfg) else state.collector:  # a finished run's resume
        # (num_envs, T) whatever the env's batch (one sub-env's batch is (T,))
        done = batch["next", "done"].reshape(cfg.num_envs, -1)
        reward = batch["next", "reward"].reshape(cfg.num_envs, -1)
        n_done = int(done.sum())
        ledger.spend("train", fpb * config.control_dt, current, episodes=n_done)
        if ledger.exhausted:  # the last mark is recorded: this batch, simulated and charged
            # (its observations in the normaliser), is past the budget and trains nothing
            if checkpoint is not None:
                checkpoint(state)
            break
        state.episodes += n_done
        lengths = batch["next", "time"].reshape(cfg.num_envs, -1)[done]
        returns = reward.sum(-1)  # per sub-env slot
        ended = episode_returns(reward, done)
        reward_per_step = float(reward.mean())
        if scale is not None:
            shape = batch["next", "reward"].shape
            batch["next", "reward"] = scale(reward, done).reshape(shape)
            state.reward_scale = scale.state_dict()
        with torch.no_grad():
            gae(batch)
        keys = {*loss.in_keys, "advantage", "value_target"}  # what the loss reads, contiguous
        flat = batch.select(*keys, strict=False).reshape(-1).contiguous()
        diag = {k: [] for k in ("kl_approx", "clip_fraction", "explained_variance", "loss_critic")}
        for _ in range(cfg.epochs):
            for idx in torch.randperm(len(flat)).split(cfg.minibatch_size):
                if cfg.anneal_lr:
                    for g in state.optim.param_groups:
                        g["lr"] = g.get("base_lr", cfg.lr) * max(
                            0.0, 1.0 - n_updates / (n_batches * updates_per_batch)
                        )
                terms = loss(flat[idx])
                total = terms["loss_objective"] + terms["loss_critic"]
                if cfg.entropy_coef > 0:
                    total = total + terms["loss_entropy"]
                state.optim.zero_grad()
                total.backward()
                for params in groups:
                    nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                state.optim.step()
                n_updates += 1
                for k in diag:  # a term the loss does not report stays NaN, never 0
                    if k in terms.keys():
                        diag[k].append(float(terms[k].detach().mean()))
        before = state.frames
        state.frames += fpb
        state.batches += 1
        row = {"batch": state.batches - 1, "episodes": state.episodes, "frames": state.frames,
               "mean_episode_length_s": float(lengths.mean()) if len(lengths) else float("nan"),
               "mean_episode_return": float(returns.mean()),
               "return_per_episode": float(ended.mean()) if len(ended) else float("nan"),
               "reward_per_step": reward_per_step,
               **{k: _mean(diag[k]) for k in ("kl_approx", "clip_fraction", "explained_variance")},
               # ClipPPOLoss's loss_critic carries critic_coef: the column is the value's MSE
               "value_loss": _mean(diag["loss_critic"]) / cfg.critic_coef if cfg.critic_coef > 0
               else float("nan"), "sigma": float(batch["scale"].mean())}  # fmt: skip
        if state.frames // every > before // every:
            ev, _ = walk_test(make_env_of(state.norm), state.actor, criterion, protocol)
            ledger.spend("eval", ev["sim_s"], current)
            row.update(eval_walks=ev["walks"], eval_distance_m=ev["distance_m"],
                       eval_time_s=ev["time_survived_s"])  # fmt: skip
            first = ev["walks"] and state.first_walk is None
            if first:
                state.first_walk = {"episodes": state.episodes, "frames": state.frames,
                                    "wall_s": time.perf_counter() - t_start, "batch": row["batch"],
                                    **policy_snapshot(state.actor, state.norm)}  # fmt: skip
            tracker.track(track, state.actor, ev, first, state.episodes - 1, row, ledger,
                          due=state.walk_tests % cfg.result_every == 0)  # fmt: skip
            state.walk_tests += 1
        row.update(train_sim_s=ledger.train_s, eval_sim_s=ledger.eval_s)
        state.wall_s = time.perf_counter() - t_start
        row["wall_s"] = state.wall_s
        state.history.append(row)
        if progress is not None:
            progress(row)
        stop = budget_spent(state, cfg)
        if checkpoint is not None and (state.batches % cfg.checkpoint_every == 0 or stop):
            checkpoint(state)
        if stop:
            break
    finished = copy.deepcopy(ledger)  # (a copy: a resume with a larger budget goes on)
    finished.finish(current)
    fw, res = state.first_walk, tracker.current(track)
    return {"walked": fw is not None, "episodes_to_walk": fw and fw["episodes"],
            "frames_to_walk": fw and fw["frames"], "wall_s_to_walk": fw and round(fw["wall_s"], 1),
            "episodes": state.episodes, "frames": state.frames,
            "result": None if res is None else {**res, "selection": track.result["evaluation"]},
            "budget": finished.summary(), "anytime": finished.anytime,
            "history": state.history}  # fmt: skip


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def episode_returns(reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """The returns of the episodes that end in a batch (``reward``, ``done``: ``(n, T)``,
    each row a sub-env's slot, which may hold several episodes; the first starts at the
    slot's start, the collector resetting every sub-env there)."""
    out = []
    for r, d in zip(reward, done):
        ends = torch.nonzero(d).flatten().tolist()
        start = 0
        for e in ends:
            out.append(float(r[start : e + 1].sum()))
            start = e + 1
    return torch.tensor(out)


def evaluate_policy(state: PPOState, env_cfg: VirtualEnvConfig, cpg_cfg: CPGConfig, cfg: PPOConfig,
                    protocol: EvalConfig | None = None, criterion: WalkCriterion | None = None,
                    snapshot: dict | None = None) -> dict:  # fmt: skip
    """The evaluation protocol on the current policy (or on a ``snapshot`` of it: the
    first walk's ``{"actor", "norm"}``)."""
    config = env_config(cfg.env, env_cfg, cfg)
    actor, norm = state.actor, state.norm
    if snapshot is not None:
        actor, norm = copy.deepcopy(state.actor), state.norm.frozen_copy()
        actor.load_state_dict(snapshot["actor"])
        norm.load_state_dict(snapshot["norm"])
    return evaluate(frozen_env_factory(cfg.env, config, cpg_cfg, norm), actor, protocol, criterion)


def method_name(kind: str) -> str:
    return "cpg_ppo" if kind == "cpg" else f"ppo_{kind}"


def cpg_gains(actor: nn.Module) -> list[float] | None:
    """CPG-PPO's eight gains (the policy's mean), or None for an MLP policy."""
    for m in actor.modules():
        if isinstance(m, CPGPolicyNet):
            return [float(g) for g in m.actor.gains.detach()]
    return None


# --------------------------------------------------------------------------- replay
@dataclass
class RunPolicy:
    """A PPO run's saved policy with the env it acts on (see :func:`load_run_policy`)."""

    method: str
    kind: str
    config: object  # the base env's config
    cpg: CPGConfig
    actor: nn.Module
    norm: VecNorm  # frozen
    control_dt: float
    gains: list[float] | None


def _read_policy_file(run) -> dict:
    from pathlib import Path

    from cpgrl import runs

    path = Path(run) / "policy.pt"
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001  (a missing, truncated or foreign file)
        raise runs.RunFolderError(f"{path} cannot be read ({type(err).__name__}: {err})") from None
    if not isinstance(saved, dict) or saved.get("format") != "cpgrl-ppo-policy":
        raise runs.RunFolderError(f"{path} is not a cpgrl PPO policy file")
    return saved


def _run_policy(cfg, weights: dict, stats: dict, env_cfg=None) -> RunPolicy:
    """The policy of the run config ``cfg`` (a ``PPORunConfig``) with ``weights`` and the
    observation statistics ``stats`` (``env_cfg``: in place of the run's ``env``)."""
    config = env_config(cfg.ppo.env, env_cfg or cfg.env, cfg.ppo)
    norm = VecNorm(in_keys=["observation"], decay=0.99999, eps=1e-2)
    env = make_env(cfg.ppo.env, config, cfg.cpg, 1, norm=norm)
    actor, _ = build_modules(env, cfg.ppo, cfg.actor)
    actor.load_state_dict(weights)
    norm.load_state_dict(stats)
    return RunPolicy(method=method_name(cfg.ppo.env), kind=cfg.ppo.env, config=config,
                     cpg=cfg.cpg, actor=actor, norm=norm.frozen_copy(), control_dt=config.control_dt,
                     gains=cpg_gains(actor))  # fmt: skip


def load_run_policy(run, which: str = "final") -> RunPolicy:
    """The ``which`` policy (``"final"`` or ``"first_walk"``) of a finished PPO run folder
    (``policy.pt``), on the run's own env with its observation statistics frozen."""
    from cpgrl import runs
    from cpgrl.config import PPORunConfig

    if which not in ("final", "first_walk"):
        raise runs.RunFolderError(f"a PPO run's policies are final and first_walk, not {which!r}")
    cfg = runs.run_config(run, PPORunConfig)
    saved = _read_policy_file(run)
    if which == "first_walk" and saved["first_walk"] is None:
        raise runs.RunFolderError(f"{run} never passed the walk test: it has no first_walk policy")
    weights, stats = ((saved["final"], saved["norm"]) if which == "final"
                      else (saved["first_walk"]["actor"], saved["first_walk"]["norm"]))  # fmt: skip
    return _run_policy(cfg, weights, stats)


def load_result_policies(run, env_cfg=None) -> dict[str, RunPolicy]:
    """The results a PPO run recorded at its budget marks (``policy.pt``'s ``results``,
    by the key its ``summary.json``'s marks name); ``env_cfg``: in place of the run's env
    (another backend)."""
    from cpgrl import runs
    from cpgrl.config import PPORunConfig

    cfg = runs.run_config(run, PPORunConfig)
    saved = _read_policy_file(run)
    if "results" not in saved:
        raise runs.RunFolderError(f"{run}/policy.pt holds no budget-mark results (a run from "
                                  "before the benchmark protocol)")  # fmt: skip
    return {k: _run_policy(cfg, r["actor"], r["norm"], env_cfg) for k, r in saved["results"].items()}


def policy_env_factory(p: RunPolicy):
    """:mod:`cpgrl.protocol`'s ``make_env`` for a saved policy."""
    return frozen_env_factory(p.kind, p.config, p.cpg, p.norm)


def policy_rollout(p: RunPolicy, frame_size=(320, 240)):
    """``rollout(duration_s, frame_every_s) -> trajectory`` of a saved policy."""
    from cpgrl.evaluate import rollout_recorded

    def rollout(duration_s, every):
        cfg = protocol_env(p.config, episode_s=duration_s)
        env = make_env(p.kind, cfg, p.cpg, 1, norm=p.norm.frozen_copy())
        return rollout_recorded(env, p.actor, every, frame_size)

    return rollout
