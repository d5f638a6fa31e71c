"""Run a CPG controller on Taga's biped and measure its gait.

    python experiments/walk.py actor.preset=taga duration_s=20
    python experiments/walk.py actor.gains='[1.5,1.0,1.5,1.5,-3.0,1.5,3.0,1.5]' cpg.u0=6.0
    python experiments/walk.py from_run=outputs/train/<run> controller=result   # a replay

Writes into the Hydra run folder: ``config.yaml`` (resolved), ``metrics.json``,
``trajectory.npz``, ``gait.png`` (stick figures every 0.1 s), ``timeseries.png`` (angles,
contacts, hip height, CPG outputs) and ``walk.gif``. The last stdout line is the metrics
JSON (fell, time_survived_s, distance_m, mean_speed_mps, stride_period_s,
stride_length_m, duty_factor, hip_height_min/max_m, walks, ...).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from cpgrl import runs  # noqa: E402
from cpgrl.config import WalkRunConfig  # noqa: E402
from cpgrl.cpg.feedback import FeedbackActor  # noqa: E402
from cpgrl.evaluate import rollout_controller, trajectory_metrics  # noqa: E402
from cpgrl.recipes.runfolder import (  # noqa: E402
    RunError,
    dumps,
    run_config,
    run_folder,
    save_config,
    write_atomic,
)
from cpgrl.viz.gait import frame_interval, save_video, stick_figure, time_series  # noqa: E402

log = logging.getLogger("walk")


def run_walk(cfg: WalkRunConfig, out: Path) -> dict:
    """Roll out, measure and draw one controller; returns the metrics."""
    # --- build the actor
    actor = FeedbackActor(cfg.actor)
    # --- run it (frames only for the video's length: a second, short run)
    traj = rollout_controller(cfg.env, cfg.cpg, actor, cfg.duration_s, seed=cfg.seed)
    metrics = trajectory_metrics(traj, cfg.criterion)
    metrics["gains"] = [round(float(g), 6) for g in actor.gains.detach()]
    metrics["u0"] = cfg.cpg.u0
    metrics["control_interval_s"] = cfg.env.control_dt
    # --- save
    np.savez_compressed(out / "trajectory.npz", **traj)
    write_atomic(out / "metrics.json", dumps(metrics, indent=2))
    stick_figure(traj, out / "gait.png", title=f"gains {metrics['gains']}, u0 = {cfg.cpg.u0}")
    time_series(traj, out / "timeseries.png")
    if cfg.video.enabled:
        every = frame_interval(cfg.video.fps, cfg.env.control_dt)
        clip = rollout_controller(
            cfg.env, cfg.cpg, actor, min(cfg.video.seconds, cfg.duration_s),
            frame_every_s=every, frame_size=(cfg.video.width, cfg.video.height), seed=cfg.seed,
        )  # fmt: skip
        save_video(clip["frames"], out / f"walk.{cfg.video.format}", fps=1.0 / every)
    return metrics


@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="walk")
def main(dcfg: DictConfig) -> None:
    try:
        cfg: WalkRunConfig = run_config(dcfg)
        if cfg.from_run:  # the run's controller on the run's own system: its evaluation
            c = runs.load_controller(cfg.from_run, cfg.controller)
            cfg = dataclasses.replace(cfg, env=c.env, cpg=c.cpg, actor=c.actor,
                                      criterion=c.criterion, seed=c.seed)  # fmt: skip
            log.info("replaying %s", c.source)
    except (RunError, runs.RunFolderError) as err:
        raise SystemExit(f"walk.py: {err}") from None
    out = run_folder()
    save_config(out, dcfg)
    metrics = run_walk(cfg, out)
    log.info("run folder: %s", out)
    print(dumps(metrics))


if __name__ == "__main__":
    main()
