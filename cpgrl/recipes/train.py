"""Train the CPG-actor-critic on Taga's biped (Sato, Nakamura & Ishii 2002).

    python experiments/train.py                       # the paper's experiment, seed 0
    python experiments/train.py seed=3 algo.episodes=500
    python experiments/train.py -m seed=0,1,2,3,4     # a Hydra multirun over seeds
    python experiments/train.py resume=true hydra.run.dir=outputs/train/<run>

Run folder (Hydra's): config.yaml (resolved), invocations.jsonl (each start and resume,
with any changed key), episodes.csv (one row per episode), logs/ or wandb/ (with
logger=csv, tensorboard, wandb or mlflow: the same scalars through torchrl's logger, and
the result's gait video where the backend takes one), checkpoint.pt (every algo.checkpoint_every episodes: actor, critic with its EM
statistics, optimiser, RNG states, episode counter, history, the result so far; the one
before it is kept as checkpoint.prev.pt), learning_curves.png, and a folder of walk.py's
pictures and video for each controller: result/ (the run's result: the best controller
by the walk test and the pushes, see cpgrl.algos.cpg_ac.result),
first_walk/ (the first that passed the walk test) and final/ (the last); summary.json
(the evaluation protocol's numbers for each). The last stdout line is the summary JSON.
By default (TrainRunConfig's defaults) the run spends the benchmark protocol's whole budget
(15,000 simulated seconds, its last mark ends the run; algo.episodes caps it); with
algo.stop_when_settled=true it ends once its result has settled (held for
algo.settle_after walk tests).

A fresh run refuses a folder that holds a run already. ``resume=true`` continues the
run exactly as if it had not been interrupted, with the run's own saved config: only
``algo.episodes`` (to extend or shorten the budget) and ``algo.stop_when_settled`` (to go
on past a settled result) may be changed on the command line.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig

from cpgrl import checkpoint  # noqa: E402
from cpgrl.algos.cpg_ac import build, metric_names, train  # noqa: E402
from cpgrl.config import TrainRunConfig, WalkRunConfig  # noqa: E402
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor  # noqa: E402
from cpgrl.cpg.network import free_oscillation  # noqa: E402
from cpgrl.evaluate import evaluate_controller  # noqa: E402
from cpgrl.evaluate import summary as eval_summary  # noqa: E402
from cpgrl.recipes.runfolder import (  # noqa: E402
    EpisodesFile,
    Progress,
    RunDone,
    RunError,
    dumps,
    fault_point,
    finish,
    log_gait_video,
    make_logger,
    record_invocation,
    run_folder,
    run_recipe,
    save_config,
    set_threads,
    start_run,
    to_yaml,
)
from cpgrl.recipes.walk import run_walk  # noqa: E402
from cpgrl.viz.curves import learning_curves, read_episodes  # noqa: E402

log = logging.getLogger("train")

# keys that may differ from the run's own config on resume (the budget)
RESUMABLE = ("algo.episodes", "algo.stop_when_settled")
METHOD = "cpg_actor_critic"

def save_checkpoint(path: Path, state, cfg_yaml: str) -> None:
    """Atomic write: a killed run leaves the previous checkpoint intact."""
    checkpoint.save(path, METHOD, cfg_yaml, state.state_dict(),
                    before_replace=lambda: fault_point("checkpoint_write"))  # fmt: skip


@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="train")
def main(dcfg: DictConfig) -> None:
    run_recipe("train.py", run, dcfg)


def run(dcfg: DictConfig) -> None:
    t_start = time.perf_counter()
    out = run_folder()
    ckpt = out / "checkpoint.pt"
    try:
        cfg, run_dcfg, saved, changed = start_run(out, dcfg, TrainRunConfig, METHOD, RESUMABLE)
    except RunDone as done:  # resume=auto on a finished run: its summary, nothing more
        print(dumps(done.summary), flush=True)
        return
    set_threads(cfg.torch_threads)

    # --- build env, actor, critic, optimiser (and restore the checkpoint's state)
    state = build(cfg.env, cfg.cpg, cfg.actor, cfg.critic, cfg.algo, cfg.seed, cfg.protocol)
    if saved is not None:
        state.load_state_dict(saved["state"])
        log.info("resumed %s at episode %d", out, state.episode)
    if state.episode > cfg.algo.episodes:
        raise RunError(f"algo.episodes={cfg.algo.episodes} is below the {state.episode} "
                       "episodes this run has done already")  # fmt: skip
    # written only after every check: a refused start changes nothing in the folder
    cfg_yaml = save_config(out, run_dcfg) if (changed or not dcfg.resume) else to_yaml(run_dcfg)
    record_invocation(out, resume=bool(dcfg.resume), from_episode=state.episode,
                      changed=changed)  # fmt: skip
    episodes = EpisodesFile(out / "episodes.csv", metric_names(cfg.algo, state.critic),
                            state.history)  # fmt: skip
    logger = make_logger(cfg.logger, out, state.episode if dcfg.resume else None)

    # --- loop
    bar = Progress(total=cfg.algo.episodes, initial=state.episode, desc="episodes")

    def progress(m: dict) -> None:
        episodes.write(m)
        gains = " ".join(f"{m[f'a{i}']:+.2f}" for i in range(1, 9))
        bar.set_postfix_str(
            f"R={m['return']:.2f} d={m['distance_m']:.2f}m T={m['episode_length_s']:.2f}s a=[{gains}]"
        )
        bar.update(1)

    result = train(state, cfg.algo, cfg.criterion, cfg.protocol, logger=logger,
                   progress=progress, checkpoint=lambda s: save_checkpoint(ckpt, s, cfg_yaml))  # fmt: skip
    bar.close()
    episodes.close()

    # --- evaluate and save: the result, the first passing and the final controller
    fault_point("final_eval")
    learning_curves(
        read_episodes(out / "episodes.csv"), out / "learning_curves.png", result["episodes_to_walk"]
    )
    res = result["result"]
    controllers = {
        "result": None if res is None else (res["gains"], res["w_act"]),
        "first_walk": None if result["first_walk_gains"] is None
        else (result["first_walk_gains"], result["first_walk_w_act"]),
        "final": (result["final_gains"], result["final_w_act"]),
    }  # fmt: skip
    evaluations = {}
    for name, ctrl in controllers.items():
        if ctrl is None:
            evaluations[name] = None
            continue
        gains, w_act = ctrl
        actor = ActorConfig(gains=gains, w_act=w_act)
        # the gait's description (cpgrl.evaluate), not the benchmark's report set
        evaluations[name] = eval_summary(evaluate_controller(
            cfg.env, cfg.cpg, FeedbackActor(actor), cfg.evaluation, cfg.criterion))  # fmt: skip
        if w_act is not None:  # a learned W_act must leave the CPG an oscillator
            evaluations[name]["cpg_free_oscillation"] = free_oscillation(cfg.cpg, w_act)
        (out / name).mkdir(exist_ok=True)
        run_walk(WalkRunConfig(env=cfg.env, cpg=cfg.cpg, actor=actor, criterion=cfg.criterion,
                               video=cfg.video, seed=cfg.seed), out / name)  # fmt: skip
    if logger is not None:
        log_gait_video(logger, cfg.logger, out / "result" / f"walk.{cfg.video.format}",
                       result["episodes"])  # fmt: skip
    last = [m for m in result["history"] if m.get("eval_walks") is not None
            and m["episode"] >= result["episodes"] - 500]  # fmt: skip
    summary = {
        "method": cfg.algo.method,  # cpg_actor_critic or cpg_nac
        "variant": cfg.algo.variant,  # <update>/<exploration>
        "control_interval_s": cfg.env.control_dt,
        "walked": result["walked"],
        "episodes_to_walk": result["episodes_to_walk"],
        "episodes": result["episodes"],
        "stopped_early": result["stopped_early"],
        "settled": result["settled"],
        # full precision: a replay of any of them is exact
        "result_gains": None if res is None else res["gains"],
        "result_w_act": None if res is None else res["w_act"],
        "result_episode": None if res is None else res["episode"],
        # the result tracker's selection-set numbers (cpgrl.protocol), when it ran them
        "result_selection": None if res is None else res["evaluation"],
        "first_walk_gains": result["first_walk_gains"],
        "first_walk_w_act": result["first_walk_w_act"],
        "final_gains": result["final_gains"],
        "final_w_act": result["final_w_act"],
        # the evaluation protocol (cpgrl.evaluate) on each controller
        **evaluations,
        "walk_tests_last_500": {
            "passed": sum(bool(m["eval_walks"]) for m in last),
            "of": len(last),
        },  # fmt: skip
        # every simulated second the run spent, and its result at each budget mark
        "budget": result["budget"],
        "anytime": result["anytime"],
        "seed": cfg.seed,
        "wall_s": round(time.perf_counter() - t_start, 1),
        "run_dir": str(out),
    }
    finish(out, summary)


if __name__ == "__main__":
    main()
