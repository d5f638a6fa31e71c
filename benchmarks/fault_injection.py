"""Kill a training run with SIGKILL again and again, resume it each time with the
README's resume command exactly, and compare the result with an uninterrupted run.

    python benchmarks/fault_injection.py [--kills 20] [--episodes 120] [--seed 0] [--out DIR]

The kills come at random moments of the run (uniform over the time it has left), and
some at chosen points: between writing a checkpoint and moving it into place
(``CPGRL_FAULT=checkpoint_write:n``, see ``experiments/runfolder.py``), at the start of
the final evaluation, and part-way through it. After every kill the script checks that
the process really died of the signal (a kill that came after the run had finished is
reported as missed), then runs ``python experiments/train.py resume=true
hydra.run.dir=<run>`` with nothing else on the command line. At the end every episode
must appear exactly once in episodes.csv and in torchrl's scalar logs, and every column
but wall_s (and summary.json but its wall_s) must equal the uninterrupted run's.
The last stdout line is the JSON report (also written to ``<out>/fault_injection.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRAIN = str(ROOT / "experiments" / "train.py")


def settings(episodes: int, seed: int) -> list[str]:
    return [f"algo.episodes={episodes}", "algo.checkpoint_every=5", "algo.eval_every=20",
            "env.episode_s=1.0", "video.enabled=false", "evaluation.long_s=3",
            "evaluation.push_impulses_ns=[20]", "criterion.duration_s=3",
            "criterion.window_s=2", "criterion.min_touchdowns=1", f"seed={seed}"]  # fmt: skip


def launch(run: Path, args: list[str], fault: str | None = None) -> subprocess.Popen:
    env = dict(os.environ)
    env.pop("CPGRL_FAULT", None)
    if fault:
        env["CPGRL_FAULT"] = fault
    return subprocess.Popen([sys.executable, TRAIN, *args, f"hydra.run.dir={run}"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)  # fmt: skip


def episode_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def without(row: dict, *keys) -> dict:
    return {k: v for k, v in row.items() if k not in keys}


def wait_for(pred, proc: subprocess.Popen, timeout: float = 600.0) -> bool:
    """Poll ``pred`` until true (True) or the process ends first (False)."""
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.02)
    return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--episodes", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0, help="the script's own randomness")
    ap.add_argument("--out", default="/tmp/cpgrl_fault_injection")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    cmd = settings(args.episodes, seed=7)

    # --- the uninterrupted run, and how long it takes
    t0 = time.monotonic()
    ref = launch(out / "reference", cmd)
    _, err = ref.communicate()
    if ref.returncode != 0:
        raise SystemExit(f"the reference run failed:\n{err.decode()[-2000:]}")
    ref_wall = time.monotonic() - t0

    # --- the run that is killed. Random moments: points of the run's progress (a number
    # of logged episodes, drawn uniformly, sorted), each hit with a delay of up to 0.3 s,
    # so that kills land inside episodes, walk tests and checkpoint writes alike;
    # between them, resumes that die at their first checkpoint write; at the end, kills
    # at the start of the final evaluation and part-way through it.
    n_points = max(0, min(3, args.kills // 4))
    n_random = args.kills - 3 * n_points
    plan = [("random", t) for t in sorted(rng.uniform(1, args.episodes) for _ in range(n_random))]
    for _ in range(n_points):
        plan.insert(rng.randint(0, len(plan)), ("checkpoint_write", None))
    plan += [("final_eval_start", None)] * n_points + [("final_eval_mid", None)] * n_points
    run = out / "killed"
    log = run / "episodes.csv"
    kills = {k: 0 for k in ("random", "checkpoint_write", "final_eval_start", "final_eval_mid")}
    missed, resumes, failures, moments = 0, 0, [], []
    first = True
    while plan:
        kind, target = plan[0]
        fault = {"checkpoint_write": "checkpoint_write:1", "final_eval_start": "final_eval:1"}.get(
            kind
        )
        if kind == "final_eval_mid":
            (run / "learning_curves.png").unlink(missing_ok=True)
        proc = launch(run, cmd if first else ["resume=true"], fault)
        resumes += not first
        first = False
        if kind == "random":
            if wait_for(lambda target=target: len(episode_rows(log)) >= target, proc):
                time.sleep(rng.uniform(0.0, 0.3))
                if proc.poll() is None:
                    os.kill(proc.pid, signal.SIGKILL)
        elif kind == "final_eval_mid":
            if wait_for(lambda: (run / "learning_curves.png").is_file(), proc):
                time.sleep(rng.uniform(0.0, 1.5))
                if proc.poll() is None:
                    os.kill(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        if proc.returncode == -signal.SIGKILL:
            kills[kind] += 1
            moments.append([kind, len(episode_rows(log))])
            plan.pop(0)
        elif proc.returncode == 0:
            missed += 1  # the run ended before this kill: it cannot be tried again
            plan.pop(0)
            first = True  # (the run is complete; a later launch would be refused)
            break
        else:
            failures.append(err.decode()[-1500:])
            break
    if not failures and not (run / "summary.json").is_file():  # the last resume, to the end
        proc = launch(run, ["resume=true"])
        resumes += 1
        _, err = proc.communicate()
        if proc.returncode != 0:
            failures.append(err.decode()[-1500:])

    # --- compare with the uninterrupted run
    got, want = episode_rows(log), episode_rows(out / "reference" / "episodes.csv")
    got_eps = [int(r["episode"]) for r in got]
    want_eps = list(range(args.episodes))
    scalars_once = True
    for f in (run / "logs" / "scalars").glob("*.csv"):
        steps = [line.split(",")[0] for line in f.read_text().split()]
        ref_steps = [line.split(",")[0] for line in
                     (out / "reference" / "logs" / "scalars" / f.name).read_text().split()]  # fmt: skip
        scalars_once &= steps == ref_steps
    summary_same = False
    if (run / "summary.json").is_file():
        a = json.loads((run / "summary.json").read_text())
        b = json.loads((out / "reference" / "summary.json").read_text())
        summary_same = without(a, "wall_s", "run_dir") == without(b, "wall_s", "run_dir")
    report = {
        "kills": sum(kills.values()),
        "kills_by_kind": kills,
        "kills_missed": missed,
        "kill_moments": moments,
        "resumes": resumes,
        "resume_failures": len(failures),
        "episodes": args.episodes,
        "every_episode_once": got_eps == want_eps,
        "lost_episodes": len(set(want_eps) - set(got_eps)),
        "duplicated_episodes": len(got_eps) - len(set(got_eps)),
        "scalar_logs_every_step_once": scalars_once,
        "identical": [without(r, "wall_s") for r in got] == [without(r, "wall_s") for r in want],
        "summary_identical": summary_same,
        "reference_wall_s": round(ref_wall, 1),
    }
    if failures:
        report["first_failure"] = failures[0]
    (out / "fault_injection.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report))


if __name__ == "__main__":
    main()
