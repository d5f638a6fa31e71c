"""experiments/summarize.py on synthetic run folders with known answers."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def ev(walks, fwd, back, speed=1.0):
    return {"walks": walks, "speed_mps": speed, "largest_push_forward_ns": fwd,
            "largest_push_backward_ns": back}  # fmt: skip


def fake_run(folder: Path, walk_at: int | None, n: int = 6, seed: int = 0, **summary) -> None:
    folder.mkdir(parents=True)
    with open(folder / "episodes.csv", "w", newline="") as f:
        cols = [
            "episode",
            "episode_length_s",
            "wall_s",
            *[f"a{i}" for i in range(1, 9)],
            "eval_walks",
        ]
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for e in range(n):
            w.writerow({"episode": e, "episode_length_s": 1.0, "wall_s": 0.5, **{f"a{i}": i for i in range(1, 9)},
                        "eval_walks": "True" if e == walk_at else ("False" if e % 2 else "")})  # fmt: skip
    (folder / "summary.json").write_text(json.dumps({"seed": seed, **summary}))


def test_summary_counts_episodes_to_walk(tmp_path):
    fake_run(tmp_path / "sweep" / "s0", walk_at=3, seed=0, result=ev(True, 60, 80),
             final=ev(True, 40, 60), walk_tests_last_500={"passed": 3, "of": 4},
             settled={"episode": 5})  # fmt: skip
    fake_run(tmp_path / "sweep" / "s1", walk_at=1, seed=1, result=ev(True, 100, 60),
             final=ev(False, 0, 0), walk_tests_last_500={"passed": 1, "of": 2})  # fmt: skip
    fake_run(tmp_path / "sweep" / "s2", walk_at=None, seed=2)
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "summarize.py"), str(tmp_path / "sweep")],
                          capture_output=True, text=True, check=True)  # fmt: skip
    agg = json.loads(proc.stdout.strip().splitlines()[-1])
    assert agg == {
        "runs": 3, "walked": 2,
        "episodes_to_walk": {"median": 3.0, "range": [2, 4]},
        "wall_s_to_walk": {"median": 1.5, "range": [1.0, 2.0]},
        "result_walks": 2, "final_walks": 1, "result_survives_60": 2, "final_survives_60": 0,
        "walk_test_pass_rate_last_500": {"median": 0.625, "range": [0.5, 0.75]},
        "settled_episode": {"median": 5, "range": [5, 5]},
    }  # fmt: skip
    table = proc.stdout.splitlines()
    s0 = next(line for line in table if line.startswith("| s0 "))
    # 4 episodes to walk, 4 x 0.5 s wall; the result and the final controller; 3 of 4
    # tests; settled at episode 5
    assert "| 6 | 4 | 2.0 | yes | 1.00 | +60 / -80 | yes | 1.00 | +40 / -60 | 3/4 | 5 |" in s0


def test_the_rank_test_against_hand_counts_and_the_exact_permutation_p(tmp_path):
    """rank_test: U counted by hand, ties one half, a run that never walked ranked last;
    p exact over the 20 splits of 3 + 3 (fully separated: the two extreme splits of 20,
    p = 0.1; the same values on both sides: p = 1); sampled where the splits are many.
    Through the CLI: --versus adds it to the aggregate."""
    from cpgrl.recipes.summarize import rank_test

    assert rank_test([1, 2, 3], [4, 5, 6]) == {"u": 9.0, "pairs": 9, "p": 0.1, "exact": True}
    assert rank_test([4, 5, 6], [1, 2, 3])["u"] == 0.0
    assert rank_test([1, 2, 3], [1, 2, 3]) == {"u": 4.5, "pairs": 9, "p": 1.0, "exact": True}
    assert rank_test([10, None], [20, 5])["u"] == 1.0  # only 10 < 20; never walked: after all
    big = rank_test(list(range(20)), list(range(100, 120)), n_perm=2000)
    assert big["u"] == 400 and not big["exact"] and big["p"] == 0.0
    fake_run(tmp_path / "a" / "s0", walk_at=0)
    fake_run(tmp_path / "a" / "s1", walk_at=1)
    fake_run(tmp_path / "b" / "s0", walk_at=3)
    fake_run(tmp_path / "b" / "s1", walk_at=None)
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "summarize.py"), str(tmp_path / "a"),
                           "--versus", str(tmp_path / "b")], capture_output=True, text=True, check=True)  # fmt: skip
    versus = json.loads(proc.stdout.strip().splitlines()[-1])["versus"]
    # 1 and 2 episodes against 4 and never: every pair sooner; 2 of the 6 splits as extreme
    assert versus == {"u": 4.0, "pairs": 4, "p": round(2 / 6, 4), "exact": True}


def test_a_ppo_run_is_counted_from_its_batch_rows(tmp_path):
    """PPO's rows are batches with counts since the start: the first walk is the batch
    row where the walk test passed (episodes 240, wall 30.5 s, 3,000 frames x 5 ms)."""
    run = tmp_path / "ppo" / "seed0"
    run.mkdir(parents=True)
    with open(run / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["batch", "episodes", "frames", "mean_episode_return",
                                          "eval_walks", "wall_s"])  # fmt: skip
        w.writeheader()
        w.writerows([{"batch": 0, "episodes": 100, "frames": 1000, "mean_episode_return": 1.0, "eval_walks": "False", "wall_s": 10.0},
                     {"batch": 1, "episodes": 180, "frames": 2000, "mean_episode_return": 2.0, "eval_walks": "", "wall_s": 20.0},
                     {"batch": 2, "episodes": 240, "frames": 3000, "mean_episode_return": 3.0, "eval_walks": "True", "wall_s": 30.5},
                     {"batch": 3, "episodes": 300, "frames": 4000, "mean_episode_return": 4.5, "eval_walks": "True", "wall_s": 40.0}])  # fmt: skip
    (run / "summary.json").write_text(json.dumps({"seed": 0, "method": "ppo_torque",
                                                  "control_interval_s": 0.005, "final": ev(True, 20, 40)}))  # fmt: skip
    from cpgrl.recipes.summarize import read_run

    r = read_run(run)
    assert (r["episodes"], r["episodes_to_walk"], r["wall_s_to_walk"], r["frames"]) == (
        300,
        240,
        30.5,
        4000,
    )
    assert r["sim_s_to_walk"] == 15.0
    assert (r["wall_s"], r["sim_s"]) == (40.0, 20.0)  # the whole run: its last row's counts
    assert r["last_return"] == 4.5  # the last batch's mean episode return
    # the same run with no walk test passed: no time to a walk, the whole run's kept
    rows = (run / "episodes.csv").read_text().replace("True", "False")
    (run / "episodes.csv").write_text(rows)
    r = read_run(run)
    assert (r["episodes_to_walk"], r["wall_s_to_walk"], r["sim_s_to_walk"]) == (None, None, None)
    assert (r["wall_s"], r["sim_s"]) == (40.0, 20.0)


def test_a_run_that_never_walked_has_no_time_to_a_walk(tmp_path):
    """An episode-row run: wall and simulated seconds to the walk are the sums up to it
    (4 episodes of 0.5 s wall, 1 s simulated), None where it never walked; the whole
    run's (6 episodes: 3.0 s, 6.0 s) either way, in the --json rows."""
    from cpgrl.recipes.summarize import read_run

    fake_run(tmp_path / "walked", walk_at=3)
    fake_run(tmp_path / "never", walk_at=None)
    walked, never = read_run(tmp_path / "walked"), read_run(tmp_path / "never")
    assert (walked["wall_s_to_walk"], walked["sim_s_to_walk"]) == (2.0, 4.0)
    assert never["episodes_to_walk"] is None
    assert (never["wall_s_to_walk"], never["sim_s_to_walk"]) == (None, None)
    assert (walked["wall_s"], walked["sim_s"]) == (never["wall_s"], never["sim_s"]) == (3.0, 6.0)


def test_reproduce_lists_runnable_commands():
    """Every step's commands name a script that exists, and its Hydra overrides compose
    (Hydra's compose API with the recipe's config, as its @hydra.main does); an unknown
    step is refused."""
    sys.path.insert(0, str(ROOT / "experiments"))
    import reproduce
    from hydra import compose, initialize_config_module

    from cpgrl.config import register_configs

    register_configs()
    with initialize_config_module(version_base="1.3", config_module="cpgrl.conf"):
        for step in reproduce.STEPS:
            for cmd in reproduce.commands(step):
                script = ROOT / cmd[1]
                assert script.is_file(), cmd
                if cmd[1].startswith("experiments/") and "-m" in cmd and "summarize" not in cmd[1]:
                    # composed as the recipe's @hydra.main would (its config name), in process
                    src = (ROOT / "cpgrl" / "recipes" / script.name).read_text()
                    name = re.search(r'config_name="(\w+)"', src).group(1)
                    compose(
                        name, overrides=[a for a in cmd[2:] if a != "-m"], return_hydra_config=True
                    )
        with pytest.raises(Exception, match="bogus"):  # the check can fail
            compose("train", overrides=["algo.bogus=1"], return_hydra_config=True)
    # resume=auto goes to every recipe that resumes (those that call runfolder.start_run)
    recipe = {c[1]: ROOT / "cpgrl" / "recipes" / Path(c[1]).name
              for step in reproduce.STEPS for c in reproduce.commands(step)}  # fmt: skip
    resuming = {
        cmd for cmd, src in recipe.items() if src.is_file() and "start_run(" in src.read_text()
    }
    assert resuming == set(reproduce.RESUMING)
    # a step is done when summary.json records each of the commands it lists now with rc 0
    cmds = [c[1:] for c in reproduce.commands("advantage")]
    ok = {"results": [{"command": c, "rc": 0} for c in cmds]}
    assert reproduce.finished(ok, "advantage")
    assert not reproduce.finished({"results": ok["results"][:-1]}, "advantage")
    assert not reproduce.finished({"results": [*ok["results"][:-1], {"command": cmds[-1], "rc": 1}]},
                                  "advantage")  # fmt: skip
    changed = [
        {"command": [*c, "algo.update.lr=0.2"], "rc": 0} for c in cmds
    ]  # the step's commands moved on
    assert not reproduce.finished({"results": changed}, "advantage")
    assert not reproduce.finished(None, "advantage")
    assert reproduce.finished(
        {"results": [{"command": reproduce._key(c), "rc": 0} for c in cmds]}, "advantage"
    )
    assert all("resume=auto" not in c for c in reproduce.commands("advantage", resume=False))
    # a cut step keeps the records of the commands that succeeded, up to the first that must
    # run; what follows a command that runs again runs again (dry: nothing runs, nothing kept)
    assert reproduce.run_step("advantage", True, ok)["results"] == ok["results"]
    later_only = {"results": ok["results"][1:]}
    assert reproduce.run_step("advantage", True, later_only)["results"] == []
    assert reproduce.run_step("advantage", True, ok, force=True)["results"] == []
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "reproduce.py"), "nope"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode != 0 and "unknown steps ['nope']" in proc.stderr
