"""A black-box search over the eight feedback gains (``search=cmaes|random|ars|pgpe|bo``,
:mod:`cpgrl.search`) under the benchmark protocol.

    python experiments/train_search.py search=ars seed=3
    python experiments/train_search.py search=cmaes search.restarts=ipop search.sigma0=2
    python experiments/train_search.py -m search=random,ars,pgpe seed=0,1,2
    python experiments/train_search.py resume=true hydra.run.dir=outputs/search/<run>

Run folder: config.yaml, invocations.jsonl, episodes.csv (one row per candidate
episode; the walk test's columns on a generation's last row; appended at each
checkpoint), checkpoint.pt (every ``loop.checkpoint_every`` generations: the method
with its library state and generators, numpy's generator, the ledger, the result so
far; ``resume=true`` continues exactly), summary.json (the budget and the result at each
budget mark, as every method's), and result/, first_walk/, final/ (walk.py's pictures
of the tracked result, the first walking center and the final center). Only
``loop.episodes`` and ``loop.stop_when_settled`` may change on a resume.
"""

from __future__ import annotations

import logging
import time

import hydra
from omegaconf import DictConfig

from cpgrl import checkpoint
from cpgrl.config import SearchRunConfig, WalkRunConfig
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
from cpgrl.evaluate import evaluate_controller
from cpgrl.evaluate import summary as eval_summary
from cpgrl.recipes.runfolder import (
    EpisodesFile,
    Progress,
    RunDone,
    RunError,
    dumps,
    fault_point,
    finish,
    record_invocation,
    run_folder,
    run_recipe,
    save_config,
    set_threads,
    start_run,
    to_yaml,
)
from cpgrl.recipes.walk import run_walk
from cpgrl.search import METRICS, build_search, run_search

log = logging.getLogger("train_search")

RESUMABLE = ("loop.episodes", "loop.stop_when_settled")
METHOD = "search"


def method_name(cfg: SearchRunConfig) -> str:
    """The method a run reports (``summary.json``): ``search_<kind>``."""
    return f"search_{cfg.search.kind}"


@hydra.main(version_base="1.3", config_path="pkg://cpgrl.conf", config_name="search")
def main(dcfg: DictConfig) -> None:
    run_recipe("train_search.py", run, dcfg)


def run(dcfg: DictConfig) -> None:
    t_start = time.perf_counter()
    out = run_folder()
    ckpt = out / "checkpoint.pt"
    try:
        cfg, run_dcfg, saved, changed = start_run(out, dcfg, SearchRunConfig, METHOD, RESUMABLE)
    except RunDone as done:
        print(dumps(done.summary), flush=True)
        return
    set_threads(cfg.torch_threads)

    # --- build the search (and restore the checkpoint's state)
    state = build_search(cfg.search, cfg.actor, cfg.loop, cfg.seed, cfg.protocol)
    if saved is not None:
        state.load_state_dict(saved["state"])
        log.info("resumed %s at episode %d", out, state.episodes)
    if state.episodes > cfg.loop.episodes:
        raise RunError(f"loop.episodes={cfg.loop.episodes} is below the {state.episodes} "
                       "episodes this run has done already")  # fmt: skip
    cfg_yaml = save_config(out, run_dcfg) if (changed or not dcfg.resume) else to_yaml(run_dcfg)
    record_invocation(out, resume=bool(dcfg.resume), from_episode=state.episodes,
                      changed=changed)  # fmt: skip

    # the rows up to the checkpoint are final (their walk-test columns filled): they are
    # appended there, the file rewritten from the checkpoint's history at a resume
    episodes = EpisodesFile(out / "episodes.csv", METRICS, state.history)
    written = [len(state.history)]

    def save(s) -> None:
        for row in s.history[written[0]:]:
            episodes.write(row)
        written[0] = len(s.history)
        checkpoint.save(ckpt, METHOD, cfg_yaml, s.state_dict(),
                        before_replace=lambda: fault_point("checkpoint_write"))  # fmt: skip
        fault_point("generation")

    # --- loop
    bar = Progress(total=cfg.loop.episodes, initial=state.episodes, desc="episodes")

    def progress(row):
        bar.set_postfix_str(f"R={row['return']:.2f} d={row['distance_m']:.2f}m")
        bar.update(1)

    result = run_search(state, cfg.env, cfg.cpg, cfg.loop, cfg.seed, cfg.criterion, cfg.protocol,
                        progress, save)  # fmt: skip
    bar.close()
    episodes.close()

    # --- evaluate and save: the result, the first walking center and the final one
    head = {"method": method_name(cfg), "search": cfg.search.kind,
            "control_interval_s": cfg.env.control_dt, "walked": result["walked"],
            "episodes_to_walk": result["episodes_to_walk"], "episodes": result["episodes"],
            "stopped_early": result["stopped_early"]}  # fmt: skip
    record_result(out, cfg, result, head, ("result", "first_walk", "final"), t_start)


def record_result(out, cfg, result: dict, head: dict, order: tuple[str, ...],
                  t_start: float) -> None:  # fmt: skip
    """A search's end (this recipe's and train_cmaes.py's): walk.py's pictures and the
    evaluation summary of its three controllers (``result``, ``first_walk``, ``final``;
    in ``order``), then summary.json: the method's own ``head`` keys, the gains, the
    evaluations, the budget and its marks."""
    res = result["result"]
    controllers = {"result": None if res is None else res["gains"],
                   "first_walk": result["first_walk_gains"], "final": result["final_gains"]}  # fmt: skip
    evaluations = {}
    for name in order:
        gains = controllers[name]
        if gains is None:
            evaluations[name] = None
            continue
        actor = ActorConfig(gains=gains)
        (out / name).mkdir(exist_ok=True)
        run_walk(WalkRunConfig(env=cfg.env, cpg=cfg.cpg, actor=actor, criterion=cfg.criterion,
                               video=cfg.video, seed=cfg.seed), out / name)  # fmt: skip
        # the gait's description (cpgrl.evaluate), not the benchmark's report set
        evaluations[name] = eval_summary(evaluate_controller(
            cfg.env, cfg.cpg, FeedbackActor(actor), cfg.evaluation, cfg.criterion))  # fmt: skip
    summary = {**head, "final_gains": result["final_gains"],
               "result_gains": None if res is None else res["gains"],
               "result_episode": None if res is None else res["episode"],
               "result_selection": None if res is None else res["selection"],
               "first_walk_gains": result["first_walk_gains"], "settled": result["settled"],
               **evaluations, "budget": result["budget"], "anytime": result["anytime"],
               "seed": cfg.seed, "wall_s": round(time.perf_counter() - t_start, 1),
               "run_dir": str(out)}  # fmt: skip
    finish(out, summary)


if __name__ == "__main__":
    main()
