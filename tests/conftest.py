from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def reference():
    from cpgrl.envs.reference import load_reference

    return load_reference(DATA / "taga_reference_runR_3s.csv")


@contextlib.contextmanager
def folder_held(out: Path):
    """Another process holding ``out``'s run lock (a run in progress there), for as long
    as the block runs; yields that process (its ``pid`` is what a refusal names)."""
    holder = subprocess.Popen([sys.executable, "-c",
                               "import time; from pathlib import Path; "
                               "from cpgrl.recipes.runfolder import claim; "
                               f"claim(Path({str(out)!r})); print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        yield holder
    finally:
        holder.kill()  # SIGKILL: the kernel drops the lock
        holder.wait()
