"""TorchRL's PPO on Taga's biped: the end-to-end baselines and CPG-PPO.

    python experiments/train_ppo.py                                   # PPO-torque, 5 ms, 5M frames
    python experiments/train_ppo.py env.reward.preset=locomotion      # gymnasium-walker reward
    python experiments/train_ppo.py ppo.env=virtual                   # an MLP over the CPG's u
    python experiments/train_ppo.py ppo.env=cpg ppo.episodes=3000     # CPG-PPO: the 8 gains
    python experiments/train_ppo.py resume=true hydra.run.dir=outputs/ppo/<run>

Run folder: config.yaml, invocations.jsonl, episodes.csv (one row per collector batch:
frames, episodes, mean episode length and return, the return per ended episode, PPO's
diagnostics: approximate KL, clip fraction, explained variance, value loss and sigma;
the walk test and the selection set where one ran, the simulated seconds spent on
training and on evaluation, wall seconds since the start, rollouts included),
ppo_curves.png (those per batch against frames), checkpoint.pt (every
ppo.checkpoint_every batches; resume continues exactly), policy.pt (the final and the
first walking policy, for replay: walk.py from_run=<run> controller=final|first_walk;
and the results the benchmark protocol recorded at its budget marks, which
experiments/benchmark.py reads), final/ and first_walk/ (walk.py's pictures and metrics
of each), summary.json (the evaluation protocol of cpgrl.evaluate on the final policy
and on the first walking one; the budget and the result at each budget mark, as every
method's). The run ends at the protocol's last budget mark, or at ppo.frames or
ppo.episodes if sooner. The last stdout line is the summary JSON.
"""

from __future__ import annotations

import logging

import hydra
import torch
from omegaconf import DictConfig

from cpgrl import checkpoint  # noqa: E402
from cpgrl.baselines.ppo import (  # noqa: E402
    METRICS,
    build,
    cpg_gains,
    evaluate_policy,
    frame_budget,
    method_name,
    run_ppo,
)
from cpgrl.config import PPORunConfig, WalkRunConfig  # noqa: E402
from cpgrl.evaluate import summary as eval_summary  # noqa: E402
from cpgrl.recipes.runfolder import (  # noqa: E402
    EpisodesFile,
    Progress,
    RunDone,
    dumps,
    fault_point,
    finish,
    make_logger,
    record_invocation,
    run_folder,
    run_recipe,
    save_config,
    set_threads,
    start_run,
    to_yaml,
)
from cpgrl.recipes.walk import run_walk_ppo  # noqa: E402
from cpgrl.viz.curves import ppo_curves  # noqa: E402

log = logging.getLogger("train_ppo")

RESUMABLE = ("ppo.frames", "ppo.episodes")
METHOD = "ppo"
@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="ppo")
def main(dcfg: DictConfig) -> None:
    run_recipe("train_ppo.py", run, dcfg)


def run(dcfg: DictConfig) -> None:
    out = run_folder()
    try:
        cfg, run_dcfg, saved, changed = start_run(out, dcfg, PPORunConfig, METHOD, RESUMABLE)
    except RunDone as done:  # resume=auto on a finished run: its summary, nothing more
        print(dumps(done.summary), flush=True)
        return
    set_threads(cfg.torch_threads)

    # --- build env, policy, value, optimiser (and restore the checkpoint's state)
    state = build(cfg.env, cfg.cpg, cfg.ppo, cfg.seed, cfg.actor, cfg.protocol)
    if saved is not None:
        state.load_state_dict(saved["state"])
        log.info("resumed %s at batch %d (%d frames)", out, state.batches, state.frames)
    cfg_yaml = save_config(out, run_dcfg) if (changed or not dcfg.resume) else to_yaml(run_dcfg)
    record_invocation(out, resume=bool(dcfg.resume), from_batch=state.batches, changed=changed)
    episodes = EpisodesFile(out / "episodes.csv", METRICS, state.history)
    logger = make_logger(cfg.logger, out, state.batches if dcfg.resume else None)

    # --- loop
    total = frame_budget(cfg.ppo, cfg.protocol, state.env.base_env.config.control_dt)
    bar = Progress(total=total, initial=state.frames, desc="frames")

    def progress(row):
        episodes.write(row)
        if logger is not None:
            for k, v in row.items():
                if isinstance(v, (int, float, bool)) and k != "batch" and v == v:
                    logger.log_scalar(k, float(v), step=row["frames"])
        bar.set_postfix_str(f"episodes={row['episodes']} T={row['mean_episode_length_s']:.2f}s "
                            f"R={row['mean_episode_return']:.2f}")  # fmt: skip
        bar.update(row["frames"] - bar.n)

    def save(s):
        checkpoint.save(out / "checkpoint.pt", METHOD, cfg_yaml, s.state_dict(),
                        before_replace=lambda: fault_point("checkpoint_write"))  # fmt: skip

    result = run_ppo(state, cfg.env, cfg.cpg, cfg.ppo, cfg.criterion, progress, save, cfg.protocol)
    bar.close()
    episodes.close()
    if state.history:
        ppo_curves(state.history, out / "ppo_curves.png")

    # --- evaluate and save: the final policy, and the first that walked
    fault_point("final_eval")
    torch.save({"format": "cpgrl-ppo-policy", "final": state.actor.state_dict(),
                "norm": state.norm.state_dict(), "first_walk": state.first_walk,
                "results": state.kept}, out / "policy.pt")  # fmt: skip
    final = eval_summary(
        evaluate_policy(state, cfg.env, cfg.cpg, cfg.ppo, cfg.evaluation, cfg.criterion)
    )
    first = None
    if state.first_walk is not None:
        first = eval_summary(evaluate_policy(state, cfg.env, cfg.cpg, cfg.ppo, cfg.evaluation,
                                             cfg.criterion, snapshot=state.first_walk))  # fmt: skip
    for which in ("final", "first_walk"):  # pictures (and video) read back from policy.pt
        if which == "first_walk" and state.first_walk is None:
            continue
        (out / which).mkdir(exist_ok=True)
        run_walk_ppo(
            out, which, WalkRunConfig(criterion=cfg.criterion, video=cfg.video), out / which
        )
    gains = cpg_gains(state.actor)
    summary = {
        "method": method_name(cfg.ppo.env),
        "reward": cfg.env.reward.preset,
        "walked": result["walked"],
        "episodes_to_walk": result["episodes_to_walk"],
        "frames_to_walk": result["frames_to_walk"],
        "wall_s_to_walk": result["wall_s_to_walk"],
        "episodes": result["episodes"],
        "frames": result["frames"],
        "control_interval_s": state.env.base_env.config.control_dt,
        "final_gains": gains,
        "final": final,
        "first_walk": first,
        "result": result["result"],
        "budget": result["budget"],
        "anytime": result["anytime"],
        "seed": cfg.seed,
        "wall_s": round(state.wall_s, 1),
        "run_dir": str(out),
    }
    finish(out, summary)


if __name__ == "__main__":
    main()
