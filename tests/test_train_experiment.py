"""experiments/train.py end to end: run folder, summary line, resume, multirun, bad input."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = ["algo.episodes=4", "algo.eval_every=2", "algo.checkpoint_every=2", "env.episode_s=0.5", "logger=csv",
        "critic=ngnet_reduced", "video.enabled=false", "evaluation.long_s=1",
        "evaluation.push_impulses_ns=[20]", "criterion.duration_s=1", "criterion.window_s=0.5"]  # fmt: skip


def train(args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "experiments" / "train.py"), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)  # fmt: skip


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_train_writes_run_folder_and_resumes(tmp_path):
    # on PyBullet (the recipe's default backend is native since 2026-12-22: this keeps
    # train.py on PyBullet covered end to end)
    proc = train([*TINY, "env.backend=bullet", f"hydra.run.dir={tmp_path}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 4 and len(summary["final_gains"]) == 8
    assert json.loads((tmp_path / "summary.json").read_text()) == summary

    def no_nan(token):
        raise AssertionError(f"summary.json holds {token}: not JSON")

    json.loads((tmp_path / "summary.json").read_text(), parse_constant=no_nan)
    json.loads((tmp_path / "final" / "metrics.json").read_text(), parse_constant=no_nan)
    assert summary["final"]["stride_period_s"] is None  # the tiny run's gait has no strides: null
    for name in (
        "config.yaml",
        "episodes.csv",
        "checkpoint.pt",
        "learning_curves.png",
        "final/gait.png",
        "result/gait.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    first = rows(tmp_path / "episodes.csv")
    assert [int(r["episode"]) for r in first] == [0, 1, 2, 3]
    assert (tmp_path / "logs" / "scalars" / "return.csv").read_text().count("\n") == 4
    # resume with a larger budget: the old episodes stay, the new ones follow
    assert "backend: bullet" in (tmp_path / "config.yaml").read_text()
    proc = train([*TINY, "env.backend=bullet", "algo.episodes=6", "resume=true",
                  f"hydra.run.dir={tmp_path}"])  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    after = rows(tmp_path / "episodes.csv")
    assert [int(r["episode"]) for r in after] == list(range(6))
    assert after[:4] == first
    assert (tmp_path / "logs" / "scalars" / "return.csv").read_text().count("\n") == 6


def test_multirun_over_seeds(tmp_path):
    proc = train(
        ["-m", "seed=0,1", *TINY, "algo.episodes=2", f"hydra.sweep.dir={tmp_path}"], timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summaries = sorted(tmp_path.glob("*/summary.json"))
    assert len(summaries) == 2
    seeds = sorted(json.loads(p.read_text())["seed"] for p in summaries)
    assert seeds == [0, 1]


def test_joblib_parallel_sweep(tmp_path):
    proc = train(["-m", "+sweep=local_parallel", "seed=0,1", *TINY, "algo.episodes=2",
                  f"hydra.sweep.dir={tmp_path}"], timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(tmp_path.glob("*/summary.json"))) == 2


def test_missing_checkpoint_and_unknown_key_fail_clearly(tmp_path):
    proc = train([*TINY, "resume=true", f"hydra.run.dir={tmp_path / 'nothing'}"])
    assert proc.returncode != 0 and "holds no run (no config.yaml)" in proc.stderr
    proc = train([*TINY, "algo.episodez=3", f"hydra.run.dir={tmp_path / 'x'}"])
    assert proc.returncode != 0 and "episodez" in proc.stderr
    assert not (tmp_path / "x" / "episodes.csv").exists()


def without_wall(rows_):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows_]


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_resume_continues_the_run_with_its_own_config(tmp_path):
    """The README's resume command on a run started as seed=5 algo.episodes=3 continues
    with seed 5 (not the default 0); algo.episodes may be raised and is recorded; the
    log equals an uninterrupted run of the longer budget."""
    base = [a for a in TINY if not a.startswith("algo.episodes")]
    run, ref = tmp_path / "run", tmp_path / "ref"
    assert train([*base, "seed=5", "algo.episodes=3", f"hydra.run.dir={run}"]).returncode == 0
    proc = train(["resume=true", "algo.episodes=5", f"hydra.run.dir={run}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["seed"] == 5 and summary["episodes"] == 5
    assert train([*base, "seed=5", "algo.episodes=5", f"hydra.run.dir={ref}"]).returncode == 0
    assert without_wall(rows(run / "episodes.csv")) == without_wall(rows(ref / "episodes.csv"))
    config = (run / "config.yaml").read_text()
    assert "episodes: 5" in config and "seed: 5" in config
    last = json.loads((run / "invocations.jsonl").read_text().splitlines()[-1])
    assert last["resume"] and last["from_episode"] == 3
    assert last["changed"] == {"algo.episodes": [3, 5]}
    assert (run / "logs" / "scalars" / "return.csv").read_text().count("\n") == 5


def test_resume_auto_decides_per_folder(tmp_path):
    """resume=auto (what reproduce.py passes to every job) through runfolder.start_run, in
    process with the config train.py composes: an empty folder starts afresh; a started
    run (config.yaml, no checkpoint yet) resumes from its start; a finished one (its
    summary.json) is RunDone carrying that summary, and nothing in it is written; a run
    made with another config is refused naming the key; resume=maybe is refused. (The
    end-to-end sweep through train.py: the slow test below.)"""
    from hydra import compose, initialize_config_module

    from cpgrl.config import TrainRunConfig, register_configs
    from cpgrl.recipes import train as recipe
    from cpgrl.recipes.runfolder import RunDone, RunError, finish, save_config, start_run

    def start(out, *extra):  # (resume as decided: start_run sets it in the given config,
        dcfg = compose("train", overrides=[*TINY, *extra])  # the checkpoint or None, changes)
        _, _, saved, changed = start_run(out, dcfg, TrainRunConfig, recipe.METHOD, recipe.RESUMABLE)
        return dcfg.resume, saved, changed

    register_configs()
    with initialize_config_module(version_base="1.3", config_module="cpgrl.conf"):
        assert start(tmp_path / "empty", "resume=auto") == (False, None, {})
        started = tmp_path / "started"
        started.mkdir()
        save_config(started, compose("train", overrides=TINY))
        assert start(started, "resume=auto") == (True, None, {})
        done = tmp_path / "done"
        done.mkdir()
        save_config(done, compose("train", overrides=TINY))
        finish(done, {"episodes": 4, "walked": False})
        before = {p.name: p.read_bytes() for p in done.iterdir()}
        with pytest.raises(RunDone) as err:
            start(done, "resume=auto")
        assert err.value.summary == {"episodes": 4, "walked": False}
        assert {p.name: p.read_bytes() for p in done.iterdir()} == before
        other = tmp_path / "other"
        other.mkdir()
        save_config(other, compose("train", overrides=[*TINY, "algo.gamma=0.9"]))
        with pytest.raises(RunError, match=r"algo.gamma \(0.9 in the run, 0.985 now\)"):
            start(other, "resume=auto")
        with pytest.raises(RunError, match="resume must be true, false or auto"):
            start(tmp_path / "bad", "resume=maybe")


def test_resume_auto_finishes_a_sweep_interrupted_part_way(tmp_path):
    """A two-seed multirun whose seed 0 finished and whose seed 1 never started, run again
    with resume=auto (what reproduce.py passes): seed 0's run is left as it is (its files
    unchanged), seed 1's is started and equals a plain run of seed 1; without it the same
    command is refused; a third time nothing changes; a run made with another config is
    refused; resume=maybe is refused by name."""
    sweep, ref = tmp_path / "sweep", tmp_path / "ref"
    assert train([*TINY, "seed=0", f"hydra.run.dir={sweep}/seed0"]).returncode == 0
    before = {
        p: p.read_bytes() for p in (sweep / "seed0").iterdir() if p.is_file() and p.suffix != ".log"
    }
    multi = ["-m", *TINY, "seed=0,1", f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=seed${seed}"]
    refused = train(multi)
    assert refused.returncode != 0 and "already holds a run" in refused.stderr
    proc = train([*multi, "resume=auto"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert {p: p.read_bytes() for p in before} == before  # finished: left as it is
    inv1 = [json.loads(x) for x in (sweep / "seed1" / "invocations.jsonl").read_text().splitlines()]
    assert [i["resume"] for i in inv1] == [False]
    assert train([*TINY, "seed=1", f"hydra.run.dir={ref}"]).returncode == 0
    assert without_wall(rows(sweep / "seed1" / "episodes.csv")) == without_wall(
        rows(ref / "episodes.csv")
    )
    # again: both runs are finished, so nothing runs (no invocation recorded, no checkpoint
    # rotated) and each job prints its summary.json as its last line
    files = {p: p.read_bytes() for p in sweep.glob("seed*/*") if p.is_file() and p.suffix != ".log"}
    again = train([*multi, "resume=auto"])
    assert again.returncode == 0, again.stderr[-3000:]
    assert {p: p.read_bytes() for p in files} == files
    printed = [json.loads(x) for x in again.stdout.splitlines() if x.startswith("{")]
    assert printed == [
        json.loads((sweep / f"seed{i}" / "summary.json").read_text()) for i in (0, 1)
    ]
    # a run made with another config than the command composes (a key not on its command
    # line) is not resumed by auto
    other = tmp_path / "other"
    assert train([*TINY, "algo.gamma=0.9", f"hydra.run.dir={other}"]).returncode == 0
    refused = train([*TINY, "resume=auto", f"hydra.run.dir={other}"])
    assert refused.returncode != 0 and "algo.gamma (0.9 in the run, 0.985 now)" in refused.stderr
    bad = train([*TINY, "resume=maybe", f"hydra.run.dir={tmp_path / 'bad'}"])
    assert bad.returncode != 0 and "resume must be true, false or auto" in bad.stderr


def test_resume_refuses_changed_keys_and_changes_nothing(tmp_path):
    assert train([*TINY, "algo.episodes=2", f"hydra.run.dir={tmp_path}"]).returncode == 0
    before = snapshot(tmp_path)
    proc = train(["resume=true", "algo.update.lr=0.5", "algo.update.optimizer=sgd",
                  "critic.ngnet.max_units=7", f"hydra.run.dir={tmp_path}"])  # fmt: skip
    assert proc.returncode != 0
    msg = proc.stderr.strip().splitlines()[-1]
    assert "algo.update.lr (0.03 in the run, 0.5 given)" in msg
    assert "algo.update.optimizer ('adam' in the run, 'sgd' given)" in msg
    assert "critic.ngnet.max_units (100 in the run, 7 given)" in msg
    assert "Traceback" not in proc.stderr
    assert snapshot(tmp_path) == before  # config.yaml, logs, checkpoint: untouched


def test_a_fresh_run_refuses_a_folder_that_holds_a_run(tmp_path):
    assert train([*TINY, "algo.episodes=2", f"hydra.run.dir={tmp_path}"]).returncode == 0
    before = snapshot(tmp_path)
    proc = train([*TINY, "algo.episodes=2", f"hydra.run.dir={tmp_path}"])
    assert proc.returncode != 0 and "already holds a run" in proc.stderr
    assert "resume=true" in proc.stderr
    assert snapshot(tmp_path) == before


def test_a_kill_before_the_first_checkpoint_resumes_from_the_start(tmp_path):
    """SIGKILL after the third episode of a run that checkpoints every 50 (so before
    any checkpoint), then the README's resume command: every episode once, the same
    log as an uninterrupted run, and torchrl's scalar logs not appended twice."""
    import os

    args = [*TINY, "algo.episodes=5", "algo.checkpoint_every=50"]
    env = {**os.environ, "CPGRL_FAULT": "episode:3"}
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train.py"), *args,
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=env)  # fmt: skip
    assert proc.returncode == -9  # killed
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
    assert len(rows(tmp_path / "run" / "episodes.csv")) == 3
    proc = train(["resume=true", f"hydra.run.dir={tmp_path / 'run'}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert train([*args, f"hydra.run.dir={tmp_path / 'ref'}"]).returncode == 0
    got = rows(tmp_path / "run" / "episodes.csv")
    assert [int(r["episode"]) for r in got] == list(range(5))
    assert without_wall(got) == without_wall(rows(tmp_path / "ref" / "episodes.csv"))
    steps = [line.split(",")[0] for line in
             (tmp_path / "run" / "logs" / "scalars" / "return.csv").read_text().split()]  # fmt: skip
    assert steps == ["0", "1", "2", "3", "4"]


def test_a_corrupt_checkpoint_falls_back_to_the_previous_one(tmp_path):
    """A damaged checkpoint.pt: the resume takes checkpoint.prev.pt (a warning says so)
    and still ends as the uninterrupted run; with both damaged, one line says which file
    and what to do."""
    args = [*TINY, "algo.episodes=4", "algo.checkpoint_every=1"]
    run = tmp_path / "run"
    assert train([*args, "algo.episodes=3", f"hydra.run.dir={run}"]).returncode == 0
    ck = run / "checkpoint.pt"
    ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])  # truncated
    proc = train(["resume=true", "algo.episodes=4", f"hydra.run.dir={run}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "earlier checkpoint checkpoint.prev.pt" in proc.stdout + proc.stderr
    assert train([*args, f"hydra.run.dir={tmp_path / 'ref'}"]).returncode == 0
    assert without_wall(rows(run / "episodes.csv")) == without_wall(
        rows(tmp_path / "ref" / "episodes.csv")
    )
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        (run / name).write_bytes(b"not a checkpoint")
    proc = train(["resume=true", f"hydra.run.dir={run}"])
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert "checkpoint.pt is unreadable" in last and "start the run again" in last
    assert "Traceback" not in proc.stderr


BAD = [
    ("algo.checkpoint_every=0", "algo.checkpoint_every"), ("algo.eval_every=0", "algo.eval_every"),
    ("algo.episodes=0", "algo.episodes"), ("algo.nstep=0", "algo.nstep"),
    ("env.perturbations=[{kind:push,duration_s:0}]", "env.perturbations[].duration_s"),
    ("env.init_noise=-0.1", "env.init_noise"), ("algo.episode_s_after_walk=-1", "algo.episode_s_after_walk"),
    ("+algo.bogus=3", "algo.bogus"), ("video.format=avi", "video.format"),
    ("cpg.tau_distal=1e-5", "cpg.tau_distal"),
]  # fmt: skip


@pytest.mark.parametrize(
    "override,key", [b for b in BAD if b[1] in ("env.perturbations[].duration_s", "algo.bogus")]
)
def test_bad_values_are_refused_before_any_work(tmp_path, override, key):
    """From the command line: the last line of stderr names the key, nothing is written
    (a value checked deep in the config, and an unknown key)."""
    proc = train([*TINY, override, f"hydra.run.dir={tmp_path}"])
    assert proc.returncode != 0 and key in proc.stderr.strip().splitlines()[-1]
    assert not any((tmp_path / n).exists() for n in ("config.yaml", "episodes.csv", "logs"))


def test_every_bad_value_is_refused_by_the_runs_first_step(tmp_path):
    """Each bad value of BAD, composed as train.py's @hydra.main composes it (Hydra's
    compose API, in process: no interpreter start per case), is refused with an error
    naming its key by Hydra's composition or by runfolder.start_run, the first thing
    train.py's run() does, before it writes anything of the run (its folder holds only
    the start's lock); the good config starts."""
    from hydra import compose, initialize_config_module

    from cpgrl.config import TrainRunConfig, register_configs
    from cpgrl.recipes import train as recipe
    from cpgrl.recipes.runfolder import RunError, start_run

    register_configs()
    with initialize_config_module(version_base="1.3", config_module="cpgrl.conf"):
        for override, key in BAD:
            out = tmp_path / key
            out.mkdir()
            with pytest.raises(Exception) as err:
                dcfg = compose("train", overrides=[*TINY, override])
                start_run(out, dcfg, TrainRunConfig, recipe.METHOD, recipe.RESUMABLE)
            assert err.type is RunError or "Could not override" in str(err.value), override
            assert key in str(err.value).replace("[0]", "[]"), (override, str(err.value))
            assert not any((out / n).exists() for n in ("config.yaml", "episodes.csv", "logs"))
        ok = compose("train", overrides=TINY)
        cfg = start_run(tmp_path / "ok", ok, TrainRunConfig, recipe.METHOD, recipe.RESUMABLE)[0]
    assert cfg.algo.episodes == 4  # the oracle: the good config does start


def test_from_taga_gains_the_first_walk_test_passes(tmp_path):
    """Taga's gains walk: the first walk test passes and first_walk/ is drawn."""
    args = ["actor.preset=taga", "algo.episodes=2", "algo.eval_every=1", "env.episode_s=0.5",
            "critic=ngnet_reduced", "video.enabled=false", "evaluation.long_s=20",
            "evaluation.push_impulses_ns=[20]", "criterion.duration_s=3", "criterion.window_s=2",
            "criterion.min_touchdowns=1", "criterion.min_stance=0",  # (a 2 s window of the transient)
            "protocol.push_after_s=1", "protocol.selection.starts=1", "protocol.selection.phases=1",
            f"hydra.run.dir={tmp_path}"]  # fmt: skip
    proc = train(args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["walked"] and summary["episodes_to_walk"] == 1
    assert 1.2 < summary["first_walk"]["speed_mps"] < 1.45
    assert (tmp_path / "first_walk" / "gait.png").stat().st_size > 0
    # walk.py replays each controller on the run's own system: its metrics to the bit
    for which in ("first_walk", "final"):
        replay = tmp_path / f"replay_{which}"
        proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "walk.py"),
                               f"from_run={tmp_path}", f"controller={which}", "video.enabled=false",
                               f"hydra.run.dir={replay}"], capture_output=True, text=True, cwd=ROOT)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert (replay / "metrics.json").read_text() == (
            tmp_path / which / "metrics.json"
        ).read_text()


def test_progress_off_a_terminal_is_plain_periodic_lines():
    """In a sweep's log (not a tty) the bar is one line per period, never a carriage
    return; the last line reports the end."""
    import io

    from cpgrl.recipes.runfolder import Progress

    out = io.StringIO()
    bar = Progress(total=3, desc="episodes", every_s=0.0, stream=out)
    for k in range(3):
        bar.set_postfix_str(f"R={k}")
        bar.update(1)
    bar.close()
    assert "\r" not in out.getvalue()
    assert out.getvalue().splitlines() == ["episodes 1/3 R=0", "episodes 2/3 R=1",
                                           "episodes 3/3 R=2", "episodes 3/3 R=2"]  # fmt: skip
    quiet = io.StringIO()
    bar = Progress(total=100, every_s=3600.0, stream=quiet)
    bar.update(50)
    assert quiet.getvalue() == ""  # within the period: nothing


def _returns(folder: Path) -> list[float]:
    return [float(r["return"]) for r in rows(folder / "episodes.csv")]


def test_tensorboard_logger_writes_the_episode_scalars(tmp_path):
    pytest.importorskip("tensorboard", reason="pip install tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    proc = train([*TINY, "algo.episodes=5", "logger=tensorboard", f"hydra.run.dir={tmp_path}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    acc = EventAccumulator(str(tmp_path / "logs"))
    acc.Reload()
    got = [(e.step, e.value) for e in acc.Scalars("return")]
    want = list(enumerate(_returns(tmp_path)))
    assert [s for s, _ in got] == [s for s, _ in want]
    assert [v for _, v in got] == pytest.approx([v for _, v in want], rel=1e-6)  # float32


def test_wandb_offline_logger_writes_the_episode_scalars(tmp_path):
    """Offline (no network): every episode's return, as episodes.csv has it, is in the
    run's transaction log."""
    pytest.importorskip("wandb", reason="pip install wandb")
    proc = train([*TINY, "algo.episodes=5", "logger=wandb", f"hydra.run.dir={tmp_path}"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    (log_file,) = (tmp_path / "wandb").glob("offline-run-*/run-*.wandb")
    data = log_file.read_bytes()
    returns = [r["return"] for r in rows(tmp_path / "episodes.csv")]
    assert len(returns) == 5 and all(v.encode() in data for v in returns)


def test_an_unknown_logger_is_refused(tmp_path):
    proc = train([*TINY, "logger.backend=neptune", f"hydra.run.dir={tmp_path}"])
    assert proc.returncode != 0 and "logger.backend" in proc.stderr
    assert not (tmp_path / "episodes.csv").exists()


def test_the_cluster_path_runs_through_submitit_locally(tmp_path):
    """The SLURM preset's launcher (submitit), with its local executor: each job pickled,
    run in its own process and folder, and gathered by summarize.py over the sweep."""
    pytest.importorskip(
        "hydra_plugins.hydra_submitit_launcher", reason='pip install -e ".[sweeps]"'
    )
    proc = train(["-m", "+sweep=submitit_local", "seed=0,1", *TINY, "algo.episodes=2",
                  f"hydra.sweep.dir={tmp_path}"], timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    seeds = sorted(json.loads(p.read_text())["seed"] for p in tmp_path.glob("*/summary.json"))
    assert seeds == [0, 1]
    assert list(tmp_path.glob(".submitit/*")), "submitit wrote no job folders"
    out = subprocess.run([sys.executable, str(ROOT / "experiments" / "summarize.py"), str(tmp_path)],
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert json.loads(out.strip().splitlines()[-1])["runs"] == 2


def test_a_second_process_in_a_running_runs_folder_is_refused(tmp_path):
    """A resume started while the run still runs (the run's own process holds the
    folder's lock) is refused by name and changes nothing; once the holder is gone (here
    killed with SIGKILL) the same resume goes ahead."""
    import time

    from conftest import folder_held

    out = tmp_path / "run"
    with folder_held(out) as holder:
        # (train.log is Hydra's job log: it records the refused attempt)
        before = sorted(p.name for p in out.iterdir() if p.name != "train.log")
        proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train.py"), "algo.episodes=2",
                               f"hydra.run.dir={out}"], capture_output=True, text=True)  # fmt: skip
        assert proc.returncode != 0
        assert f"is in use by a running process (pid {holder.pid})" in proc.stderr
        assert sorted(p.name for p in out.iterdir() if p.name != "train.log") == before
    time.sleep(0.1)
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "train.py"), "algo.episodes=2",
                           "env.backend=native", f"hydra.run.dir={out}"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "summary.json").is_file()


def test_a_run_saved_before_a_key_existed_resumes(tmp_path):
    """A run folder written before cpgrl added a key to a group (its config.yaml lacks
    algo.step_after_walk): resuming with the same group override continues it (the run
    keeps the key's default); a real change of the new key is still refused."""
    from omegaconf import OmegaConf

    from cpgrl.recipes.runfolder import RunError, resumed_config

    (tmp_path / "config.yaml").write_text(
        "algo:\n  update:\n    kind: natural\n  episodes: 3000\nseed: 6\n"
    )
    current = OmegaConf.create({"algo": {"update": {"kind": "natural"}, "episodes": 3000,
                                         "step_after_walk": 1.0}, "seed": 6})  # fmt: skip
    cfg, changed = resumed_config(tmp_path, current, ("algo.episodes",), ["algo=cpg_nac", "seed=6"])
    assert changed == {} and OmegaConf.select(cfg, "algo.step_after_walk") is None
    current.algo.step_after_walk = 0.3
    with pytest.raises(RunError, match="algo.step_after_walk"):
        resumed_config(tmp_path, current, ("algo.episodes",), ["algo.step_after_walk=0.3"])
    with pytest.raises(RunError, match="differ from it: algo "):  # the group itself changed
        current.algo.update = {"kind": "dq_du"}
        resumed_config(tmp_path, current, ("algo.episodes",), ["algo=cpg_actor_critic"])
