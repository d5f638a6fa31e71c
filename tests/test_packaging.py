"""The package outside the source checkout: a wheel (not editable) holds the recipes and
their configs; installed into a fresh venv, its console script trains from an empty folder."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build_wheel(tmp_path: Path) -> tuple[Path, list[str]]:
    """The wheel of a copy of the tracked sources (the build writes build/ and
    *.egg-info/ beside them), and the tracked files."""
    wheels, src = tmp_path / "wheels", tmp_path / "src"
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()  # fmt: skip
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(wheels), str(src)], check=True, capture_output=True, timeout=300)  # fmt: skip
    (wheel,) = wheels.glob("cpgrl-*.whl")
    return wheel, files


def test_the_wheel_holds_every_file_of_the_package_and_the_console_scripts(tmp_path):
    """Every tracked file of the package is in the wheel (cpgrl/'s modules, conf/ as
    cpgrl/conf, urdf/ as cpgrl/urdf: pyproject's package-dir), and the console scripts
    point at the recipes: what an installed cpgrl needs (CI installs editable; the slow
    test below trains from the wheel)."""
    wheel, files = build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        scripts = z.read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "cpgrl-train = cpgrl.recipes.train:main" in scripts
    package = [f if f.startswith("cpgrl/") else f"cpgrl/{f}" for f in files
               if f.split("/")[0] in ("cpgrl", "conf", "urdf") and (ROOT / f).is_file()]  # fmt: skip
    assert "cpgrl/conf/algo/advantage_gains.yaml" in package
    assert not set(package) - set(names), sorted(set(package) - set(names))


def test_the_wheel_in_a_fresh_venv_trains_from_an_empty_folder_by_its_console_script(tmp_path):
    wheel, _ = build_wheel(tmp_path)
    # pip install <wheel> into a fresh venv (not editable). The dependencies come from this
    # environment's site-packages through a .pth file (no network here); a .pth file's own
    # directory entries are not site dirs, so this checkout's editable install stays out.
    venv = tmp_path / "venv"
    subprocess.run(
        [sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120
    )
    vpy = venv / "bin" / "python"
    vsite = Path(subprocess.run([str(vpy), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                capture_output=True, text=True, check=True).stdout.strip())  # fmt: skip
    deps = [p for p in sys.path if p.endswith("site-packages")]
    (vsite / "_deps_from_parent.pth").write_text("\n".join(deps) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(vpy), "install", "-q", "--no-deps",
                    "--no-index", str(wheel)], check=True, capture_output=True, timeout=300)  # fmt: skip
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(vpy), "-c", "import cpgrl; print(cpgrl.__file__)"], cwd=empty,
                           env=env, capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert where.startswith(str(vsite)), where  # the installed copy, not the checkout
    proc = subprocess.run([str(venv / "bin" / "cpgrl-train"), "algo.episodes=3", "env.episode_s=0.3",
                           "video.enabled=false", "evaluation.long_s=1", "evaluation.push_impulses_ns=[20]",
                           "criterion.duration_s=1", "criterion.window_s=0.5"],
                          cwd=empty, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    (summary,) = (empty / "outputs" / "train").glob("*/summary.json")
    assert json.loads(summary.read_text())["episodes"] == 3
