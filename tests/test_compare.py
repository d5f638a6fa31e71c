"""experiments/compare.py on synthetic run folders with known answers."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def episodic_run(folder: Path, method: str, walk_at: int | None, n: int = 10, length: float = 2.0):
    folder.mkdir(parents=True)
    with open(folder / "episodes.csv", "w", newline="") as f:
        cols = ["episode", "return", "episode_length_s", "wall_s", "eval_walks"]
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for e in range(n):
            w.writerow(
                {
                    "episode": e,
                    "return": 1.0,
                    "episode_length_s": length,
                    "wall_s": 0.5,
                    "eval_walks": "True" if e == walk_at else "",
                }
            )
    (folder / "summary.json").write_text(json.dumps({"method": method, "final": {
        "walks": walk_at is not None, "speed_mps": 1.0, "largest_push_forward_ns": 60.0,
        "largest_push_backward_ns": 80.0}}))  # fmt: skip


def ppo_run(folder: Path, walk_batch: int | None):
    folder.mkdir(parents=True)
    with open(folder / "episodes.csv", "w", newline="") as f:
        cols = ["batch", "episodes", "frames", "mean_episode_length_s", "mean_episode_return",
                "wall_s", "eval_walks"]  # fmt: skip
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for b in range(4):
            w.writerow({"batch": b, "episodes": 10 * (b + 1), "frames": 100 * (b + 1), "mean_episode_length_s": 0.3,
                        "mean_episode_return": 2.0, "wall_s": 1.0 * (b + 1),  # since the start
                        "eval_walks": "True" if b == walk_batch else "False"})  # fmt: skip
    (folder / "summary.json").write_text(json.dumps({"method": "ppo_torque", "reward": "locomotion",
                                                     "control_interval_s": 0.005}))  # fmt: skip


def test_compare_table_and_figure(tmp_path):
    episodic_run(tmp_path / "ac" / "s0", "cpg_actor_critic", walk_at=3)
    episodic_run(tmp_path / "ac" / "s1", "cpg_actor_critic", walk_at=7)
    episodic_run(tmp_path / "ac" / "s2", "cpg_actor_critic", walk_at=None)
    ppo_run(tmp_path / "ppo" / "s0", walk_batch=2)
    out = tmp_path / "cmp"
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "compare.py"), str(tmp_path / "ac"),
                           str(tmp_path / "ppo"), "--out", str(out)], capture_output=True, text=True, check=True)  # fmt: skip
    rows = {r["method"]: r for r in json.loads(proc.stdout.strip().splitlines()[-1])}
    ac, ppo = rows["cpg_actor_critic"], rows["ppo_torque (locomotion reward)"]
    assert ac["seeds"] == 3 and ac["success_rate"] == round(2 / 3, 3)
    # walks after 4 and 8 episodes: median 6; 2 s episodes: 8 and 16 simulated s; 0.5 s wall each
    assert (
        ac["episodes_to_walk_median"],
        ac["episodes_to_walk_min"],
        ac["episodes_to_walk_max"],
    ) == (6, 4, 8)
    assert ac["sim_s_to_walk_median"] == 12.0 and ac["wall_s_to_walk_median"] == 3.0
    assert (ac["final_walks"], ac["final_survives_60"], ac["final_speed_mps_median"]) == (2, 2, 1.0)
    # episodic frames are 30 ms control steps: 4 and 8 episodes of 2 s are 267 and 533
    assert ac["frames_to_walk_median"] == 400.0
    # PPO walks at batch 2: 30 episodes, 300 frames of 5 ms, 3 s of wall
    assert ppo["episodes_to_walk_median"] == 30 and ppo["sim_s_to_walk_median"] == 1.5
    assert ppo["frames_to_walk_median"] == 300
    assert ppo["wall_s_to_walk_median"] == 3.0
    assert (out / "curves.png").stat().st_size > 0 and (out / "comparison.csv").is_file()
    assert "| cpg_actor_critic | 3 |" in (out / "comparison.md").read_text()


def test_one_method_in_two_folders_gets_a_row_per_folder(tmp_path):
    """CPG-PPO at two budgets: two folders, one method: two rows named by folder, each
    with its own seeds (one walked at batch 2 of 2 seeds; none of 1)."""
    ppo_run(tmp_path / "short" / "s0", walk_batch=2)
    ppo_run(tmp_path / "short" / "s1", walk_batch=None)
    ppo_run(tmp_path / "long" / "s0", walk_batch=None)
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "compare.py"), str(tmp_path / "short"),
                           str(tmp_path / "long"), "--out", str(tmp_path / "cmp")],
                          capture_output=True, text=True, check=True)  # fmt: skip
    rows = {r["method"]: r for r in json.loads(proc.stdout.strip().splitlines()[-1])}
    m = "ppo_torque (locomotion reward)"
    assert set(rows) == {f"{m} [short]", f"{m} [long]"}
    assert (rows[f"{m} [short]"]["seeds"], rows[f"{m} [short]"]["success_rate"]) == (2, 0.5)
    assert (rows[f"{m} [long]"]["seeds"], rows[f"{m} [long]"]["success_rate"]) == (1, 0.0)
    # runs named one by one are one folder: one row of two seeds
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "compare.py"), str(tmp_path / "short" / "s0"),
                           str(tmp_path / "short" / "s1"), "--out", str(tmp_path / "cmp2")],
                          capture_output=True, text=True, check=True)  # fmt: skip
    rows = json.loads(proc.stdout.strip().splitlines()[-1])
    assert [(r["method"], r["seeds"]) for r in rows] == [(m, 2)]


def test_success_fraction_counts_the_seeds_that_have_walked():
    import numpy as np

    from cpgrl.recipes.compare import success_fraction

    runs = [{"episodes_to_walk": 4}, {"episodes_to_walk": 8}, {"episodes_to_walk": None}]
    got = success_fraction(runs, np.array([0.0, 3.0, 4.0, 7.0, 8.0, 100.0]))
    np.testing.assert_allclose(got, [0, 0, 1 / 3, 1 / 3, 2 / 3, 2 / 3])


def test_the_advantage_actor_is_its_own_row(tmp_path):
    """Five train.py folders of one method, one with algo.actor_signal=advantage in its
    config.yaml, one also with algo.exploration=gains, one with episode_s_after_walk, one with
    algo.baseline=pair:
    each variant is named as such, not merged with the dQ/du learner or each other."""
    episodic_run(tmp_path / "dq" / "s0", "cpg_actor_critic", walk_at=3)
    episodic_run(tmp_path / "adv" / "s0", "cpg_actor_critic", walk_at=1)
    episodic_run(tmp_path / "gains" / "s0", "cpg_actor_critic", walk_at=0)
    (tmp_path / "adv" / "s0" / "config.yaml").write_text(
        "algo:\n  name: cpg_actor_critic\n  actor_signal: advantage\n"
    )
    (tmp_path / "gains" / "s0" / "config.yaml").write_text(
        "algo:\n  name: cpg_actor_critic\n  actor_signal: advantage\n  exploration: gains\n"
    )
    episodic_run(tmp_path / "long" / "s0", "cpg_actor_critic", walk_at=2)
    (tmp_path / "long" / "s0" / "config.yaml").write_text(
        "algo:\n  name: cpg_actor_critic\n  episode_s_after_walk: 20.0\n"
    )
    episodic_run(tmp_path / "pair" / "s0", "cpg_actor_critic", walk_at=4)
    (tmp_path / "pair" / "s0" / "config.yaml").write_text(
        "algo:\n  name: cpg_actor_critic\n  actor_signal: advantage\n  exploration: gains\n"
        "  baseline: pair\n"
    )
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "compare.py"), str(tmp_path / "dq"),
                           str(tmp_path / "adv"), str(tmp_path / "gains"), str(tmp_path / "long"),
                           str(tmp_path / "pair"), "--out", str(tmp_path / "cmp")],
                          capture_output=True, text=True, check=True)  # fmt: skip
    rows = {r["method"]: r for r in json.loads(proc.stdout.strip().splitlines()[-1])}
    gains = "cpg_actor_critic (advantage actor) (exploring in the gains)"
    long = "cpg_actor_critic (20 s episodes after the first walk)"
    pair = f"{gains} (pair baseline)"
    assert set(rows) == {
        "cpg_actor_critic",
        "cpg_actor_critic (advantage actor)",
        gains,
        long,
        pair,
    }
    assert rows[pair]["episodes_to_walk_median"] == 5
    assert rows[long]["episodes_to_walk_median"] == 3
    assert rows["cpg_actor_critic (advantage actor)"]["episodes_to_walk_median"] == 2
    assert rows[gains]["episodes_to_walk_median"] == 1
