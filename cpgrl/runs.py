"""Reading what a run folder holds: its config and the controllers it learned.

A run folder (written by ``experiments/train.py``, ``train_cmaes.py``, ...) holds the
resolved ``config.yaml`` and a ``summary.json`` naming the method and its controllers'
gains (``result_gains``: the run's result, the best controller by the evaluation;
``final_gains``: the last; ``first_walk_gains``: the first that passed the walk test).
"""

from __future__ import annotations

import csv
import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

log = logging.getLogger(__name__)

CONTROLLERS = {"result": "result_gains", "final": "final_gains", "first_walk": "first_walk_gains"}


class RunFolderError(Exception):
    """A folder that is not a run, or lacks what was asked of it."""


def read_summary(run: str | Path, missing_ok: bool = False) -> dict:
    """The run's ``summary.json`` as a dict (``{}`` where it is missing and
    ``missing_ok``: a run still going).

    Raises:
        RunFolderError: it is missing (unless ``missing_ok``), cut short or otherwise not
            JSON, or JSON but not an object, naming the file.
    """
    path = Path(run) / "summary.json"
    if not path.is_file():
        if missing_ok:
            return {}
        raise RunFolderError(f"{run} has no summary.json: not a finished run folder")
    try:
        value = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunFolderError(f"{path} is damaged: not valid JSON (cut short? {err})") from None
    if not isinstance(value, dict):
        raise RunFolderError(f"{path} is damaged: a JSON {type(value).__name__}, not the "
                             "object of a run's summary")  # fmt: skip
    return value


def read_episodes(run: str | Path) -> list[dict[str, str]]:
    """The rows of the run's ``episodes.csv`` (train.py, train_cmaes.py, train_ppo.py), as
    ``csv.DictReader`` gives them (:func:`read_rows`)."""
    path = Path(run) / "episodes.csv"
    if not path.is_file():
        raise RunFolderError(f"{run} has no episodes.csv: not a run folder")
    return read_rows(path)


def read_rows(path: str | Path) -> list[dict[str, str]]:
    """The rows of a run's episodes file at ``path``, as ``csv.DictReader`` gives them.

    A last line without its line end is a row that a kill cut while it was appended (a
    resume writes it again): it is dropped, with a warning naming the file. Any other
    damage is refused.

    Raises:
        RunFolderError: the file is missing, empty (0 bytes: no header), has no
            ``episode`` / ``batch`` column, or a row other than the last has the wrong
            number of cells, naming the file and the line.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise RunFolderError(f"{path} is damaged: not text") from None
    if not text.strip():
        raise RunFolderError(f"{path} is empty ({path.stat().st_size} bytes, not even its "
                             "header): a damaged run; delete the run or resume it")  # fmt: skip
    lines = text.splitlines(keepends=True)
    if len(lines) > 1 and not lines[-1].endswith("\n"):
        log.warning(
            "%s: its last line (%d) was cut while it was written; read without it", path, len(lines)
        )
        lines = lines[:-1]
    reader = csv.reader(io.StringIO("".join(lines)))
    header = next(reader)
    if "episode" not in header and "batch" not in header:
        raise RunFolderError(f"{path} is damaged: its header has no episode or batch column "
                             f"({','.join(header)[:80]})")  # fmt: skip
    rows = []
    for n, cells in enumerate(reader, start=2):
        if len(cells) != len(header):
            raise RunFolderError(f"{path} is damaged: line {n} has {len(cells)} cells, the "
                                 f"header {len(header)}")  # fmt: skip
        rows.append(dict(zip(header, cells)))
    return rows


# the marker each recipe leaves in its run folder (cpgrl.recipes.runfolder.MARKER)
RECIPE_MARKER = ".recipe"


@dataclass
class RunRecord:
    """What a run folder says of its run, as the one reader (:func:`read_record`) reads
    it for every table and plot: the summary's record and the per-row curves of its
    episodes file, the same numbers for every recipe.

    ``per_batch``: a row per collector batch (train_ppo.py; its counts are since the
    start), else a row per episode (train.py, train_cmaes.py). Per row: ``episodes``
    (episodes done by its end), ``wall_s`` (wall seconds since the start, rollouts
    included), ``sim_s`` (simulated seconds since the start; None for a batch run that
    did not record its control interval), ``frames`` (a batch run's; None otherwise),
    ``length`` and ``ret`` (the episode's length and return, a batch's means). ``first``:
    the row of the first passed walk test (None: never).
    """

    path: Path
    recipe: str | None
    summary: dict
    rows: list
    per_batch: bool
    episodes: np.ndarray
    wall_s: np.ndarray
    sim_s: np.ndarray | None
    frames: np.ndarray | None
    length: np.ndarray
    ret: np.ndarray
    first: int | None

    @property
    def method(self) -> str:
        return self.summary.get("method", "")

    @property
    def done(self) -> bool:
        """The run wrote its summary (a run still going has none)."""
        return bool(self.summary)

    @property
    def control_interval_s(self) -> float | None:
        """The RL step the run recorded (None: a run written before it was recorded, or
        still going)."""
        dt = self.summary.get("control_interval_s")
        return None if dt is None else float(dt)

    def _at(self, x) -> float | None:
        return None if self.first is None or x is None else float(x[self.first])

    @property
    def episodes_to_walk(self) -> int | None:
        return None if self.first is None else int(self.episodes[self.first])

    @property
    def wall_s_to_walk(self) -> float | None:
        return self._at(self.wall_s)

    @property
    def sim_s_to_walk(self) -> float | None:
        return self._at(self.sim_s)


def read_record(run: str | Path) -> RunRecord:
    """The :class:`RunRecord` of the run folder ``run`` (a run still going: from its
    episodes file alone). Its kind comes from the recipe's marker (a folder written
    before the marker: from the episodes file's ``batch`` column).

    Raises:
        RunFolderError: a missing or damaged file, naming it."""
    run = Path(run)
    rows = read_episodes(run)
    summary = read_summary(run, missing_ok=True)
    marker = run / RECIPE_MARKER
    recipe = marker.read_text().strip() or None if marker.is_file() else None
    per_batch = recipe == "train_ppo.py" if recipe else bool(rows) and "batch" in rows[0]

    def col(name, default="nan"):
        return np.array([float(r.get(name) or default) for r in rows], dtype=np.float64)

    if per_batch:
        frames = col("frames")
        dt = summary.get("control_interval_s")
        sim = None if dt is None else frames * float(dt)
        episodes, wall = col("episodes"), col("wall_s")
        length, ret = col("mean_episode_length_s"), col("mean_episode_return")
    else:
        frames = None
        length = col("episode_length_s")
        sim, wall = np.cumsum(length), np.cumsum(col("wall_s"))
        episodes = np.arange(1, len(rows) + 1, dtype=np.float64)
        ret = col("return")
    first = next((i for i, r in enumerate(rows) if r.get("eval_walks") == "True"), None)
    return RunRecord(run, recipe, summary, rows, per_batch, episodes, wall, sim, frames,
                     length, ret, first)  # fmt: skip


def run_config(run: str | Path, schema: type):
    """The run's ``config.yaml`` as the dataclasses of ``schema``."""
    from cpgrl.config import to_dataclass, typed

    path = Path(run) / "config.yaml"
    if not path.is_file():
        raise RunFolderError(f"{run} has no config.yaml")
    return to_dataclass(typed(OmegaConf.create(path.read_text()), schema))


def load_gains(run: str | Path, which: str = "result") -> tuple[list[float], str, dict]:
    """``(gains, the controller actually taken, summary)`` of a run that learned feedback
    gains (CPG-actor-critic, CMA-ES, CPG-PPO). ``which="result"`` falls back to the final
    gains for a run that has no separate result (CMA-ES: its final mean is its result)."""
    if which not in CONTROLLERS:
        raise RunFolderError(f"controller must be one of {sorted(CONTROLLERS)}, got {which!r}")
    summary = read_summary(run)
    key = CONTROLLERS[which]
    if summary.get(key) is None and which == "result" and summary.get("final_gains"):
        key, which = "final_gains", "final"
    gains = summary.get(key)
    if gains is None:
        method = summary.get("method", "?")
        raise RunFolderError(f"{run} ({method}) has no {key}: "
                             + ("its policy is a network, not feedback gains" if "ppo" in method
                                and "cpg" not in method else "that controller does not exist in this run"))  # fmt: skip
    return [float(g) for g in gains], which, summary


# which schema a method's run folder was written with (cpgrl.config)
SCHEMAS = {"cpg_actor_critic": "TrainRunConfig", "cpg_nac": "TrainRunConfig",
           "cmaes": "CMAESRunConfig",
           **{f"search_{k}": "SearchRunConfig" for k in ("cmaes", "random", "ars", "pgpe", "bo")}}  # fmt: skip


@dataclass
class Controller:
    """A learned controller with what it ran on: ``env``, ``cpg``, ``actor`` (an
    ``ActorConfig`` with the exact gains and W_act), the run's walk ``criterion``,
    ``evaluation`` protocol and ``seed``; ``which`` controller it is and a ``source`` line."""

    env: object
    cpg: object
    actor: object
    criterion: object
    evaluation: object
    seed: int
    which: str
    method: str
    source: str


def load_controller(run: str | Path, which: str = "result") -> Controller:
    """The ``which`` controller of a finished run folder, with the run's own env, CPG and
    walk criterion, so that a replay is the run's own evaluation to the bit::

        c = load_controller("outputs/train/<run>")
        actor = FeedbackActor(c.actor)
    """
    import cpgrl.config
    from cpgrl.cpg.feedback import ActorConfig

    gains, which, summary = load_gains(run, which)
    method = summary.get("method", "?")
    if method not in SCHEMAS:
        raise RunFolderError(f"{run}: method {method!r} has no feedback-gain controller to load "
                             f"(loadable: {sorted(SCHEMAS)})")  # fmt: skip
    saved = run_config(run, getattr(cpgrl.config, SCHEMAS[method]))
    w_act = summary.get(f"{which}_w_act")
    actor = ActorConfig(gains=gains, w_act=w_act)
    return Controller(env=saved.env, cpg=saved.cpg, actor=actor, criterion=saved.criterion,
                      evaluation=saved.evaluation, seed=saved.seed, which=which, method=method,
                      source=f"{run} ({method}, {which} controller)")  # fmt: skip
