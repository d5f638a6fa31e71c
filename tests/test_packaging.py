"""The package outside the source checkout: a wheel (not editable) holds the recipes and
their configs, and its console script trains from an empty folder."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_wheel_trains_from_an_empty_folder(tmp_path):
    wheels, src = tmp_path / "wheels", tmp_path / "src"
    # a copy of the tracked sources: the build writes build/ and *.egg-info/ beside them
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()  # fmt: skip
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(wheels), str(src)], check=True, capture_output=True, timeout=300)  # fmt: skip
    (wheel,) = wheels.glob("cpgrl-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        entry = next(n for n in names if n.endswith("entry_points.txt"))
        scripts = z.read(entry).decode()
        z.extractall(tmp_path / "site")
    assert "cpgrl-train = cpgrl.recipes.train:main" in scripts
    for name in ("cpgrl/conf/train.yaml", "cpgrl/conf/algo/cpg_actor_critic.yaml",
                 "cpgrl/urdf/taga_biped.urdf", "cpgrl/envs/physics/native.py"):  # fmt: skip
        assert name in names, name
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    where = subprocess.run([sys.executable, "-c", "import cpgrl; print(cpgrl.__file__)"], cwd=empty,
                           env=env, capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert where.startswith(str(tmp_path / "site"))  # the wheel's copy, not the checkout
    # what the console script runs (cpgrl-train = cpgrl.recipes.train:main)
    proc = subprocess.run([sys.executable, "-c", "from cpgrl.recipes.train import main; main()",
                           "algo.episodes=3", "env.episode_s=0.3", "video.enabled=false",
                           "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]",
                           "criterion.duration_s=1", "criterion.window_s=0.5"],
                          cwd=empty, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    (summary,) = (empty / "outputs" / "train").glob("*/summary.json")
    assert json.loads(summary.read_text())["episodes"] == 3
