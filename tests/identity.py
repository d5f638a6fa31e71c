"""The learner's identity cases: every preset of ``conf/algo`` (and the flags they leave
at their defaults) on a fixed seed and a small budget, through the real ``train.py``
recipe (Hydra composes each case; the run folder is the recipe's own).

    python tests/identity.py OUT            # run every case into OUT/<case>/
    python tests/identity.py OUT --golden   # ... and copy them over tests/data/identity/

``tests/test_identity.py`` runs them and compares each case's ``episodes.csv`` (every
column the golden file has, cell for cell; ``wall_s`` aside) and ``summary.json`` (its
gains and evaluations; wall time and folder aside) with the golden files: a refactor of
the learner must reproduce them to the bit. The learner as parts (issue 31) reproduced
the files of the code before it; the benchmark protocol (issue 33: the walk test, the
selection set, the budget ledger) moved the numbers on purpose and rewrote them
(``--golden``) in its own commit. ``tests/data/legacy/`` keeps the config.yaml files of
the code before the parts (and one whole run folder): old run folders must still read.

All cases run in one process (one interpreter start instead of one per case); each case
seeds everything it uses (``build`` seeds torch, the env its numpy generator), so the
order of the cases does not matter.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "identity"

# short episodes, a cheap walk test (3 s, judged on its last 2 s, without the stance and
# alternation tests such a window cannot judge), a selection set of 3 trials with pushes
# from 0.5 s, budget marks of a few episodes' worth, walk tests every 2 episodes
BASE = ["env.backend=native", "algo.stop_when_settled=true", "env.episode_s=1.5", "video.enabled=false", "logger=none",
        "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]", "criterion.duration_s=3",
        "criterion.window_s=2", "criterion.min_touchdowns=2", "criterion.min_stance=0",
        "criterion.max_stance=1", "criterion.min_alternation=0", "protocol.push_after_s=0.5",
        "protocol.push_impulses_ns=[20]", "protocol.selection.starts=1",
        "protocol.selection.phases=1", "protocol.budgets_episodes=[2,6,1000]",
        "protocol.budget_episode_s=1.5", "algo.eval_every=2", "algo.checkpoint_every=4"]  # fmt: skip

CASES = {
    # every preset of conf/algo, as a user selects it
    "cpg_actor_critic": ["algo=cpg_actor_critic", "algo.episodes=8"],
    "advantage": ["algo=advantage", "algo.episodes=8"],
    "advantage_gains": ["algo=advantage_gains", "algo.episodes=8"],
    "advantage_pair": ["algo=advantage_pair", "algo.episodes=8"],
    "batched8": ["algo=batched8", "algo.episodes=16"],
    "cpg_nac": ["algo=cpg_nac", "algo.episodes=8"],
    "paper": ["algo=paper", "algo.episodes=8"],  # golden written when the preset was added
    "nac_compatible": ["algo/update=compatible",
                       "algo.episodes_per_update=10", "algo.episodes=20"],  # fmt: skip
    # a walking start: the walk test passes, the result tracker ranks by the selection set, the
    # step, noise and episode length change after the first walk, the result settles
    "walking": ["actor=taga", "algo.episodes=12", "algo.step_after_walk=0.5",
                "algo.exploration.after_walk=0.5", "algo.episode_s_after_walk=2.0",
                "algo.settle_after=2", "algo.result_every=2", "algo.exploration.decay=0.9"],  # fmt: skip
    "walking_advantage": ["actor=taga", "algo=advantage", "algo.episodes=8",
                       "algo.settle_after=2", "algo.stop_when_settled=false"],  # fmt: skip
    # the flags the presets leave at their defaults
    "dq_du_options": ["algo.episodes=8", "algo.exploration.corr=0.5", "algo.update.optimizer=sgd",
                      "algo.update.lr=0.01", "algo.update.normalize=sum", "algo.update.at=policy",
                      "algo.critic_warmup=2", "algo.episodes_per_update=2",
                      "actor.learn_w_act=true", "algo.update.w_act_lr_scale=0.5",
                      "critic=ngnet_full"],  # fmt: skip
    "nac_w_act": ["algo=cpg_nac", "algo.episodes=6", "actor.learn_w_act=true",
                  "actor.w_act_entries=all", "algo.update.fisher_damping=0.01"],  # fmt: skip
    "advantage_mirrored_action": ["algo=advantage", "algo.episodes=8", "algo.rollout_batch=2",
                                  "algo.episodes_per_update=2", "algo.exploration.antithetic=true",
                                  "algo.update.normalize=sum"],  # fmt: skip
    "stop_on_walk": ["actor=taga", "algo.episodes=8", "algo.stop_on_walk=true"],
}


def run_case(name: str, out: Path) -> None:
    """One case through ``cpgrl.recipes.train.run``, composed as ``train.py`` composes it."""
    run_train([*BASE, *CASES[name]], out)


def run_train(overrides: list[str], out: Path) -> None:
    """``train.py`` with ``overrides`` into the (existing, empty) folder ``out``, in this
    process: Hydra composes the config as its command line would."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from cpgrl.recipes import train

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="cpgrl.conf", version_base="1.3"):
        cfg = compose("train", overrides=[*overrides, f"hydra.run.dir={out}"],
                      return_hydra_config=True)  # fmt: skip
        with open_dict(cfg):  # what Hydra's run sets up before a job: its output folder
            cfg.hydra.runtime.output_dir = str(out)
        HydraConfig.instance().set_config(cfg)
        with open_dict(cfg):
            del cfg["hydra"]
        train.run(cfg)


def main(argv: list[str]) -> None:
    out = Path(argv[0])
    names = [a for a in argv[1:] if not a.startswith("--")] or list(CASES)
    for name in names:
        if (out / name).exists():
            shutil.rmtree(out / name)
        (out / name).mkdir(parents=True)
        run_case(name, out / name)
    if "--golden" in argv:
        for name in names:
            dest = GOLDEN / name
            dest.mkdir(parents=True, exist_ok=True)
            shutil.copy(out / name / "episodes.csv", dest / "episodes.csv")
            summary = json.loads((out / name / "summary.json").read_text())
            for key in ("wall_s", "run_dir"):
                summary.pop(key, None)
            (dest / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
