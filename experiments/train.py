"""Train the CPG-actor-critic on Taga's biped (Sato, Nakamura & Ishii 2002).

    python experiments/train.py                       # the paper's experiment, seed 0
    python experiments/train.py seed=3 algo.episodes=500
    python experiments/train.py -m seed=0,1,2,3,4     # a Hydra multirun over seeds
    python experiments/train.py resume=true hydra.run.dir=outputs/train/<run>

Run folder (Hydra's): config.yaml (resolved), episodes.csv (one row per episode),
logs/ (torchrl CSVLogger scalars), checkpoint.pt (every algo.checkpoint_every
episodes: actor, critic with its EM statistics, optimiser, RNG states, episode counter,
history), learning_curves.png, learned/ (walk.py's pictures and video of the final
gains), first_walk/ (the same for the gains of the first passed walk test, if any),
summary.json. The last stdout line is the summary JSON.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import os
import sys
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

from runfolder import finish, run_folder, save_config  # noqa: E402
from walk import run_walk  # noqa: E402

from cpgrl.algos.cpg_actor_critic import build, train  # noqa: E402
from cpgrl.config import TrainRunConfig, WalkRunConfig, to_dataclass  # noqa: E402
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor  # noqa: E402
from cpgrl.evaluate import evaluate_walk, rollout_controller, trajectory_metrics  # noqa: E402
from cpgrl.viz.curves import learning_curves, read_episodes  # noqa: E402

log = logging.getLogger("train")

COLUMNS = ["episode", "return", "distance_m", "episode_length_s", "fell", "td_error", "units",
           "produced", "deleted", "q_mean", "dq_du_norm", "noise_sigma",
           *[f"a{i}" for i in range(1, 9)],
           "eval_walks", "eval_distance_m", "eval_speed_mps", "eval_time_s", "wall_s"]  # fmt: skip


def write_episodes(path: Path, rows: list[dict]) -> None:
    """Rewrite episodes.csv from the history (used at start and on resume)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def truncate_scalar_logs(folder: Path, next_step: int) -> None:
    """Drop rows at or after ``next_step`` from torchrl's CSV scalars (an interrupted
    run may have logged episodes past its last checkpoint)."""
    for f in folder.rglob("*.csv"):
        keep = [
            line
            for line in f.read_text().splitlines()
            if line and int(float(line.split(",")[0])) < next_step
        ]
        f.write_text("".join(x + "\n" for x in keep))


def save_checkpoint(path: Path, state, cfg_yaml: str) -> None:
    """Atomic write: a killed run leaves the previous checkpoint intact."""
    tmp = path.with_suffix(".tmp")
    torch.save({"state": state.state_dict(), "config": cfg_yaml}, tmp)
    os.replace(tmp, path)


def final_evaluation(cfg: TrainRunConfig, actor: FeedbackActor) -> dict:
    """The learned gait: speed over a long run and survival of hip pushes."""
    env = dataclasses.replace(cfg.env, init_noise=0.0)
    long = trajectory_metrics(
        rollout_controller(env, cfg.cpg, actor, cfg.final_eval.duration_s), cfg.criterion
    )
    pushes = {}
    for impulse in cfg.final_eval.push_impulses_ns:
        pushed = dataclasses.replace(
            env, push_time_s=cfg.final_eval.push_time_s, push_impulse_ns=impulse
        )
        m = evaluate_walk(pushed, cfg.cpg, actor, cfg.criterion)
        pushes[f"{impulse:+g}Ns"] = {"survived": not m["fell"], "time_s": m["time_survived_s"]}
    return {
        f"speed_{cfg.final_eval.duration_s:g}s_mps": long["mean_speed_mps"],
        f"fell_{cfg.final_eval.duration_s:g}s": long["fell"],
        "stride_period_s": long["stride_period_s"],
        "pushes": pushes,
    }


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(dcfg: DictConfig) -> None:
    t_start = time.perf_counter()
    cfg: TrainRunConfig = to_dataclass(dcfg)  # validates every value before any work
    torch.set_num_threads(cfg.torch_threads)
    out = run_folder()
    ckpt = out / "checkpoint.pt"

    # --- build env, actor, critic, optimiser
    state = build(cfg.env, cfg.cpg, cfg.actor, cfg.critic, cfg.algo, cfg.seed)
    if cfg.resume:
        if not ckpt.is_file():
            raise FileNotFoundError(f"resume=true but there is no checkpoint at {ckpt}")
        saved = torch.load(ckpt, weights_only=False)
        state.load_state_dict(saved["state"])
        log.info("resumed %s at episode %d", out, state.episode)
    cfg_yaml = save_config(out, dcfg)  # after the resume check: a failed resume writes nothing
    write_episodes(out / "episodes.csv", state.history)
    logger = None
    if cfg.logger.backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        if cfg.resume:
            truncate_scalar_logs(out / "logs", state.episode)
        logger = CSVLogger(exp_name="logs", log_dir=str(out))

    # --- loop
    bar = tqdm(total=cfg.algo.episodes, initial=state.episode, desc="episodes", dynamic_ncols=True)
    episodes_file = open(out / "episodes.csv", "a", newline="")
    writer = csv.DictWriter(episodes_file, fieldnames=COLUMNS, extrasaction="ignore")

    def progress(m: dict) -> None:
        writer.writerow(m)
        episodes_file.flush()
        gains = " ".join(f"{m[f'a{i}']:+.2f}" for i in range(1, 9))
        bar.set_postfix_str(
            f"R={m['return']:.2f} d={m['distance_m']:.2f}m T={m['episode_length_s']:.2f}s a=[{gains}]"
        )
        bar.update(1)

    result = train(state, cfg.algo, cfg.cpg, cfg.criterion, logger=logger, progress=progress,
                   checkpoint=lambda s: save_checkpoint(ckpt, s, cfg_yaml))  # fmt: skip
    bar.close()
    episodes_file.close()

    # --- evaluate and save
    learning_curves(
        read_episodes(out / "episodes.csv"), out / "learning_curves.png", result["episodes_to_walk"]
    )
    learned = out / "learned"
    learned.mkdir(exist_ok=True)
    walk_cfg = WalkRunConfig(env=cfg.env, cpg=cfg.cpg, actor=ActorConfig(gains=result["final_gains"]),
                             criterion=cfg.criterion, video=cfg.video, seed=cfg.seed)  # fmt: skip
    walk = run_walk(walk_cfg, learned)
    first = None
    if result["first_walk_gains"] is not None:  # the learning is not monotone: draw both
        (out / "first_walk").mkdir(exist_ok=True)
        first_cfg = dataclasses.replace(
            walk_cfg, actor=ActorConfig(gains=result["first_walk_gains"])
        )
        first = run_walk(first_cfg, out / "first_walk")
    summary = {
        "method": "cpg_actor_critic",
        "walked": result["walked"],
        "episodes_to_walk": result["episodes_to_walk"],
        "episodes": result["episodes"],
        "final_gains": [round(g, 5) for g in result["final_gains"]],
        "first_walk_gains": None
        if result["first_walk_gains"] is None
        else [round(g, 5) for g in result["first_walk_gains"]],
        "final_walks": walk["walks"],
        "first_walk_speed_mps": None if first is None else first["mean_speed_mps"],
        "eval_distance_m": walk["distance_m"],
        "eval_speed_mps": walk["mean_speed_mps"],
        **final_evaluation(cfg, state.actor),
        "seed": cfg.seed,
        "wall_s": round(time.perf_counter() - t_start, 1),
        "run_dir": str(out),
    }
    finish(out, summary)


if __name__ == "__main__":
    main()
