"""CMA-ES over the eight feedback gains, the derivative-free baseline.

    python experiments/train_cmaes.py seed=3 cmaes.episodes=1000
    python experiments/train_cmaes.py -m seed=0,1,2,3,4

Writes config.yaml, episodes.csv (one row per candidate episode), checkpoint.pt (the
CMA-ES state at the end: there is no resume), summary.json (with the budget spent and the
result at each budget mark, cpgrl.protocol), and result/, first_walk/, final/ (walk.py's
pictures of the tracked result, the first walking mean and the final mean); the last
stdout line is the summary.
"""

from __future__ import annotations

import csv
import time

import hydra
from omegaconf import DictConfig

from cpgrl import checkpoint  # noqa: E402
from cpgrl.baselines.cmaes import METRICS, run_cmaes  # noqa: E402
from cpgrl.config import CMAESRunConfig  # noqa: E402
from cpgrl.recipes.runfolder import (  # noqa: E402
    Progress,
    check_fresh,
    run_config,
    run_folder,
    run_recipe,
    save_config,
    set_threads,
    to_yaml,
)
from cpgrl.recipes.train_search import record_result  # noqa: E402


@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="cmaes")
def main(dcfg: DictConfig) -> None:
    run_recipe("train_cmaes.py", run, dcfg)


def run(dcfg: DictConfig) -> None:
    t0 = time.perf_counter()
    cfg: CMAESRunConfig = run_config(dcfg)  # the whole config first: a refusal writes nothing
    out = run_folder()
    check_fresh(out, resumable=False, recipe="train_cmaes.py")
    set_threads(cfg.torch_threads)
    save_config(out, dcfg)
    bar = Progress(total=cfg.cmaes.episodes, desc="episodes")

    def progress(row):
        bar.set_postfix_str(f"R={row['return']:.2f} d={row['distance_m']:.2f}m")
        bar.update(1)

    result = run_cmaes(cfg.env, cfg.cpg, cfg.actor, cfg.cmaes, cfg.seed, cfg.criterion, progress,
                       cfg.protocol)  # fmt: skip
    bar.close()
    # written once at the end: a generation's walk-test columns are filled after its rows
    with open(out / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=METRICS)
        writer.writeheader()
        writer.writerows(result["history"])
    # the CMA-ES object itself, in the project's checkpoint format (cpgrl.checkpoint.load)
    checkpoint.save(out / "checkpoint.pt", "cmaes", to_yaml(dcfg), result["state"])
    head = {"method": "cmaes", "control_interval_s": cfg.env.control_dt,
            "walked": result["walked"], "episodes_to_walk": result["episodes_to_walk"],
            "episodes": result["episodes"]}  # fmt: skip
    record_result(out, cfg, result, head, ("final", "result", "first_walk"), t0)


if __name__ == "__main__":
    main()
