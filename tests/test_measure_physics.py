"""benchmarks/measure_physics.py against the tables it printed into docs/physics.md:
the published rows are the oracle (deterministic to every digit), one of each kind:
open loop, a control interval that holds, one that walks but does not hold, and a
fall, which must print ``n/a`` rather than a gait measured before the fall."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from cpgrl.envs.reference import load_reference

ROOT = Path(__file__).resolve().parents[1]
SPEC = importlib.util.spec_from_file_location(
    "measure_physics", ROOT / "benchmarks" / "measure_physics.py"
)
mp = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(mp)
DOC = (ROOT / "docs" / "physics.md").read_text().splitlines()


def doc_table(header: str, keys=(0,)) -> dict[tuple[str, ...], str]:
    """The rows of the docs table whose header starts with ``header``, keyed by the
    cells (column indices ``keys``) that name the setting."""
    i = next(i for i, line in enumerate(DOC) if line.startswith(header))
    rows = {}
    for line in DOC[i + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[tuple(cells[k] for k in keys)] = line
    return rows


@pytest.fixture(scope="module")
def ref():
    return load_reference(mp.REF)


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
def test_open_loop_rows_match_the_docs(ref, dt):
    table = doc_table("| physics dt | hip x (mm) |")
    assert len(table) == 4
    assert mp.open_loop_row(ref, dt) == table[(f"{dt * 1e3:g} ms",)]


@pytest.mark.parametrize(
    "ms, u0, verdict",
    [(30, 5.5, "holds"), (40, 6.0, "walks, too fast"), (35, 5.5, "falls"), (50, 5.0, "falls")],
)
def test_interval_rows_match_the_docs(ref, ms, u0, verdict):
    table = doc_table("| control interval |", keys=(0, 3))
    assert len(table) == 30
    row = mp.interval_row(ref, ms, u0, 20.0)
    assert row == table[(f"{ms} ms", str(u0))]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[-1] == ("True" if verdict == "holds" else "False")
    assert (cells[4] == "False") == (verdict == "falls")
    if verdict == "falls":  # no gait measured from the part before the fall
        assert cells[5:9] == ["n/a"] * 4


def test_formatting_of_missing_metrics():
    assert mp.num(None, ".4f") == "n/a" and mp.num(1.23456, ".4f") == "1.2346"
    assert mp.hip_range({"hip_height_min_m": None, "hip_height_max_m": 1.0}) == "n/a"
    assert mp.hip_range({"hip_height_min_m": 0.9994, "hip_height_max_m": 1.05}) == "0.999-1.050"
