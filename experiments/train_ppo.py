"""PPO from TorchRL on Taga's biped, the end-to-end baseline.

    python experiments/train_ppo.py ppo.env=torque seed=0
    python experiments/train_ppo.py -m ppo.env=torque,virtual seed=0,1,2

Writes config.yaml, episodes.csv (one row per collector batch: episodes so far, mean
episode length, walk tests), checkpoint.pt (actor, value, optimiser, observation
normalisation; written at the end: there is no resume yet), summary.json; the last
stdout line is the summary.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))

from runfolder import (  # noqa: E402
    Progress,
    RunError,
    check_fresh,
    finish,
    run_config,
    run_folder,
    save_config,
)

from cpgrl.baselines.ppo import run_ppo  # noqa: E402
from cpgrl.config import PPORunConfig  # noqa: E402

COLUMNS = ["batch", "episodes", "frames", "mean_episode_length_s", "reward_per_step", "eval_walks",
           "eval_distance_m", "eval_time_s", "wall_s"]  # fmt: skip


@hydra.main(version_base="1.3", config_path="../conf", config_name="ppo")
def main(dcfg: DictConfig) -> None:
    try:
        run(dcfg)
    except RunError as err:
        raise SystemExit(f"train_ppo.py: {err}") from None


def run(dcfg: DictConfig) -> None:
    t0 = time.perf_counter()
    cfg: PPORunConfig = run_config(dcfg)
    torch.set_num_threads(cfg.torch_threads)
    out = run_folder()
    check_fresh(out)
    save_config(out, dcfg)
    bar = Progress(total=cfg.ppo.episodes, desc="episodes")
    f = open(out / "episodes.csv", "w", newline="")
    writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()

    def progress(row):
        writer.writerow(row)
        f.flush()
        bar.set_postfix_str(f"T={row['mean_episode_length_s']:.2f}s r={row['reward_per_step']:.3f}")
        bar.update(row["episodes"] - bar.n)

    result = run_ppo(cfg.env, cfg.cpg, cfg.ppo, cfg.seed, cfg.criterion, progress)
    bar.close()
    f.close()
    torch.save(result["state"], out / "checkpoint.pt")
    summary = {"method": f"ppo_{cfg.ppo.env}", "walked": result["walked"],
               "episodes_to_walk": result["episodes_to_walk"], "episodes": result["episodes"],
               "seed": cfg.seed, "wall_s": round(time.perf_counter() - t0, 1), "run_dir": str(out)}  # fmt: skip
    finish(out, summary)


if __name__ == "__main__":
    main()
