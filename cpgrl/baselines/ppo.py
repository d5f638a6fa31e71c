"""PPO from TorchRL on the same robot: the usual end-to-end baseline.

Two settings, the same reward, episode limit and walk criterion as the CPG-actor-critic:
``env="torque"`` (an MLP policy on the body env's six joint torques) and
``env="virtual"`` (an MLP policy over the virtual system's u, the action the
CPG-actor-critic learns, in place of the linear feedback actor). Built the way TorchRL
users build PPO: ``ProbabilisticActor`` with a ``TanhNormal``, ``ValueOperator``,
``ClipPPOLoss``, ``GAE``, a ``Collector``, observations concatenated and normalised by
transforms.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import CatTensors, ObservationNorm, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig
from cpgrl.evaluate import walk_test_policy
from cpgrl.gait import WalkCriterion

log = logging.getLogger(__name__)

BODY_KEYS = ["hip_vel", "theta", "dtheta", "contact", "foot_height"]
VIRTUAL_KEYS = [*BODY_KEYS, ("cpg", "u"), ("cpg", "v")]


@dataclass
class PPOConfig:
    """Args:
    env: ``"torque"`` (body env, six torques) or ``"virtual"`` (virtual system, u).
    episodes: the budget, in episodes (counted from the collector's done flags).
    frames_per_batch, epochs, minibatch_size: PPO's data per update and passes over it.
    lr, gamma, lmbda, clip_epsilon, entropy_coef, hidden: the usual PPO settings.
    eval_every: run the walk test after every this many collector batches.
    stop_on_walk: stop at the first passed walk test.
    """

    env: str = "virtual"
    episodes: int = 3000
    frames_per_batch: int = 1000
    epochs: int = 5
    minibatch_size: int = 250
    lr: float = 3e-4
    gamma: float = 0.985
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 1e-3
    hidden: int = 64
    eval_every: int = 5
    stop_on_walk: bool = True

    def __post_init__(self):
        if self.env not in ("torque", "virtual"):
            raise ValueError(f"ppo.env must be 'torque' or 'virtual', got {self.env!r}")


def make_env(
    kind: str, env_cfg: VirtualEnvConfig, cpg_cfg: CPGConfig, seed: int, episode_s=None
) -> TransformedEnv:
    """The base env for ``kind`` with an ``"observation"`` vector (not yet normalised)."""
    cfg = env_cfg if episode_s is None else dataclasses.replace(env_cfg, episode_s=episode_s)
    if kind == "torque":
        fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(BipedEnvConfig)}
        base, keys = TagaBipedEnv(BipedEnvConfig(**fields), seed=seed), BODY_KEYS
    else:
        base, keys = VirtualBipedEnv(cfg, cpg_cfg, seed=seed), VIRTUAL_KEYS
    return TransformedEnv(base, CatTensors(in_keys=keys, out_key="observation", del_keys=False))


def build_modules(env: TransformedEnv, cfg: PPOConfig):
    """The policy (TanhNormal over the action box) and the value network."""
    n_act = env.action_spec.shape[-1]
    net = nn.Sequential(
        MLP(out_features=2 * n_act, depth=2, num_cells=cfg.hidden, activation_class=nn.Tanh),
        NormalParamExtractor(),
    )
    spec = env.action_spec
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=spec, in_keys=["loc", "scale"], distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high}, return_log_prob=True,
    )  # fmt: skip
    value = ValueOperator(MLP(out_features=1, depth=2, num_cells=cfg.hidden, activation_class=nn.Tanh),
                          in_keys=["observation"])  # fmt: skip
    with torch.no_grad():  # initialise lazy shapes
        td = env.reset()
        actor(td)
        value(td)
    return actor, value


def run_ppo(
    env_cfg: VirtualEnvConfig,
    cpg_cfg: CPGConfig,
    cfg: PPOConfig,
    seed: int,
    criterion: WalkCriterion | None = None,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Train PPO until the episode budget (or the first walk); returns
    ``{"walked", "episodes_to_walk", "episodes", "history", "state"}`` with one history
    row per collector batch and the final state dicts (for a checkpoint file)."""
    criterion = criterion or WalkCriterion()
    torch.manual_seed(seed)
    env = make_env(cfg.env, env_cfg, cpg_cfg, seed)
    norm = ObservationNorm(in_keys=["observation"], standard_normal=True)
    env.append_transform(norm)
    norm.init_stats(num_iter=200, reduce_dim=0, cat_dim=0)
    actor, value = build_modules(env, cfg)
    loss = ClipPPOLoss(actor, value, clip_epsilon=cfg.clip_epsilon, entropy_coeff=cfg.entropy_coef,
                       normalize_advantage=True)  # fmt: skip
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.lmbda, value_network=value, average_gae=False)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.lr)
    eval_env = make_env(cfg.env, env_cfg, cpg_cfg, seed, episode_s=criterion.duration_s)
    eval_env.append_transform(norm.clone())
    collector = Collector(env, actor, frames_per_batch=cfg.frames_per_batch, total_frames=-1,
                          auto_register_policy_transforms=True)  # fmt: skip
    episodes, history, first_walk = 0, [], None
    for i, batch in enumerate(collector):
        t0 = time.perf_counter()
        done = batch["next", "done"].flatten()
        episodes += int(done.sum())
        lengths = batch["next", "time"].flatten()[done]
        with torch.no_grad():
            gae(batch)
        flat = batch.reshape(-1)
        for _ in range(cfg.epochs):
            for idx in torch.randperm(len(flat)).split(cfg.minibatch_size):
                terms = loss(flat[idx])
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optim.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
        row = {"batch": i, "episodes": episodes, "frames": (i + 1) * cfg.frames_per_batch,
               "mean_episode_length_s": float(lengths.mean()) if len(lengths) else float("nan"),
               "reward_per_step": float(batch["next", "reward"].mean()), "wall_s": time.perf_counter() - t0}  # fmt: skip
        if (i + 1) % cfg.eval_every == 0:
            ev = walk_test_policy(eval_env, actor, criterion)
            row.update(
                eval_walks=ev["walks"],
                eval_distance_m=ev["distance_m"],
                eval_time_s=ev["time_survived_s"],
            )
            if ev["walks"] and first_walk is None:
                first_walk = episodes
        history.append(row)
        if progress is not None:
            progress(row)
        if episodes >= cfg.episodes or (cfg.stop_on_walk and first_walk is not None):
            break
    collector.shutdown()
    state = {"actor": actor.state_dict(), "value": value.state_dict(), "optimizer": optim.state_dict(),
             "obs_norm": norm.state_dict(), "batches": len(history), "episodes": episodes}  # fmt: skip
    return {"walked": first_walk is not None, "episodes_to_walk": first_walk, "episodes": episodes,
            "history": history, "state": state}  # fmt: skip
