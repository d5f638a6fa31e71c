"""Where the CPG-actor-critic's first episodes go: how well its actor step points uphill.

    python benchmarks/gradient_quality.py [--seeds 0 1 2] [--episodes 600] [--every 25]
        [--signal dq_du|advantage] [--learner default|paper]

Trains the CPG-actor-critic on the native backend and, every ``--every`` episodes,
compares the direction of its actor gradient on that episode (``sum_t dQ/du . du/da``
from the critic, the paper's eq. 9) with the true gradient of the noise-free 5 s
return in the gains, by central finite differences (step 0.05, the 16 rollouts in one
batched call); the cosine between the two, the critic's TD error and units, the episode
length and the return gradient's norm are logged. The same probe episode also gives the
likelihood-ratio direction (``algo/update=advantage``: the critic's n-step
advantage times the exploration's score) and its cosine (``cosine_advantage``), so the
two signals are compared on the same critic and the same episode; ``--signal`` picks
which of them trains the learner. The probe episode is held out (its own noise; the
critic never trains on it): ``q_r2`` is the R^2 of the critic's Q(z_t) against the
episode's measured discounted return from t (bootstrapped with Q past a 5 s end, zero
after a fall), over its steps. ``--learner paper``: the 2002 paper's learner as
``algo=paper`` composes it (41 inputs with u itself, the one-step target, SGD at its
step or ``--lr``) instead of the default (19 inputs, 10-step target, Adam). The last stdout line
is one JSON object with the per-seed rows and the means per stretch of 100 episodes.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from cpgrl.algos.cpg_ac import (
    AlgoConfig,
    CPGActorLoss,
    CPGAdvantageLoss,
    FlexorNoise,
    build,
    exploration_policy,
    nstep_advantage,
    train,
)
from cpgrl.algos.critics import nstep_target
from cpgrl.baselines.cmaes import population_returns
from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig


def true_gradient(env: VirtualBipedEnv, gains: np.ndarray, h: float = 0.05) -> np.ndarray:
    cands = np.concatenate([gains + h * np.eye(8), gains - h * np.eye(8)])
    r = np.array([x["return"] for x in population_returns(env, cands)])
    return (r[:8] - r[8:]) / (2 * h)


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    return round(float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-30)), 3)


def _ascent(actor, loss) -> np.ndarray:
    actor.zero_grad()
    (-loss["loss_actor"]).backward()
    g = actor.gains.grad.detach().double().numpy().copy()
    actor.zero_grad()
    return g


def preset(learner: str):
    """The learner's ``(algo, critic)`` configs as ``train.py`` composes them: the default
    or ``algo=paper`` (conf/algo/paper.yaml: its critic, target, optimiser and step)."""
    from hydra import compose, initialize_config_module

    from cpgrl.config import register_configs, to_dataclass

    register_configs()
    with initialize_config_module(version_base="1.3", config_module="cpgrl.conf"):
        cfg = to_dataclass(compose("train", overrides=["algo=paper"] if learner == "paper" else []))
    return cfg.algo, cfg.critic


def r2(q: np.ndarray, g: np.ndarray) -> float:
    """R^2 of predictions ``q`` against measurements ``g``."""
    return round(float(1.0 - ((q - g) ** 2).sum() / max(((g - g.mean()) ** 2).sum(), 1e-30)), 3)


def run(seed: int, episodes: int, every: int, lr: float, signal: str = "dq_du",
        learner: str = "default") -> list[dict]:  # fmt: skip
    cfg = VirtualEnvConfig(backend="native")
    own, critic = preset(learner)
    update = {"kind": signal, "lr": lr, "optimizer": own.update.optimizer}
    algo = AlgoConfig(episodes=0 + every, update=update, nstep=own.nstep, eval_every=10**9,
                      eval_min_gap=10**9)  # fmt: skip
    state = build(cfg, CPGConfig(), ActorConfig(seed=seed), critic, algo, seed)
    fd_env = VirtualBipedEnv(cfg, batch_size=(16,))
    probe_env = VirtualBipedEnv(cfg)  # the probe's own env and noise: training is untouched
    probe = exploration_policy(state.actor, FlexorNoise(algo.exploration.sigma, seed=10**6 + seed))
    loss_fn = CPGActorLoss(state.actor, state.critic)
    adv_fn = CPGAdvantageLoss(state.actor, probe.module.noise)
    rows = []
    while state.episode < episodes:
        algo.episodes = state.episode + every
        out = train(state, algo)
        m = out["history"][-1]
        # the actor's direction on the last episode, from the critic as it is now
        with torch.no_grad():
            td = probe_env.fast_rollout(probe, cfg.max_steps)
            last = td[-1]["next"]
            boot = None if bool(last["terminated"]) else probe(last.clone())
        nstep_advantage(state.critic, td, boot, algo.gamma, algo.nstep)
        with torch.no_grad():
            q = state.critic.q(td).double().reshape(-1)
            end = 0.0 if bool(last["terminated"]) else float(state.critic.q(boot[None]).double()[0])
        r = td["next", "reward"].double().reshape(-1)  # the return to the end, Q past it
        powers = algo.gamma ** torch.arange(len(r), dtype=torch.float64)
        g_meas = torch.stack([nstep_target(r, t, len(r), algo.gamma, powers, end)
                              for t in range(len(r))])  # fmt: skip
        g_actor = _ascent(state.actor, loss_fn(td))  # the critic's dQ/du direction
        g_adv = _ascent(state.actor, adv_fn(td))  # the likelihood-ratio direction
        g_true = true_gradient(fd_env, state.actor.gains.detach().double().numpy())
        rows.append({"seed": seed, "episode": state.episode, "cosine": _cosine(g_actor, g_true),
                     "cosine_advantage": _cosine(g_adv, g_true),
                     "q_r2": r2(q.numpy(), g_meas.numpy()),
                     "true_gradient_norm": round(float(np.linalg.norm(g_true)), 3),
                     "td_error": round(m["td_error"], 4), "units": m["units"],
                     "episode_length_s": m["episode_length_s"]})  # fmt: skip
        print(rows[-1], flush=True)
        rows[-1]["_q"], rows[-1]["_g"] = q.numpy(), g_meas.numpy()  # pooled per stretch in main
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--episodes", type=int, default=600)
    ap.add_argument("--every", type=int, default=25)
    ap.add_argument("--lr", type=float, default=None,
                    help="the actor's step (default: the learner's own preset's)")  # fmt: skip
    ap.add_argument(
        "--signal",
        choices=["dq_du", "advantage"],
        default="dq_du",
        help="the actor update that trains the learner (algo/update)",
    )
    ap.add_argument("--learner", choices=["default", "paper"], default="default")
    args = ap.parse_args()
    if args.lr is None:
        args.lr = preset(args.learner)[0].update.lr
    torch.set_num_threads(1)
    rows = [r for s in args.seeds
            for r in run(s, args.episodes, args.every, args.lr, args.signal, args.learner)]  # fmt: skip
    out = {"signal": args.signal, "learner": args.learner, "lr": args.lr}
    pooled = {}
    for row in rows:  # the critic's R^2 over every held-out step of a stretch of 100 episodes
        k = (row["episode"] - 1) // 100
        q, g = row.pop("_q"), row.pop("_g")
        pooled.setdefault(k, ([], []))[0].append(q)
        pooled[k][1].append(g)
    out["q_r2_pooled_per_100_episodes"] = {
        f"{100 * k}-{100 * (k + 1)}": r2(np.concatenate(v[0]), np.concatenate(v[1]))
        for k, v in sorted(pooled.items())}  # fmt: skip
    for key in ("cosine", "cosine_advantage"):
        stretches = {}
        for r in rows:
            stretches.setdefault((r["episode"] - 1) // 100, []).append(r[key])
        out[f"mean_{key}_per_100_episodes"] = {
            f"{100 * k}-{100 * (k + 1)}": round(float(np.mean(v)), 3)
            for k, v in sorted(stretches.items())
        }
    print(json.dumps({**out, "rows": rows}))


if __name__ == "__main__":
    main()
