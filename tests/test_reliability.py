"""The second reliability round (issue 32): a test per cause of failure, each tried as a
hostile user would and checked against what must hold afterwards (the refusal's one line
names the problem, the folder is as it was, the good case still works)."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
# the issue's $SMALL, with short episodes
SMALL = ["video.enabled=false", "criterion.duration_s=1", "criterion.window_s=0.5",
         "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]", "env.episode_s=0.5"]  # fmt: skip


def recipe(name: str, args: list[str], env: dict | None = None, timeout: int = 300):
    return subprocess.run([sys.executable, str(ROOT / "experiments" / name), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=env)  # fmt: skip


def last_line(proc) -> str:
    return proc.stderr.strip().splitlines()[-1]


def one_line_refusal(proc, *words: str) -> str:
    """The recipe refused: non-zero exit, no traceback, the last line says ``words``."""
    assert proc.returncode not in (0, -9), proc.stdout[-500:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    line = last_line(proc)
    for w in words:
        assert w in line, line
    return line


def snapshot(folder: Path) -> dict:
    """The folder's files and their bytes, but the lock and an empty ``<recipe>.log``
    (Hydra opens its job log in the run folder before any recipe code runs)."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()
            and p.name != ".lock" and not (p.suffix == ".log" and p.stat().st_size == 0)}  # fmt: skip


def compose(config: str, overrides: list[str]):
    from hydra import compose as hcompose
    from hydra import initialize_config_module

    from cpgrl.config import register_configs

    register_configs()
    with initialize_config_module(version_base="1.3", config_module="cpgrl.conf"):
        return hcompose(config, overrides=overrides)


def refused(config: str, overrides: list[str]) -> str:
    """The message with which the recipe's first step (``runfolder.run_config``, after
    Hydra's composition) refuses ``overrides``."""
    from omegaconf.errors import OmegaConfBaseException

    from cpgrl.recipes.runfolder import RunError, run_config

    with pytest.raises((RunError, OmegaConfBaseException)) as err:
        run_config(compose(config, overrides))
    return str(err.value)


@pytest.fixture(scope="module")
def cut_run(tmp_path_factory) -> Path:
    """The issue's case 1: seed 1, 15 episodes, a checkpoint every 5, killed (SIGKILL)
    after its second episode: before its first checkpoint."""
    run = tmp_path_factory.mktemp("cut") / "run"
    args = [*SMALL, "seed=1", "algo.episodes=15", "algo.checkpoint_every=5", f"hydra.run.dir={run}"]
    proc = recipe("train.py", args, env={**os.environ, "CPGRL_FAULT": "episode:2"})
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert not (run / "checkpoint.pt").exists()
    return run


# ------------------------------------------------------------------ 1. damaged config.yaml
@pytest.mark.parametrize("damage,words", [
    ("empty", ["config.yaml is empty"]),
    ("line", ["config.yaml is incomplete", "torch_threads"]),  # cut at a line boundary
    ("value", ["not the config this run wrote"]),  # valid YAML, every key, one value changed
])  # fmt: skip
def test_a_damaged_config_of_a_run_without_checkpoint_is_refused(cut_run, tmp_path, damage, words):
    """Before: an empty or cut config.yaml resumed silently as a default run (seed 0,
    3000 episodes) over episodes.csv. Now one line names the file and the damage, and
    the folder is unchanged; restored, the run resumes to its own end (seed 1, 15)."""
    from cpgrl.config import TrainRunConfig
    from cpgrl.recipes.runfolder import RunError, start_run
    from cpgrl.recipes.train import METHOD, RESUMABLE

    run = tmp_path / "run"
    run.mkdir()
    for p in cut_run.iterdir():
        if p.is_file() and p.name != ".lock":
            (run / p.name).write_bytes(p.read_bytes())
    good = (run / "config.yaml").read_text()
    lines = good.splitlines(keepends=True)
    bad = {"empty": "", "line": "".join(lines[: len(lines) // 2]),
           "value": good.replace("episode_s: 0.5", "episode_s: 0.4", 1)}[damage]  # fmt: skip
    assert bad != good
    (run / "config.yaml").write_text(bad)
    before = snapshot(run)
    dcfg = compose("train", ["resume=true"])
    with pytest.raises(RunError) as err:
        start_run(run, dcfg, TrainRunConfig, METHOD, RESUMABLE)
    for w in words:
        assert w in str(err.value), str(err.value)
    assert snapshot(run) == before
    (run / "config.yaml").write_text(good)  # the oracle: the intact file resumes the run
    cfg = start_run(run, compose("train", ["resume=true"]), TrainRunConfig, METHOD, RESUMABLE)[0]
    assert (cfg.seed, cfg.algo.episodes) == (1, 15)


def test_the_damaged_config_refusal_from_the_command_line(cut_run):
    (cut_run / "config.yaml").rename(cut_run / "config.good")
    (cut_run / "config.yaml").write_text("")
    try:
        before = snapshot(cut_run)
        proc = recipe("train.py", ["resume=true", f"hydra.run.dir={cut_run}"])
        one_line_refusal(proc, "config.yaml is empty")
        assert snapshot(cut_run) == before
    finally:
        (cut_run / "config.good").replace(cut_run / "config.yaml")


# ------------------------------------------------------------------ 2. seeds bounded above
@pytest.mark.parametrize("seed", ["4294967295", "4294967296", "1000000000000000000"])
def test_seeds_beyond_32_bits_are_refused(seed):
    """4294967296 silently repeated seed 0 (torch's generator keeps 32 bits); 1e18 crashed."""
    msg = refused("train", [f"seed={seed}"])
    assert msg.startswith("invalid config: seed must be an integer in [0, 4294967294]"), msg


def test_the_largest_seed_runs_and_differs_from_seed_0():
    from cpgrl.config import MAX_SEED
    from cpgrl.cpg.feedback import ActorConfig, initial_gains

    assert not torch.equal(initial_gains(ActorConfig(seed=MAX_SEED)), initial_gains(ActorConfig()))
    from cpgrl.recipes.runfolder import run_config

    assert run_config(compose("train", [f"seed={MAX_SEED}"])).actor.seed == MAX_SEED


# ------------------------------------------------------------------ 3. no push sizes
def test_an_empty_push_list_is_refused_before_training():
    """It crashed after the whole training budget, and again on every resume."""
    msg = refused("train", ["evaluation.push_impulses_ns=[]"])
    assert "evaluation.push_impulses_ns must list at least one push size" in msg


# ------------------------------------------------------------------ 4. cmaes.* values
@pytest.mark.parametrize("override,key", [
    ("cmaes.popsize=0", "cmaes.popsize"), ("cmaes.popsize=-3", "cmaes.popsize"),
    ("cmaes.sigma0=-1", "cmaes.sigma0"), ("cmaes.episodes=-5", "cmaes.episodes"),
    ("cmaes.bound=nan", "cmaes.bound"), ("actor.gains=[11,0,0,0,0,0,0,0]", "cmaes.bound"),
])  # fmt: skip
def test_cmaes_values_are_validated(override, key):
    assert key in refused("cmaes", [override])


def test_a_refused_cmaes_run_writes_nothing_and_a_retry_works(tmp_path):
    run = tmp_path / "run"
    one_line_refusal(recipe("train_cmaes.py", ["cmaes.episodes=-5", f"hydra.run.dir={run}"]),
                     "cmaes.episodes")  # fmt: skip
    from cpgrl.recipes.runfolder import existing_run_files

    assert not run.exists() or existing_run_files(run) == []
    proc = recipe("train_cmaes.py", ["cmaes.episodes=3", "cmaes.popsize=3", *SMALL,
                                     f"hydra.run.dir={run}"])  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["episodes"] == 3
    # and another recipe cannot resume it: the folder says whose run it is
    proc = recipe("train.py", ["resume=true", f"hydra.run.dir={run}"])
    one_line_refusal(proc, "holds a train_cmaes.py run", "not a train.py one")


# ------------------------------------------------------------------ 5. walk.py up front
@pytest.mark.parametrize("override,key", [
    ("duration_s=0", "duration_s"), ("duration_s=nan", "duration_s"),
    ("duration_s=1e9", "duration_s"), ("seed=-1", "seed"),
    ("cpg.w_mutual=1e3", "cpg.w_mutual=1000"),  # the hint names the weight that was set
])  # fmt: skip
def test_walk_values_are_validated_up_front(override, key):
    assert key in refused("walk", [override])


def test_walk_refuses_in_one_line_from_the_command_line(tmp_path):
    proc = recipe("walk.py", ["duration_s=0", f"hydra.run.dir={tmp_path / 'w'}"])
    one_line_refusal(proc, "duration_s must be a finite number in (0, 3600]")


# ------------------------------------------------------------------ 6. folders of other runs
@pytest.mark.parametrize("name", ["walk.py", "robustness.py"])
def test_walk_and_robustness_leave_a_training_run_alone(cut_run, name):
    before = snapshot(cut_run)
    proc = recipe(name, ["video.enabled=false", f"hydra.run.dir={cut_run}"] if name == "walk.py"
                  else [f"hydra.run.dir={cut_run}"])  # fmt: skip
    one_line_refusal(proc, "holds a train.py run", f"not a {name} one")
    assert snapshot(cut_run) == before


def test_a_running_run_folder_is_refused_by_every_writer(tmp_path):
    """A process holding the folder's lock (a run in progress): walk.py is refused."""
    from conftest import folder_held

    out = tmp_path / "busy"
    with folder_held(out) as holder:
        proc = recipe("walk.py", ["video.enabled=false", "duration_s=1", f"hydra.run.dir={out}"])
        one_line_refusal(proc, f"is in use by a running process (pid {holder.pid})")
        assert not (out / "config.yaml").exists()


def test_a_walk_into_its_own_folder_twice_replaces_its_walk(tmp_path):
    """The guard refuses another recipe's run, not walk.py's own earlier walk (oracle:
    the same controller gives the same metrics both times)."""
    args = ["video.enabled=false", "duration_s=1", f"hydra.run.dir={tmp_path / 'w'}"]
    first, second = recipe("walk.py", args), recipe("walk.py", args)
    assert first.returncode == second.returncode == 0, second.stderr[-2000:]
    assert first.stdout.splitlines()[-1] == second.stdout.splitlines()[-1]
    assert (tmp_path / "w" / ".recipe").read_text().strip() == "walk.py"


def test_an_empty_run_dir_is_refused(tmp_path):
    """hydra.run.dir='' scattered the run's files into the current directory."""
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "walk.py"), "hydra.run.dir=",
                           "video.enabled=false", "duration_s=1"], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)  # fmt: skip
    one_line_refusal(proc, "hydra.run.dir is empty")
    assert not (tmp_path / "config.yaml").exists() and not (tmp_path / "metrics.json").exists()


# ------------------------------------------------------------------ 7. damaged run files
HEADER = ["episode", "return", "distance_m", "episode_length_s", "eval_walks", "wall_s"]


def write_run(folder: Path, rows: list[list], tail: str = "", summary: str | None = None) -> Path:
    folder.mkdir(parents=True)
    text = ",".join(HEADER) + "\r\n" + "".join(",".join(map(str, r)) + "\r\n" for r in rows)
    (folder / "episodes.csv").write_text(text + tail)
    if summary is not None:
        (folder / "summary.json").write_text(summary)
    return folder


ROWS = [[0, 1.0, 0.5, 5.0, "", 0.1], [1, 1.5, 0.7, 5.0, "True", 0.2], [2, 2.0, 1.1, 5.0, "", 0.3]]


def test_a_partial_last_row_is_dropped_with_a_warning(tmp_path, caplog):
    """A crash mid-append leaves a last line without its line end: read without it (the
    hand-computed sums of the three whole rows), the file named in a warning."""
    from cpgrl.recipes.summarize import read_run

    run = write_run(tmp_path / "seed0", ROWS, tail="3,2.5,1.")
    r = read_run(run)
    assert (r["episodes"], r["episodes_to_walk"], r["sim_s"], r["wall_s"]) == (3, 2, 15.0, 0.6)
    assert "episodes.csv" in caplog.text and "cut while it was written" in caplog.text


@pytest.mark.parametrize("tool", ["summarize", "compare"])
@pytest.mark.parametrize("damage,words", [
    ("summary_cut", ["summary.json is damaged", "not valid JSON"]),
    ("summary_list", ["summary.json is damaged", "a JSON list"]),
    ("empty_csv", ["episodes.csv is empty"]),
    ("short_row", ["episodes.csv is damaged", "line 3 has 3 cells"]),
])  # fmt: skip
def test_summarize_and_compare_name_a_damaged_file(tmp_path, tool, damage, words):
    import importlib

    summary = json.dumps({"method": "cmaes", "seed": 0, "final": None})
    run = write_run(tmp_path / "runs" / "seed0", ROWS, summary=summary)
    if damage == "summary_cut":
        (run / "summary.json").write_text(summary[: len(summary) // 2])
    elif damage == "summary_list":
        (run / "summary.json").write_text("[1, 2]")
    elif damage == "empty_csv":
        (run / "episodes.csv").write_text("")
    else:
        lines = (run / "episodes.csv").read_text().splitlines(keepends=True)
        lines[2] = "1,1.5,0.7\r\n"
        (run / "episodes.csv").write_text("".join(lines))
    mod = importlib.import_module(f"cpgrl.recipes.{tool}")
    argv = [str(tmp_path / "runs")] + (
        ["--out", str(tmp_path / "cmp")] if tool == "compare" else []
    )
    with pytest.raises(SystemExit) as err:
        mod.main(argv)
    msg = str(err.value)
    assert msg.startswith(f"{tool}.py: ") and "\n" not in msg
    for w in words:
        assert w in msg, msg
    assert not (tmp_path / "cmp").exists()


def test_compare_and_summarize_do_not_write_into_a_run(cut_run, tmp_path):
    from cpgrl.recipes import compare, summarize

    before = snapshot(cut_run)
    with pytest.raises(SystemExit, match="holds a train.py run"):
        compare.main([str(cut_run), "--out", str(cut_run)])
    with pytest.raises(SystemExit, match="in a folder that holds a train.py run"):
        summarize.main([str(cut_run), "--json", str(cut_run / "summary.json")])
    assert snapshot(cut_run) == before


# ------------------------------------------------------------------ 8. summary not an object
def test_a_summary_that_is_not_an_object_is_named(tmp_path):
    import cpgrl
    from cpgrl.runs import RunFolderError

    for text in ("[1, 2]", "3", '"cmaes"', "null"):
        run = write_run(tmp_path / f"r{len(list(tmp_path.iterdir()))}", ROWS, summary=text)
        with pytest.raises(RunFolderError, match="summary.json is damaged"):
            cpgrl.load_controller(run)
    proc = recipe("walk.py", [f"from_run={run}", f"hydra.run.dir={tmp_path / 'w'}"])
    one_line_refusal(proc, "summary.json is damaged")


# ------------------------------------------------------------------ 9. empty batches
@pytest.mark.parametrize("kind", ["virtual", "body"])
@pytest.mark.parametrize("batch", [(0,), (-1,), (2, 3)])
def test_make_env_refuses_an_empty_batch_by_name(kind, batch):
    import cpgrl

    with pytest.raises(ValueError, match=r"batch_size must be \(\) or \(N,\) with N >= 1"):
        cpgrl.make_env(kind, batch_size=batch)


# ------------------------------------------------------------------ 10. gains out of range
def test_gains_infinite_in_float32_are_refused():
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor

    assert math.isfinite(1e300) and math.isinf(torch.tensor(1e300, dtype=torch.float32))
    with pytest.raises(ValueError, match="beyond float32's range"):
        ActorConfig(gains=[1e300, 0, 0, 0, 0, 0, 0, 0])
    big = ActorConfig(gains=[3e38, 0, 0, 0, 0, 0, 0, 0])  # the edge: still a float32
    assert math.isfinite(float(FeedbackActor(big).gains[0]))


def test_initial_gains_outside_the_box_are_refused_where_they_would_be_clipped():
    """train.py clips the gains to actor.gain_box after each update; gains outside it
    ran episode 0 unclipped. walk.py replays gains as given (nothing is learned)."""
    msg = refused("train", ["actor.gains=[20,0,0,0,0,0,0,0]"])
    assert "actor.gains must lie in [-10, 10] (actor.gain_box)" in msg and "a1=20" in msg
    from cpgrl.recipes.runfolder import run_config

    cfg = run_config(compose("train", ["actor.gains=[20,0,0,0,0,0,0,0]", "actor.gain_box=20"]))
    assert cfg.actor.gains[0] == 20
    assert run_config(compose("walk", ["actor.gains=[20,0,0,0,0,0,0,0]"])).actor.gains[0] == 20


# ------------------------------------------------------------------ decided questionable cases
def test_config_errors_name_keys_as_the_user_types_them():
    assert "critic.ngnet.lam" in refused("train", ["critic.ngnet.lam=2"])
    assert "env.physics.gravity must be a finite number > 0" in refused(
        "train", ["env.physics.gravity=-9.81"]
    )


def test_a_logger_without_its_package_is_refused_before_the_folder_is_claimed(tmp_path):
    import importlib.util

    if importlib.util.find_spec("mlflow") is not None:
        pytest.skip("mlflow is installed here")
    run = tmp_path / "run"
    proc = recipe("train.py", [*SMALL, "algo.episodes=2", "logger=mlflow", f"hydra.run.dir={run}"])
    one_line_refusal(proc, "logger=mlflow needs its package")
    from cpgrl.recipes.runfolder import existing_run_files

    assert not run.exists() or existing_run_files(run) == []


def test_the_resume_hint_quotes_a_path_with_spaces(tmp_path):
    from cpgrl.recipes.runfolder import RunError, check_fresh

    out = tmp_path / "a b"
    out.mkdir()
    (out / "config.yaml").write_text(OmegaConf.to_yaml({"algo": {"episodes": 3}}))
    with pytest.raises(RunError) as err:
        check_fresh(out, recipe="train.py")
    assert f"hydra.run.dir='{out}'" in str(err.value)


def test_a_checkpoint_restores_a_damaged_config(tmp_path):
    """The restore command the refusal suggests: the checkpoint's config, byte for byte."""
    from cpgrl import checkpoint

    checkpoint.save(tmp_path / "checkpoint.pt", "cpg_actor_critic", "seed: 4\n", {})
    proc = subprocess.run([sys.executable, "-m", "cpgrl.checkpoint", "config",
                           str(tmp_path / "checkpoint.pt")], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0 and proc.stdout == "seed: 4\n"
    with open(tmp_path / "unused.csv", "w", newline="") as f:  # a foreign file: one line
        csv.writer(f).writerow(["x"])
    proc = subprocess.run([sys.executable, "-m", "cpgrl.checkpoint", "config",
                           str(tmp_path / "unused.csv")], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
