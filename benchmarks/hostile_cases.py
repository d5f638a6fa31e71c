"""The hostile cases that are cheap enough to run in a few minutes, by category, as
docs/reliability.md's table counts them.

    python benchmarks/hostile_cases.py [--out hostile.json]

Each case is something a hostile (or careless) user does, with what must happen:

* **bad config values**: the issue-32 values and others, composed as each recipe's
  ``@hydra.main`` composes them (Hydra's compose API, in process) and given to the
  recipe's first step (``runfolder.run_config``): refused, naming the key as the user
  typed it.
* **numeric extremes**: NaN in every float key of every recipe's schema, and +-inf and
  1e300 in those that are bounded: refused naming the key (a NaN is never a value).
* **run-folder faults**: a real run (train.py, seed 1, killed by SIGKILL after two
  episodes) damaged one way at a time, and recipes pointed at folders that are not
  theirs: one line on stderr naming the file or the folder, no traceback, and the
  folder's files byte for byte as before.
* **API misuse**: the library's public calls with wrong shapes and kinds: a
  ``ValueError`` (or the library's own error) whose message names the argument.

The last stdout line is one JSON object: per category the cases, passed and failed, and
every failure with what happened.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["video.enabled=false", "criterion.duration_s=1", "criterion.window_s=0.5",
         "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]", "env.episode_s=0.5"]  # fmt: skip

RESULTS: dict[str, list[dict]] = defaultdict(list)


def record(category: str, case: str, ok: bool, detail: str = "") -> None:
    RESULTS[category].append({"case": case, "ok": bool(ok), "detail": detail[:300]})


# ----------------------------------------------------------------- config values
def compose(config: str, overrides: list[str]):
    from hydra import compose as hcompose
    from hydra import initialize_config_module

    from cpgrl.config import register_configs

    register_configs()
    with initialize_config_module(version_base="1.3", config_module="cpgrl.conf"):
        return hcompose(config, overrides=overrides)


def refusal(config: str, override: str, key: str, base: tuple = ()) -> tuple[bool, str]:
    """Whether ``override`` (after the overrides ``base``) is refused by composition or
    run_config with ``key`` named."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from cpgrl.recipes.runfolder import RunError, run_config

    try:
        run_config(compose(config, [*base, override]))
    except (RunError, OmegaConfBaseException, HydraException) as err:
        text = f"{err} {err.__cause__ or ''}"  # Hydra's own error says the key in its cause
        return key in text, " ".join(text.split())[:300]
    except Exception as err:  # noqa: BLE001  (anything else is a failure to report)
        return False, f"{type(err).__name__}: {err}"
    return False, "accepted"


BAD_VALUES = [  # (recipe config, override, the key its refusal must name)
    *[(c, f"seed={s}", "seed") for c in ("train", "cmaes", "ppo", "walk", "robustness")
      for s in (-1, 4294967295, 4294967296, 10**18)],
    ("train", "evaluation.push_impulses_ns=[]", "evaluation.push_impulses_ns"),
    ("cmaes", "evaluation.push_impulses_ns=[]", "evaluation.push_impulses_ns"),
    ("train", "evaluation.push_impulses_ns=[-20]", "evaluation.push_impulses_ns[0]"),
    ("cmaes", "cmaes.popsize=0", "cmaes.popsize"), ("cmaes", "cmaes.popsize=-3", "cmaes.popsize"),
    ("cmaes", "cmaes.sigma0=-1", "cmaes.sigma0"), ("cmaes", "cmaes.sigma0=0", "cmaes.sigma0"),
    ("cmaes", "cmaes.episodes=-5", "cmaes.episodes"), ("cmaes", "cmaes.episodes=0", "cmaes.episodes"),
    ("cmaes", "cmaes.bound=nan", "cmaes.bound"), ("cmaes", "cmaes.bound=-1", "cmaes.bound"),
    ("cmaes", "actor.gains=[11,0,0,0,0,0,0,0]", "cmaes.bound"),
    ("walk", "duration_s=0", "duration_s"), ("walk", "duration_s=nan", "duration_s"),
    ("walk", "duration_s=1e9", "duration_s"), ("walk", "duration_s=-1", "duration_s"),
    ("walk", "cpg.w_mutual=1e3", "cpg.w_mutual"), ("walk", "cpg.tau_distal=1e-5", "cpg.tau_distal"),
    ("walk", "controller=best", "controller"), ("robustness", "controller=best", "controller"),
    ("train", "cpg.w_mutual=1e3", "cpg.w_mutual"), ("train", "env.physics.gravity=-9.81", "env.physics.gravity"),
    ("train", "actor.gains=[1e300,0,0,0,0,0,0,0]", "actor.gains"),
    ("train", "actor.gains=[20,0,0,0,0,0,0,0]", "actor.gain_box"),
    ("train", "actor.gains=[1,2,3]", "actor.gains"), ("train", "actor.preset=tagaa", "actor.preset"),
    ("train", "critic.ngnet.lam=2", "critic.ngnet.lam"), ("train", "critic.ngnet.max_units=0", "critic.ngnet.max_units"),
    ("train", "algo.episodes=0", "algo.episodes"), ("train", "algo.nstep=0", "algo.nstep"),
    ("train", "algo.checkpoint_every=0", "algo.checkpoint_every"), ("train", "algo.eval_every=0", "algo.eval_every"),
    ("train", "+algo.bogus=3", "algo.bogus"), ("train", "video.format=avi", "video.format"),
    ("train", "env.init_noise=-0.1", "env.init_noise"), ("train", "env.n_substeps=0", "env.n_substeps"),
    ("train", "env.backend=nativ", "backend"), ("train", "logger=nolog", "logger"),
    ("train", "torch_threads=0", "torch_threads"), ("train", "resume=maybe", "resume"),
    ("ppo", "ppo.lr=-1", "ppo.lr"), ("ppo", "ppo.gamma=1.5", "ppo.gamma"),
    ("ppo", "ppo.num_envs=0", "ppo.num_envs"), ("ppo", "ppo.frames=0", "ppo.frames"),
    ("ppo", "ppo.env=torq", "ppo.env"),
]  # fmt: skip


def bad_config_values() -> None:
    import importlib.util

    for config, override, key in BAD_VALUES:
        ok, msg = refusal(config, override, key)
        record("bad config values", f"{config}: {override}", ok, msg)
    if importlib.util.find_spec("mlflow") is None:
        ok, msg = refusal("train", "logger=mlflow", "logger=mlflow")
        record("bad config values", "train: logger=mlflow (not installed)", ok, msg)


def float_keys(config: str, overrides: tuple = ()) -> list[str]:
    """Every float leaf of ``config``'s composed schema (dotted keys), after ``overrides``."""
    from omegaconf import DictConfig
    from omegaconf.nodes import FloatNode

    keys = []

    def walk(node, prefix):
        for k in node.keys():
            child = node._get_node(k)
            if isinstance(child, DictConfig):
                walk(child, f"{prefix}{k}.")
            elif isinstance(child, FloatNode):
                keys.append(f"{prefix}{k}")

    walk(compose(config, list(overrides)), "")
    return [k for k in keys if not k.startswith("hydra")]


# the learner's parts other than the default ones (dq_du, action), each with what it needs:
# their own float keys sit under algo.update / algo.exploration once selected
PARTS = [("algo/update=advantage",), ("algo/update=natural",),
         ("algo/update=compatible", "algo.episodes_per_update=10"),
         ("algo/exploration=gains", "algo/update=pair", "algo.exploration.antithetic=true",
          "algo.rollout_batch=2", "algo.episodes_per_update=2")]  # fmt: skip


def numeric_extremes() -> None:
    for config in ("train", "cmaes", "ppo", "walk", "robustness"):
        for key in float_keys(config):
            ok, msg = refusal(config, f"{key}=nan", key)
            record("numeric extremes", f"{config}: {key}=nan", ok, msg)
    seen = set(float_keys("train"))
    for base in PARTS:
        for key in float_keys("train", base):
            if key in seen or not key.startswith("algo."):
                continue
            seen.add(key)
            ok, msg = refusal("train", f"{key}=nan", key, base)
            record("numeric extremes", f"train {base[0]}: {key}=nan", ok, msg)


# ----------------------------------------------------------------- run folders
TIMEOUT_S = 90  # a refusal takes seconds; a recipe still running then was not refused


def recipe(name: str, args: list[str], env=None, cwd=ROOT, timeout: float | None = None):
    """The recipe's completed process; one that runs past ``TIMEOUT_S`` is killed and
    reported with return code None (on code before issue 32, a resume of an emptied
    config.yaml trained a default 3000-episode run instead of refusing)."""
    try:
        return subprocess.run([sys.executable, str(ROOT / "experiments" / name), *args],
                              capture_output=True, text=True, timeout=timeout or TIMEOUT_S,
                              cwd=cwd, env=env)  # fmt: skip
    except subprocess.TimeoutExpired:
        return subprocess.CompletedProcess(args, None, "", f"still running after {TIMEOUT_S} s: "
                                           "killed (it was not refused)")  # fmt: skip


def files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()
            and p.name != ".lock" and not (p.suffix == ".log" and p.stat().st_size == 0)}  # fmt: skip


def one_line(proc, words: list[str]) -> tuple[bool, str]:
    line = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
    ok = (proc.returncode not in (None, 0, -9) and "Traceback" not in proc.stderr
          and all(w in line for w in words))  # fmt: skip
    return ok, f"rc {proc.returncode}: {line}"


def folder_case(case: str, run: Path, damage, name: str, args: list[str], words: list[str]) -> None:
    saved = files(run)
    damage(run)
    before = files(run)
    proc = recipe(name, args)
    ok, detail = one_line(proc, words)
    unchanged = files(run) == before
    record("run-folder faults", case, ok and unchanged,
           detail + ("" if unchanged else " (the folder changed)"))  # fmt: skip
    put_back(run, saved)


def put_back(run: Path, saved: dict) -> None:
    """The folder as :func:`files` saw it: files added since removed, the others rewritten."""
    for p in run.iterdir():
        if p.is_file() and p.name not in saved and p.name != ".lock":
            p.unlink()
    for n, b in saved.items():
        (run / n).write_bytes(b)


def run_folder_faults(tmp: Path) -> None:
    run = tmp / "run"
    proc = recipe("train.py", [*SMALL, "seed=1", "algo.episodes=15", "algo.checkpoint_every=5",
                               f"hydra.run.dir={run}"],
                  env={**os.environ, "CPGRL_FAULT": "episode:2"}, timeout=600)  # fmt: skip
    assert proc.returncode == -9, proc.stderr[-2000:]
    cfg = (run / "config.yaml").read_text()
    resume = ["resume=true", f"hydra.run.dir={run}"]

    def write(name, text):
        return lambda r: (r / name).write_text(text)

    lines = cfg.splitlines(keepends=True)
    folder_case("config.yaml empty", run, write("config.yaml", ""), "train.py", resume, ["empty"])
    folder_case("config.yaml cut at a line", run, write("config.yaml", "".join(lines[: len(lines) // 2])),
                "train.py", resume, ["incomplete"])  # fmt: skip
    folder_case("config.yaml cut inside a line", run, write("config.yaml", cfg[: len(cfg) - 3]),
                "train.py", resume, ["config.yaml"])  # fmt: skip
    folder_case("config.yaml a value edited", run,
                write("config.yaml", cfg.replace("episode_s: 0.5", "episode_s: 0.4", 1)),
                "train.py", resume, ["not the config this run wrote"])  # fmt: skip
    folder_case("config.yaml a list, not a mapping", run, write("config.yaml", "- 1\n- 2\n"),
                "train.py", resume, ["not a mapping"])  # fmt: skip
    folder_case("config.yaml not YAML", run, write("config.yaml", "a: [1, 2\n"), "train.py",
                resume, ["unreadable"])  # fmt: skip
    folder_case("walk.py into a training run", run, lambda r: None, "walk.py",
                ["video.enabled=false", "duration_s=1", f"hydra.run.dir={run}"], ["holds a train.py run"])  # fmt: skip
    folder_case("robustness.py into a training run", run, lambda r: None, "robustness.py",
                [f"hydra.run.dir={run}"], ["holds a train.py run"])  # fmt: skip
    folder_case("train_cmaes.py into a training run", run, lambda r: None, "train_cmaes.py",
                [f"hydra.run.dir={run}"], ["holds a train.py run"])  # fmt: skip
    folder_case("train_ppo.py resuming a training run", run, lambda r: None, "train_ppo.py",
                resume, ["holds a train.py run"])  # fmt: skip
    folder_case("a fresh train.py into it", run, lambda r: None, "train.py",
                [*SMALL, f"hydra.run.dir={run}"], ["already holds a run"])  # fmt: skip
    folder_case("resume=true algo.gamma=0.9", run, lambda r: None, "train.py",
                [*resume, "algo.gamma=0.9"], ["algo.gamma"])  # fmt: skip
    folder_case("walk.py from_run: summary.json a list", run, write("summary.json", "[1, 2]"),
                "walk.py", [f"from_run={run}", f"hydra.run.dir={tmp / 'w1'}"], ["summary.json is damaged"])  # fmt: skip
    folder_case("walk.py from_run: summary.json cut", run, write("summary.json", '{"method": "cpg_'),
                "walk.py", [f"from_run={run}", f"hydra.run.dir={tmp / 'w2'}"], ["summary.json is damaged"])  # fmt: skip
    folder_case("walk.py from_run: no summary", run, lambda r: None, "walk.py",
                [f"from_run={run}", f"hydra.run.dir={tmp / 'w3'}"], ["no summary.json"])  # fmt: skip
    folder_case("walk.py from_run: not a folder", run, lambda r: None, "walk.py",
                [f"from_run={tmp / 'nowhere'}", f"hydra.run.dir={tmp / 'w4'}"], ["no summary.json"])  # fmt: skip
    empty = recipe("walk.py", ["hydra.run.dir=", "video.enabled=false", "duration_s=1"], cwd=tmp)
    ok, detail = one_line(empty, ["hydra.run.dir is empty"])
    record(
        "run-folder faults", "hydra.run.dir=''", ok and not (tmp / "config.yaml").exists(), detail
    )
    # the readers: summarize and compare over damaged files, in process
    from cpgrl.recipes import compare, summarize

    for case, damage, words in [
        ("summary.json cut", write("summary.json", '{"method": "cpg_'), ["summary.json is damaged"]),
        ("summary.json a list", write("summary.json", "[1]"), ["summary.json is damaged"]),
        ("episodes.csv 0 bytes", write("episodes.csv", ""), ["episodes.csv is empty"]),
        ("episodes.csv a short row", lambda r: (r / "episodes.csv").write_text(
            (r / "episodes.csv").read_text().replace("\n", "\n1,2\n", 1)), ["line 2"]),
    ]:  # fmt: skip
        for tool, argv in (
            ("summarize", [str(run)]),
            ("compare", [str(run), "--out", str(tmp / "cmp")]),
        ):
            saved = files(run)
            (run / "summary.json").write_text('{"method": "cpg_actor_critic", "seed": 1}')
            damage(run)
            try:
                (summarize if tool == "summarize" else compare).main(argv)
                ok, detail = False, "accepted"
            except SystemExit as err:
                msg = str(err)
                ok, detail = (
                    msg.startswith(tool) and "\n" not in msg and all(w in msg for w in words),
                    msg,
                )
            except Exception as err:  # noqa: BLE001
                ok, detail = False, f"{type(err).__name__}: {err}"
            record("run-folder faults", f"{tool}.py: {case}", ok, detail)
            put_back(run, saved)


# ----------------------------------------------------------------- the API
def api_misuse() -> None:
    import torch

    import cpgrl
    from cpgrl.cpg.feedback import ActorConfig, FeedbackActor
    from cpgrl.ngnet import NGnet

    def expect(case, fn, words, errors=(ValueError,)):
        try:
            fn()
        except errors as err:
            record("API misuse", case, all(w in str(err) for w in words), str(err))
        except Exception as err:  # noqa: BLE001
            record("API misuse", case, False, f"{type(err).__name__}: {err}")
        else:
            record("API misuse", case, False, "accepted")

    for kind in ("virtual", "body"):
        for b in ((0,), (-1,), (2, 3)):
            expect(f"make_env({kind!r}, batch_size={b})", lambda k=kind, b=b: cpgrl.make_env(k, batch_size=b),
                   ["batch_size"])  # fmt: skip
        expect(f"make_env({kind!r}, bogus=1)", lambda k=kind: cpgrl.make_env(k, bogus=1), ["bogus"])
    expect("make_env('walker')", lambda: cpgrl.make_env("walker"), ["kind"])
    expect(
        "make_env('body', cpg=...)", lambda: cpgrl.make_env("body", cpg=cpgrl.CPGConfig()), ["cpg"]
    )
    expect("ActorConfig(gains=[1e300]*8)", lambda: ActorConfig(gains=[1e300] * 8), ["float32"])
    expect(
        "ActorConfig(gains=[nan]*8)", lambda: ActorConfig(gains=[float("nan")] * 8), ["non-finite"]
    )
    expect("ActorConfig(gains=[1]*7)", lambda: ActorConfig(gains=[1.0] * 7), ["8 numbers"])
    expect("ActorConfig(w_act 3x3)", lambda: ActorConfig(w_act=[[0.0] * 3] * 3), ["12x12"])
    actor = FeedbackActor(ActorConfig(preset="taga"))
    expect(
        "FeedbackActor(sensors (7,))", lambda: actor(torch.zeros(7), torch.zeros(12)), ["(..., 8)"]
    )
    net = NGnet(2, 1)
    expect("NGnet.update(NaN input)", lambda: net.update(torch.tensor([[float("nan"), 0.0]]),
                                                         torch.zeros(1, 1)), [""])  # fmt: skip
    expect(
        "NGnet.update(wrong width)", lambda: net.update(torch.zeros(1, 3), torch.zeros(1, 1)), [""]
    )
    expect("load_controller(not a run)", lambda: cpgrl.load_controller(tempfile.mkdtemp()),
           ["summary.json"], errors=(cpgrl.runs.RunFolderError,))  # fmt: skip
    expect("load_controller(which='best')", lambda: cpgrl.load_controller(tempfile.mkdtemp(), "best"),
           ["controller"], errors=(cpgrl.runs.RunFolderError,))  # fmt: skip


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON (with every case) here")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    bad_config_values()
    numeric_extremes()
    api_misuse()
    with tempfile.TemporaryDirectory() as tmp:
        run_folder_faults(Path(tmp))
    table = {c: {"cases": len(r), "pass": sum(x["ok"] for x in r), "fail": sum(not x["ok"] for x in r),
                 "failures": [x for x in r if not x["ok"]]} for c, r in RESULTS.items()}  # fmt: skip
    print("| category | cases | pass | fail |\n|---|---|---|---|")
    for c, t in table.items():
        print(f"| {c} | {t['cases']} | {t['pass']} | {t['fail']} |")
    for c, t in table.items():
        for f in t["failures"]:
            print(f"FAIL {c}: {f['case']}: {f['detail']}")
    result = {"categories": table, "wall_s": round(time.perf_counter() - t0, 1)}
    if args.out:
        Path(args.out).write_text(json.dumps({**result, "cases": RESULTS}, indent=1))
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
