"""cpgrl/runs.py: the one reader of run folders (read_record), against hand-made folders."""

from __future__ import annotations

import csv
import json

import pytest

from cpgrl import runs


def _folder(path, columns, rows, summary=None, recipe=None):
    path.mkdir(parents=True)
    with open(path / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    if summary is not None:
        (path / "summary.json").write_text(json.dumps(summary))
    if recipe is not None:
        (path / runs.RECIPE_MARKER).write_text(recipe + "\n")
    return path


def test_an_episode_run_is_read_as_cumulative_curves(tmp_path):
    """Rows of 1, 2, 3 s episodes taking 0.5, 0.25, 0.125 s of wall: the first walk test
    passed after the second, so 2 episodes, 0.75 wall s and 3 simulated s to it."""
    rows = [{"episode": i, "episode_length_s": L, "wall_s": w, "return": r, "eval_walks": e}
            for i, (L, w, r, e) in enumerate([(1, 0.5, 1.0, "False"), (2, 0.25, 2.0, "True"),
                                              (3, 0.125, 3.0, "")])]  # fmt: skip
    run = _folder(tmp_path / "run", list(rows[0]), rows,
                  {"method": "cpg_actor_critic", "control_interval_s": 0.03}, "train.py")  # fmt: skip
    rec = runs.read_record(run)
    assert not rec.per_batch and rec.recipe == "train.py" and rec.done
    assert list(rec.episodes) == [1, 2, 3] and list(rec.sim_s) == [1, 3, 6]
    assert list(rec.wall_s) == [0.5, 0.75, 0.875] and list(rec.ret) == [1, 2, 3]
    assert (rec.episodes_to_walk, rec.wall_s_to_walk, rec.sim_s_to_walk) == (2, 0.75, 3.0)
    assert rec.frames is None and rec.control_interval_s == 0.03


def test_a_batch_run_is_told_by_its_marker_and_counts_from_the_start(tmp_path):
    """train_ppo.py's rows are batches with counts since the start: 300 frames of 5 ms at
    the walking batch are 1.5 simulated s; without a recorded interval, no simulated s."""
    cols = ["batch", "episodes", "frames", "mean_episode_length_s", "mean_episode_return",
            "eval_walks", "wall_s"]  # fmt: skip
    rows = [{"batch": b, "episodes": 10 * (b + 1), "frames": 100 * (b + 1),
             "mean_episode_length_s": 0.3, "mean_episode_return": b, "wall_s": 2.0 * (b + 1),
             "eval_walks": "True" if b == 2 else "False"} for b in range(4)]  # fmt: skip
    rec = runs.read_record(_folder(tmp_path / "ppo", cols, rows,
                                   {"method": "ppo", "control_interval_s": 0.005}, "train_ppo.py"))  # fmt: skip
    assert rec.per_batch and (rec.episodes_to_walk, rec.wall_s_to_walk) == (30, 6.0)
    assert rec.sim_s_to_walk == pytest.approx(1.5) and list(rec.frames) == [100, 200, 300, 400]
    going = runs.read_record(_folder(tmp_path / "going", cols, rows))  # no summary, no marker
    assert going.per_batch and not going.done and going.sim_s is None  # told by its column


def test_summarize_and_compare_read_the_same_numbers(tmp_path):
    """The two tables read one record: their walk numbers agree on a real-shaped folder."""
    from cpgrl.recipes import compare, summarize

    rows = [{"episode": i, "episode_length_s": 0.5 + i, "wall_s": 0.1 * (i + 1), "return": i,
             "eval_walks": "True" if i == 3 else ""} for i in range(6)]  # fmt: skip
    run = _folder(tmp_path / "run", list(rows[0]), rows, {"method": "cmaes", "seed": 4}, "train_cmaes.py")
    s, c = summarize.read_run(run), compare.read_run(run)
    assert s["episodes_to_walk"] == c["episodes_to_walk"] == 4
    assert s["wall_s_to_walk"] == round(c["wall_s_to_walk"], 1) == 1.0
    assert s["sim_s_to_walk"] == round(c["sim_s_to_walk"], 1) == 8.0
    assert c["frames_to_walk"] == round(8.0 / 0.03)  # no recorded interval: the 30 ms default
