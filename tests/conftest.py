from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def reference():
    from cpgrl.envs.reference import load_reference

    return load_reference(DATA / "taga_reference_runR_3s.csv")
