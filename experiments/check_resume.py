"""Kill a training run with SIGKILL mid-way, resume it, and compare its episode log with
an uninterrupted run of the same seed.

    python experiments/check_resume.py [--episodes 40] [--kill-after 23] [--out /tmp/cpgrl_resume]

Prints one JSON line: episodes logged at the kill, the checkpoint's episode, whether the
resumed log has every episode once, and whether it equals the uninterrupted log (all
columns but wall_s).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch

TRAIN = str(Path(__file__).resolve().parent / "train.py")


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--kill-after", type=int, default=23)
    ap.add_argument("--out", default="/tmp/cpgrl_resume")
    args = ap.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    common = [f"algo.episodes={args.episodes}", "algo.checkpoint_every=5", "algo.eval_every=1000",
              "env.episode_s=1.0", "critic=ngnet_reduced", "video.enabled=false",
              "final_eval.duration_s=1", "final_eval.push_impulses_ns=[20]", "criterion.duration_s=1",
              "criterion.window_s=0.5", "seed=7"]  # fmt: skip
    run = lambda d, *extra, **kw: subprocess.Popen(  # noqa: E731
        [sys.executable, TRAIN, *common, *extra, f"hydra.run.dir={d}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)  # fmt: skip
    run(out / "full").wait()
    proc = run(out / "killed")
    log = out / "killed" / "episodes.csv"
    while proc.poll() is None:
        if log.is_file() and len(log.read_text().splitlines()) - 1 >= args.kill_after:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.05)
    proc.wait()
    logged = len(log.read_text().splitlines()) - 1
    ckpt = torch.load(out / "killed" / "checkpoint.pt", weights_only=False)["state"]["episode"]
    run(out / "killed", "resume=true").wait()
    a, b = rows(out / "full" / "episodes.csv"), rows(out / "killed" / "episodes.csv")
    print(json.dumps({
        "episodes_logged_at_kill": logged,
        "checkpoint_episode": ckpt,
        "every_episode_once": [int(r["episode"]) for r in b] == list(range(args.episodes)),
        "identical_to_uninterrupted": a == b,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
