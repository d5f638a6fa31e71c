"""The identity test (issue 31): the learner's cases of ``tests/identity.py`` (every
preset of ``conf/algo`` and the flags they leave at their defaults, a fixed seed, a small
budget, the real train.py recipe) reproduce, cell for cell, the episodes.csv and
summary.json of the golden folder ``tests/data/identity/`` (written by ``python
tests/identity.py OUT --golden``: the learner as parts reproduced the code before it;
the benchmark protocol of issue 33 moved the numbers on purpose and rewrote them in its
own commit); wall times and the run folder are the only cells left out. A change that
is meant to move a number rewrites the golden files in its own commit and says why.
``tests/data/legacy/`` holds the config.yaml files the code before the parts wrote."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from identity import CASES, GOLDEN, ROOT  # noqa: E402

LEGACY = ROOT / "tests" / "data" / "legacy"

UNTIMED = ("wall_s", "run_dir")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every case, in two processes side by side (half the cases each: the machine's
    two cores; each case seeds all it uses, so where it runs does not matter)."""
    out = tmp_path_factory.mktemp("identity")
    names = sorted(CASES)
    procs = [subprocess.Popen([sys.executable, str(ROOT / "tests" / "identity.py"), str(out),
                               *names[i::2]], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True, cwd=ROOT) for i in range(2)]  # fmt: skip
    for proc in procs:
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-3000:]
    return out


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("case", sorted(CASES))
def test_episodes_identical_to_golden(runs, case):
    golden, now = _rows(GOLDEN / case / "episodes.csv"), _rows(runs / case / "episodes.csv")
    assert len(now) == len(golden)
    columns = [c for c in golden[0] if c not in UNTIMED]
    # a column the case never filled (an update's metric another update reports) may go:
    # the header now lists the run's own metric names; a column with a number may not
    missing = [c for c in columns if c not in now[0]]
    lost = [c for c in missing if any(g[c] != "" for g in golden)]
    assert not lost, f"episodes.csv lost the columns {lost}"
    columns = [c for c in columns if c not in missing]
    for i, (g, n) in enumerate(zip(golden, now)):
        diff = {c: (g[c], n[c]) for c in columns if g[c] != n[c]}
        assert not diff, f"{case}: episode {i} differs (golden, now): {diff}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_summary_identical_to_golden(runs, case):
    golden = json.loads((GOLDEN / case / "summary.json").read_text())
    now = json.loads((runs / case / "summary.json").read_text())
    for key in UNTIMED:
        now.pop(key, None)
    assert {k: now.get(k) for k in golden} == golden


def test_cases_cover_every_preset():
    """A preset added to conf/algo without an identity case would go unchecked."""
    presets = {p.stem for p in (ROOT / "conf" / "algo").glob("*.yaml")}
    covered = {o.split("=", 1)[1] for args in CASES.values() for o in args if o.startswith("algo=")}
    covered.add("cpg_actor_critic")  # the default
    assert presets <= covered, f"presets without an identity case: {sorted(presets - covered)}"


# presets added after the learner had parts have no config of the flat layout
AFTER_THE_PARTS = {"paper"}


@pytest.mark.parametrize("case", sorted(set(CASES) - AFTER_THE_PARTS))
def test_a_config_from_before_the_parts_reads_as_its_case(runs, case):
    """The legacy config.yaml of each case (the flat algo the code before the parts wrote)
    types, through the one reader of saved configs, to the same learner as the case's
    config.yaml today (its ``algo``, ``actor``, ``critic``, ``cpg`` and ``env``; the walk
    test and the protocol are the benchmark's since): an old run folder replays (walk.py
    from_run=, load_controller) as the learner it was."""
    from omegaconf import OmegaConf

    from cpgrl.config import TrainRunConfig, to_dataclass, typed

    def read(path):
        return to_dataclass(typed(OmegaConf.load(path), TrainRunConfig))

    old = OmegaConf.load(LEGACY / case / "config.yaml")
    assert "actor_signal" in old.algo  # the flat layout
    then, now = read(LEGACY / case / "config.yaml"), read(runs / case / "config.yaml")
    for part in ("algo", "actor", "critic", "cpg", "env"):
        assert getattr(then, part) == getattr(now, part), part


def test_an_old_run_replays_but_does_not_resume(tmp_path):
    """A folder of the old layout: load_controller gives its result's gains; resume is
    refused, saying why and what does work."""
    import shutil

    import cpgrl

    run = tmp_path / "old"
    shutil.copytree(LEGACY / "walking", run)
    summary = json.loads((run / "summary.json").read_text())
    controller = cpgrl.load_controller(run)
    assert list(controller.actor.gains) == summary["result_gains"]
    assert controller.env.episode_s == 1.5  # the run's own env, from its old config.yaml
    # (the recipe prints a RunError as its one line: tests/test_reliability.py)
    from hydra import compose, initialize_config_module

    from cpgrl.recipes.runfolder import RunError, resumed_config

    with initialize_config_module(config_module="cpgrl.conf", version_base="1.3"):
        current = compose("train", overrides=["resume=true"])
    with pytest.raises(RunError, match="written before the learner had parts.*walk.py from_run="):
        resumed_config(run, current, ("algo.episodes",), overrides=["resume=true"])
