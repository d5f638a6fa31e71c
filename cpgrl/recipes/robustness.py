"""The robustness battery on one controller: pushes, slopes, steps, loads, the drive u0.

    python experiments/robustness.py actor.preset=taga
    python experiments/robustness.py actor.gains='[1.5,1.0,1.5,1.5,-3.0,1.5,3.0,1.5]'
    python experiments/robustness.py from_run=outputs/train/<run> controller=result

Writes into the Hydra run folder: config.yaml, robustness.json (every trial, the
headline ranges, the controller) and robustness.png (a grid of survived / fell with the
distance walked; speed against u0 from rest and in a sweep up and down). The last stdout
line is the headline JSON. With ``from_run`` the controller's env and CPG are the run's.
"""

from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig

import cpgrl.config  # noqa: E402, F401  (registers the schemas with Hydra)
from cpgrl import runs  # noqa: E402
from cpgrl.cpg.feedback import FeedbackActor  # noqa: E402
from cpgrl.recipes.runfolder import (  # noqa: E402
    dumps,
    finish,
    guard,
    run_config,
    run_folder,
    run_recipe,
    save_config,
    write_atomic,
)
from cpgrl.robustness import headline, run_battery  # noqa: E402
from cpgrl.viz.robustness import battery_figure  # noqa: E402


@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="robustness")
def main(dcfg: DictConfig) -> None:
    run_recipe("robustness.py", run, dcfg)


def run(dcfg: DictConfig) -> None:
    t0 = time.perf_counter()
    cfg = run_config(dcfg)
    env, cpg, actor_cfg, source = cfg.env, cfg.cpg, cfg.actor, "config"
    if cfg.from_run:
        c = runs.load_controller(cfg.from_run, cfg.controller)
        env, cpg, actor_cfg, source = c.env, c.cpg, c.actor, c.source
    out = run_folder()
    guard(out, "robustness.py")  # never into a training run's folder, nor a running one
    save_config(out, dcfg)
    actor = FeedbackActor(actor_cfg)
    result = run_battery(env, cpg, actor, cfg.battery, cfg.criterion)
    gains = [float(g) for g in actor.gains.detach()]  # exact: a replay must be the same controller
    head = {"controller": source, "gains": gains, "u0": cpg.u0, **headline(result),
            "wall_s": round(time.perf_counter() - t0, 1), "run_dir": str(out)}  # fmt: skip
    write_atomic(out / "robustness.json", dumps({**head, "trials": result}, indent=2))
    battery_figure(result, out / "robustness.png", title=f"{source}: gains {gains}")
    finish(out, head, name="headline.json")


if __name__ == "__main__":
    main()
