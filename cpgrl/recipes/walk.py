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
from cpgrl.config import PPORunConfig, WalkRunConfig  # noqa: E402
from cpgrl.cpg.feedback import FeedbackActor  # noqa: E402
from cpgrl.evaluate import rollout_controller, trajectory_metrics  # noqa: E402
from cpgrl.recipes.runfolder import (  # noqa: E402
    dumps,
    guard,
    run_config,
    run_folder,
    run_recipe,
    save_config,
    write_atomic,
)
from cpgrl.viz.gait import frame_interval, save_video, stick_figure, time_series  # noqa: E402

log = logging.getLogger("walk")


def draw_walk(out: Path, rollout, cfg: WalkRunConfig, extra: dict, control_dt: float,
              title: str) -> dict:  # fmt: skip
    """Roll out (``rollout(duration_s, frame_every_s) -> trajectory``), measure, save and
    draw one controller of any kind; returns the metrics (also ``out/metrics.json``)."""
    traj = rollout(cfg.duration_s, None)
    metrics = {**trajectory_metrics(traj, cfg.criterion), **extra, "control_interval_s": control_dt}
    np.savez_compressed(out / "trajectory.npz", **traj)
    write_atomic(out / "metrics.json", dumps(metrics, indent=2))
    stick_figure(traj, out / "gait.png", title=title)
    time_series(traj, out / "timeseries.png")
    if cfg.video.enabled:  # frames only for the video's length: a second, short run
        every = frame_interval(cfg.video.fps, control_dt)
        clip = rollout(min(cfg.video.seconds, cfg.duration_s), every)
        save_video(clip["frames"], out / f"walk.{cfg.video.format}", fps=1.0 / every)
    return metrics


def run_walk(cfg: WalkRunConfig, out: Path) -> dict:
    """One CPG feedback controller (``cfg.actor``) on the virtual system."""
    actor = FeedbackActor(cfg.actor)
    size = (cfg.video.width, cfg.video.height)

    def rollout(duration_s, every):
        return rollout_controller(cfg.env, cfg.cpg, actor, duration_s, frame_every_s=every,
                                  frame_size=size, seed=cfg.seed)  # fmt: skip

    gains = [round(float(g), 6) for g in actor.gains.detach()]
    return draw_walk(out, rollout, cfg, {"gains": gains, "u0": cfg.cpg.u0}, cfg.env.control_dt,
                     title=f"gains {gains}, u0 = {cfg.cpg.u0}")  # fmt: skip


def run_walk_ppo(run, which: str, cfg: WalkRunConfig, out: Path) -> dict:
    """A PPO run's policy (``which``: ``"final"`` or ``"first_walk"``) on its own env."""
    from cpgrl.baselines.ppo import load_run_policy, policy_rollout

    p = load_run_policy(run, which)
    rollout = policy_rollout(p, (cfg.video.width, cfg.video.height))
    extra = {"method": p.method, "controller": which, "gains": p.gains}
    return draw_walk(out, rollout, cfg, extra, p.control_dt, title=f"{p.method} ({which} policy)")


@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="walk")
def main(dcfg: DictConfig) -> None:
    run_recipe("walk.py", run, dcfg)


def run(dcfg: DictConfig) -> None:
    cfg: WalkRunConfig = run_config(dcfg)
    method = runs.read_summary(cfg.from_run).get("method", "") if cfg.from_run else ""
    ppo = "ppo" in method  # ppo_torque, ppo_virtual, cpg_ppo: a policy network
    if cfg.from_run and not ppo:  # the run's controller on the run's own system
        c = runs.load_controller(cfg.from_run, cfg.controller)
        cfg = dataclasses.replace(cfg, env=c.env, cpg=c.cpg, actor=c.actor,
                                  criterion=c.criterion, seed=c.seed)  # fmt: skip
        log.info("replaying %s", c.source)
    elif ppo:
        saved = runs.run_config(cfg.from_run, PPORunConfig)
        cfg = dataclasses.replace(cfg, criterion=saved.criterion)
    out = run_folder()
    guard(out, "walk.py")  # never into a training run's folder, nor a running one
    save_config(out, dcfg)
    if ppo:
        which = "final" if cfg.controller == "result" else cfg.controller
        metrics = run_walk_ppo(cfg.from_run, which, cfg, out)
    else:
        metrics = run_walk(cfg, out)
    log.info("run folder: %s", out)
    print(dumps(metrics))


if __name__ == "__main__":
    main()
