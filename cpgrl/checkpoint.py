"""Checkpoint files: written atomically with the previous one kept, read with one clear
error for a missing, foreign, truncated or corrupt file.

A checkpoint is a dict ``{"format": "cpgrl-checkpoint", "version": 1, "method": ...,
"config": <the run's config.yaml text>, "state": ...}`` saved with ``torch.save``.
:func:`save` writes it to a temporary file, moves the current file to
``<name>.prev.pt`` and the new one into place, so a kill at any moment leaves an intact
checkpoint behind; :func:`load_latest` reads the current file and falls back to the
previous one when the current is missing or damaged.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import torch

log = logging.getLogger(__name__)

FORMAT = "cpgrl-checkpoint"
VERSION = 1


class CheckpointError(Exception):
    """A checkpoint that cannot be used; the message says which file and what to do."""


def previous(path: Path) -> Path:
    return path.with_name(path.stem + ".prev" + path.suffix)


def save(path: str | Path, method: str, config: str, state: dict, before_replace=None) -> None:
    """Write the checkpoint atomically, keeping the one it replaces as ``.prev``.

    Args:
        path: the checkpoint file; method: the learner's name (``"cpg_actor_critic"``);
        config: the run's config text; state: the learner's state dict.
        before_replace: called after the new file is written and before it replaces the
            old one (the fault-injection point of the resume checks).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    payload = {"format": FORMAT, "version": VERSION, "method": method, "config": config,
               "state": state}  # fmt: skip
    with open(tmp, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())
    if before_replace is not None:
        before_replace()
    if path.exists():
        os.replace(path, previous(path))
    os.replace(tmp, path)


def load(path: str | Path, method: str | None = None) -> dict:
    """Read one checkpoint file.

    Raises:
        CheckpointError: the file is missing, not a cpgrl checkpoint, of another method,
            or unreadable (truncated or corrupt), with the file named.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch/pickle raise many kinds on a bad file
        raise CheckpointError(
            f"{path} is unreadable (truncated or corrupt: {type(err).__name__}: {str(err)[:120]})"
        ) from err
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a cpgrl checkpoint (no '{FORMAT}' marker)")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path} is a version-{payload.get('version')} cpgrl checkpoint; this cpgrl "
            f"reads version {VERSION}"
        )
    if method is not None and payload.get("method") != method:
        raise CheckpointError(f"{path} is a {payload.get('method')} checkpoint, not {method}")
    return payload


def load_latest(path: str | Path, method: str | None = None) -> dict | None:
    """The checkpoint at ``path``, or its ``.prev`` when ``path`` is missing or damaged
    (a warning says so); ``None`` when neither file exists.

    Raises:
        CheckpointError: a file exists but neither is usable.
    """
    path = Path(path)
    prev = previous(path)
    if not path.exists() and not prev.exists():
        return None
    try:
        return load(path, method)
    except CheckpointError as err:
        if not prev.exists():
            raise CheckpointError(
                f"cannot resume: {err}, and there is no earlier checkpoint "
                f"({prev.name}); start the run again in a new folder"
            ) from err
        try:
            payload = load(prev, method)
        except CheckpointError as err2:
            raise CheckpointError(
                f"cannot resume: {err}; the earlier one is no better ({err2}); start the "
                "run again in a new folder"
            ) from err2
        if path.exists():  # set it aside, so that the next save keeps the good one as .prev
            os.replace(path, path.with_name(path.stem + ".corrupt" + path.suffix))
        log.warning("%s; resuming from the earlier checkpoint %s", err, prev.name)
        return payload


def main(argv: list[str] | None = None) -> None:
    """``python -m cpgrl.checkpoint config <checkpoint.pt>``: print the run's config text
    that the checkpoint keeps (to restore a damaged config.yaml and resume)."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m cpgrl.checkpoint", description=main.__doc__)
    ap.add_argument("what", choices=["config"], help="what to print")
    ap.add_argument("path", help="a checkpoint.pt or checkpoint.prev.pt")
    args = ap.parse_args(argv)
    try:
        payload = load(args.path)
    except CheckpointError as err:
        raise SystemExit(f"cpgrl.checkpoint: {err}") from None
    sys.stdout.write(payload["config"])


if __name__ == "__main__":
    main()
