"""What every recipe does to its Hydra run folder: find it, start or resume a run in it,
write files atomically, and end with a JSON file that is also the last stdout line.

A run folder holds one run. A fresh start into a folder that already holds one is
refused; ``resume=true`` continues the run with the config saved in the folder (the
command line's values are compared with it: only the keys a recipe lists as safe to
change, such as ``algo.episodes``, may differ; any other difference is refused, naming
each key). ``resume=auto`` resumes where the folder holds a run and starts afresh where
it does not: what a sweep interrupted part way needs, run again with the same command
(``experiments/reproduce.py`` passes it). Every start is recorded in ``invocations.jsonl``,
with the sha256 of the config.yaml it left, which a resume checks the file against.

Every recipe validates its whole config before it writes anything (:func:`run_config`),
then guards its folder (:func:`guard`: the folder's lock, and a refusal where the folder
holds another recipe's run, told by the ``.recipe`` marker each recipe leaves), and ends
any refusal with one line (:func:`run_recipe`).
"""

from __future__ import annotations

import dataclasses
import datetime
import fcntl
import hashlib
import json
import math
import os
import shlex
import signal
import sys
from pathlib import Path
from typing import Any, NamedTuple

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

from cpgrl.runs import RECIPE_MARKER as MARKER  # the one reader knows the marker too

# files that mean "a run lives here" (Hydra's own log and .hydra/ do not)
RUN_FILES = ("config.yaml", "episodes.csv", "checkpoint.pt", "checkpoint.prev.pt",
             "summary.json", "logs")  # fmt: skip

# the recipe whose run a folder holds, by the schema it was composed with; and for a
# folder written before the ``.recipe`` marker, by a top-level key only that schema has
RECIPES = {"TrainRunConfig": "train.py", "CMAESRunConfig": "train_cmaes.py",
           "SearchRunConfig": "train_search.py",
           "PPORunConfig": "train_ppo.py", "WalkRunConfig": "walk.py",
           "RobustnessRunConfig": "robustness.py"}  # fmt: skip
_RECIPE_KEYS = {"algo": "train.py", "cmaes": "train_cmaes.py", "ppo": "train_ppo.py",
                "loop": "train_search.py",
                "battery": "robustness.py", "duration_s": "walk.py"}  # fmt: skip


class RunDone(Exception):
    """``resume=auto`` found the run finished (its ``summary.json``) with the config this
    command composes: nothing to do. ``summary`` is the file's content, for the recipe to
    print as its last stdout line."""

    def __init__(self, summary: dict):
        super().__init__("the run is finished")
        self.summary = summary


class RunError(Exception):
    """A problem with the run folder or the command line, reported as one line."""


def run_recipe(name: str, fn, dcfg: DictConfig) -> None:
    """Run a recipe's ``fn(dcfg)``: a :class:`RunError`, a damaged run folder
    (:class:`cpgrl.runs.RunFolderError`) or an OS error (a full disk, a folder it may not
    write) ends it with one line on stderr, ``<name>: <what>``, and a non-zero exit. The
    recipes write every file atomically, so such an end leaves each file whole."""
    from cpgrl.runs import RunFolderError

    try:
        fn(dcfg)
    except (RunError, RunFolderError) as err:
        raise SystemExit(f"{name}: {err}") from None
    except OSError as err:
        where = f" ({err.filename})" if err.filename else ""
        raise SystemExit(f"{name}: {err.strerror or err}{where}") from None


def run_config(dcfg: DictConfig, schema: type | None = None):
    """The validated dataclass config of ``dcfg`` (a composed config, or a saved one
    given with its ``schema``); any bad value is a :class:`RunError` naming the key."""
    from omegaconf.errors import OmegaConfBaseException

    from cpgrl.config import MAX_SEED, to_dataclass, typed
    from cpgrl.validation import check_int

    try:
        if "seed" in dcfg:  # before the parts that copy it (actor.seed: ${seed}) name theirs
            check_int("seed", OmegaConf.select(dcfg, "seed"), 0, MAX_SEED)
        return to_dataclass(dcfg if schema is None else typed(dcfg, schema))
    except (ValueError, OmegaConfBaseException) as err:
        raise RunError(f"invalid config: {err}") from None


def run_folder() -> Path:
    """The Hydra run (or multirun job) folder.

    Raises:
        RunError: ``hydra.run.dir`` (or ``hydra.sweep.dir``) is empty, which would put the
            run's files into the current directory."""
    from hydra.types import RunMode

    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    given = hc.sweep.dir if multirun else hc.run.dir
    if given is None or not str(given).strip():
        key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
        raise RunError(f"{key} is empty: a run needs a folder of its own (give {key}=<folder>, "
                       "or leave it out for the dated default)")  # fmt: skip
    return Path(hc.runtime.output_dir)


def recipe_of(out: Path) -> str | None:
    """The recipe (``"train.py"``, ``"walk.py"``, ...) whose run ``out`` holds, or None for a
    folder without one: its ``.recipe`` marker, else (a folder written before the marker)
    the config.yaml's top-level keys, the summary's method, or ``"another recipe"`` where a
    checkpoint or summary is there but says nothing readable."""
    marker = out / MARKER
    if marker.is_file():
        return marker.read_text().strip() or "another recipe"
    cfg = out / "config.yaml"
    if cfg.is_file():
        try:
            keys = OmegaConf.create(cfg.read_text())
        except Exception:  # noqa: BLE001  (a damaged file: still somebody's run)
            keys = None
        if isinstance(keys, DictConfig):
            for key, recipe in _RECIPE_KEYS.items():
                if key in keys:
                    return recipe
    summary = _read_json(out / "summary.json")
    if summary is not None:  # the schema each method's runs are written with (cpgrl.runs)
        from cpgrl.runs import SCHEMAS

        method = str(summary.get("method", ""))
        schema = SCHEMAS.get(method, "PPORunConfig" if "ppo" in method else None)
        return RECIPES.get(schema, "another recipe")
    if existing_run_files(out):
        return "another recipe"
    return None


def whose(held: str) -> str:
    """``"a train.py run"``, or ``"another recipe's run"`` where the folder does not say."""
    return f"a {held} run" if held in RECIPES.values() else "another recipe's run"


def guard(out: Path, recipe: str) -> None:
    """Hold ``out`` (:func:`claim`: a running run refuses) and refuse it where it holds
    another recipe's run (``walk.py`` pointed at a training run's folder would overwrite
    its config.yaml); then mark it as ``recipe``'s. Every recipe calls this (or
    :func:`start_run`, which does) before it writes anything into its folder."""
    claim(out)
    held = recipe_of(out)
    if held is not None and held != recipe:
        raise RunError(f"{out} holds {whose(held)}, not a {recipe} one: give {recipe} another "
                       "folder (hydra.run.dir=<new folder>) so that run stays as it is")  # fmt: skip
    if held is None:
        write_atomic(out / MARKER, recipe + "\n")


def command_overrides() -> list[str]:
    """The overrides of this job as given on the command line (``key=value``)."""
    try:
        return list(HydraConfig.get().overrides.task)
    except ValueError:  # not under Hydra (a test calling the function directly)
        return []


def set_threads(n: int) -> None:
    """Threads for torch and for the native physics' parallel kernel, both ``n``. Two runs
    side by side on two cores need 1 each (the default, ``torch_threads``): with 1 the native
    backend runs its serial kernel (see :func:`cpgrl.envs.physics.native.use_threads`)."""
    import torch

    from cpgrl.envs.physics.native import use_threads

    torch.set_num_threads(n)
    use_threads(n)


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename: a kill leaves
    the old file or the new one, never a part."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def to_yaml(dcfg: DictConfig) -> str:
    return OmegaConf.to_yaml(dcfg, resolve=True)


def save_config(out: Path, dcfg: DictConfig) -> str:
    """Write ``config.yaml`` (resolved, atomically) and return its text."""
    text = to_yaml(dcfg)
    write_atomic(out / "config.yaml", text)
    return text


def existing_run_files(out: Path) -> list[str]:
    return [name for name in RUN_FILES if (out / name).exists()]


_CLAIMS: dict[str, object] = {}  # run folder -> the open lock file this process holds


def claim(out: Path) -> None:
    """Hold ``<out>/.lock`` (an exclusive ``flock``) for the rest of this process, or refuse:
    two processes in one run folder (a resume started while the run still runs) would
    both write its logs and checkpoints. The kernel drops the lock when the process ends,
    a SIGKILL included, so a killed run never leaves its folder locked."""
    key = str(out.resolve())
    if key in _CLAIMS:
        return
    out.mkdir(parents=True, exist_ok=True)
    f = open(out / ".lock", "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise RunError(f"{out} is in use by a running process (pid {holder}): wait for it to end "
                       "(or stop it) before resuming, or give another hydra.run.dir") from None  # fmt: skip
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    _CLAIMS[key] = f


def _refuse_if_run(out: Path, resumable: bool, recipe: str | None = None) -> None:
    found = existing_run_files(out)
    if found:
        held = recipe_of(out)
        if recipe is not None and held not in (None, recipe):
            raise RunError(f"{out} holds {whose(held)} ({', '.join(found)}), not a {recipe} "
                           "one: give a new hydra.run.dir for this run")  # fmt: skip
        how = (f"continue it with resume=true hydra.run.dir={shlex.quote(str(out))} (a sweep: "
               "its own command with resume=auto), or give" if resumable
               else "this recipe has no resume: give")  # fmt: skip
        raise RunError(f"{out} already holds a run ({', '.join(found)}): {how} a new "
                       "hydra.run.dir (or delete the folder) to start afresh")  # fmt: skip


def check_fresh(out: Path, resumable: bool = True, recipe: str | None = None) -> None:
    """Refuse a fresh start into a folder that already holds a run or is in use, then
    hold it (:func:`claim`; checked again once held, for a start racing this one) and mark
    it as ``recipe``'s (:func:`guard`). ``resumable``: whether the refusal may suggest
    ``resume=true``."""
    _refuse_if_run(out, resumable, recipe)
    if recipe is None:
        claim(out)
    else:
        guard(out, recipe)  # claims it, and marks it as recipe's
    _refuse_if_run(out, resumable, recipe)


def _plain(node):
    if isinstance(node, DictConfig) or OmegaConf.is_list(node):
        return OmegaConf.to_container(node, resolve=True)
    return node


def _same(old, new) -> bool:
    """Equal, but for keys a newer cpgrl added to a config group: absent from the saved
    run's config, the run continues with their defaults, so a group override (``algo=...``)
    that brings them in differs from nothing the run was started with."""
    return not _differences(old, new)


def resumed_config(out: Path, current: DictConfig, resumable: tuple[str, ...],
                   overrides: list[str] | None = None) -> tuple[DictConfig, dict]:  # fmt: skip
    """The run's own config (``out/config.yaml``) with the command line's changes to the
    ``resumable`` keys applied.

    Args:
        out: the run folder; current: the config composed from this command line;
        resumable: keys that may change on resume (e.g. ``("algo.episodes",)``);
        overrides: the command line's overrides (default: this Hydra job's).

    Returns:
        ``(config, changed)``, ``changed`` mapping each changed key to ``[old, new]``.

    Raises:
        RunError: no saved config, or an override of another key that differs from the
            saved value (each such key named, with both values).
    """
    path = out / "config.yaml"
    if not path.is_file():
        raise RunError(f"resume=true but {out} holds no run (no config.yaml): nothing to "
                       "resume; start the run with its own overrides instead")  # fmt: skip
    text = path.read_text()
    try:
        saved = OmegaConf.create(text)
    except Exception as err:  # a corrupt file, reported as such
        raise RunError(
            f"cannot resume: {path} is unreadable ({str(err).splitlines()[0]}){_restore_hint(out)}"
        ) from None
    if not text.strip() or not isinstance(saved, DictConfig) or not len(saved):
        what = "empty" if not text.strip() else "not a mapping of config keys"
        raise RunError(f"cannot resume: {path} is {what}{_restore_hint(out)}")
    _refuse_legacy(out, saved)
    changed, refused = {}, []
    for ov in command_overrides() if overrides is None else overrides:
        # a group override (algo/update=natural) selects the node at its package (algo.update)
        key = ov.split("=", 1)[0].lstrip("+~").replace("/", ".")
        if key == "resume" or key.startswith("hydra"):
            continue
        new = _plain(OmegaConf.select(current, key, default=None))
        old = _plain(OmegaConf.select(saved, key, default=None))
        if _same(old, new):
            continue
        if key in resumable:
            changed[key] = [old, new]
        else:
            refused.append(f"{key} ({old!r} in the run, {new!r} given)")
    if refused:
        raise RunError(
            f"resume=true continues the run in {out} with its own config; these overrides "
            f"differ from it: {'; '.join(refused)}. Only {', '.join(resumable) or 'no keys'} "
            "may change on resume; start a new run (another hydra.run.dir) to change the others"
        )
    for key, (_, new) in changed.items():
        OmegaConf.update(saved, key, new, merge=False)
    return saved, changed


def _refuse_legacy(out: Path, saved: DictConfig) -> None:
    """A train.py run written before the learner had parts (a flat ``algo``) reads, and
    its controllers replay, but its checkpoint is not today's ``TrainState``."""
    from cpgrl.algos.cpg_ac.config import LEGACY_KEYS, is_legacy

    algo = saved.get("algo")
    if isinstance(algo, DictConfig) and is_legacy(algo):
        key = next(k for k in algo if k in LEGACY_KEYS)
        raise RunError(f"cannot resume: {out} was written before the learner had parts (its "
                       f"config.yaml has the flat algo.{key}); its controllers replay "
                       f"(walk.py from_run={out}), but only the cpgrl that wrote it continues it")  # fmt: skip


def _restore_hint(out: Path) -> str:
    """What to do about a damaged config.yaml: the checkpoint keeps the run's config."""
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        if (out / name).is_file():
            q = shlex.quote(str(out))
            return (f"; its checkpoint keeps the run's config: 'python -m cpgrl.checkpoint config "
                    f"{shlex.quote(str(out / name))} > {q}/config.yaml' restores it, then resume")  # fmt: skip
    return "; restore it from a copy, or start the run again in a new folder"


def config_digest(text: str) -> str:
    """The sha256 of a config.yaml's text, as :func:`record_invocation` records it."""
    return hashlib.sha256(text.encode()).hexdigest()


def check_config_file(out: Path, schema: type) -> None:
    """Refuse a ``config.yaml`` that is not the one the run wrote: a top-level key of
    ``schema`` missing (the file cut short: the last key of every recipe's schema is a
    top-level one, so a cut at any line loses one), or a text whose sha256 differs from
    the one ``invocations.jsonl`` recorded when the run wrote it (a cut inside a line, an
    edit by hand), for a run without a checkpoint (with one, :func:`start_run` compares
    the file with the config the checkpoint keeps). A folder written before the digest
    was recorded is checked for the keys alone.

    Raises:
        RunError: naming the file and what is wrong with it.
    """
    path = out / "config.yaml"
    text = path.read_text()
    saved = OmegaConf.create(text)
    missing = [f.name for f in dataclasses.fields(schema) if f.name not in saved]
    if missing:
        raise RunError(f"cannot resume: {path} is incomplete (no {', '.join(missing)}: cut "
                       f"short?){_restore_hint(out)}")  # fmt: skip
    if any((out / n).exists() for n in ("checkpoint.pt", "checkpoint.prev.pt")):
        return
    recorded = None
    try:
        for line in (out / "invocations.jsonl").read_text().splitlines():
            try:
                recorded = json.loads(line).get("config_sha256", recorded)
            except (ValueError, AttributeError):
                continue  # a line cut by a kill: the earlier ones still count
    except OSError:
        return
    if recorded is not None and recorded != config_digest(text):
        raise RunError(f"cannot resume: {path} is not the config this run wrote (its sha256 "
                       "differs from the one invocations.jsonl recorded: cut short or edited "
                       f"by hand){_restore_hint(out)}")  # fmt: skip


def record_invocation(out: Path, **fields) -> None:
    """Append one line to ``invocations.jsonl``: when, the command, ``fields``, and the
    sha256 of the run's config.yaml as this start left it, which a resume checks the file
    against (:func:`check_config_file`)."""
    line = {"time": datetime.datetime.now().isoformat(timespec="seconds"),
            "argv": sys.argv, **fields}  # fmt: skip
    if (out / "config.yaml").is_file():
        line["config_sha256"] = config_digest((out / "config.yaml").read_text())
    with open(out / "invocations.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")


def strict_json(value):
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def dumps(value, **kw) -> str:
    """Strict JSON (``null`` for NaN and inf)."""
    return json.dumps(strict_json(value), allow_nan=False, **kw)


def finish(out: Path, result: dict, name: str = "summary.json") -> None:
    """Write ``result`` to ``out/name`` (strict JSON) and print it as the last stdout line."""
    write_atomic(out / name, dumps(result, indent=2))
    print(dumps(result))


_FAULT_HITS: dict[str, int] = {}


def fault_point(name: str) -> None:
    """Fault injection for the resume checks (``benchmarks/fault_injection.py``): with
    ``CPGRL_FAULT=<name>:<n>`` in the environment, the n-th time this process reaches
    the point ``name`` it kills itself with SIGKILL, as a power cut would. Without the
    variable it does nothing."""
    spec = os.environ.get("CPGRL_FAULT")
    if not spec:
        return
    point, _, count = spec.partition(":")
    if point != name:
        return
    _FAULT_HITS[name] = _FAULT_HITS.get(name, 0) + 1
    if _FAULT_HITS[name] == int(count or 1):
        os.kill(os.getpid(), signal.SIGKILL)


class Progress:
    """A tqdm bar on a terminal; elsewhere (a sweep's log file, a pipe) one plain line
    every ``every_s`` seconds and at the end, so a joblib or SLURM log stays readable.
    ``update(n)``, ``set_postfix_str(s)``, ``close()`` and ``n`` as tqdm's."""

    def __init__(self, total: int, initial: int = 0, desc: str = "episodes",
                 every_s: float = 30.0, stream=None):  # fmt: skip
        import time

        self.stream = stream or sys.stderr
        self.total, self.n, self.desc, self.every_s = total, initial, desc, every_s
        self.postfix, self._clock = "", time.monotonic
        self._last = self._clock()
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, dynamic_ncols=True,
                            file=self.stream)  # fmt: skip

    def set_postfix_str(self, s: str) -> None:
        self.postfix = s
        if self.bar is not None:
            self.bar.set_postfix_str(s)

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.bar is not None:
            self.bar.update(n)
        elif self._clock() - self._last >= self.every_s:
            self._line()

    def _line(self) -> None:
        self._last = self._clock()
        print(f"{self.desc} {self.n}/{self.total} {self.postfix}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            self._line()



class EpisodesFile:
    """A run's ``episodes.csv``, as every training recipe keeps it: rewritten atomically
    from the history at a start or a resume (a row a kill cut is written again), then one
    row appended and flushed per episode (a batch, for PPO) with the ``"episode"`` fault
    point after it. ``columns`` are the method's metric names; a row with another key is
    refused (nothing is dropped silently)."""

    def __init__(self, path: Path, columns, history: list[dict]):
        import csv
        import io

        self.columns = list(columns)
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=self.columns)
        w.writeheader()
        w.writerows(history)
        write_atomic(path, buf.getvalue())
        self._file = open(path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self.columns)

    def write(self, row: dict) -> None:
        self._writer.writerow(row)
        self._file.flush()
        fault_point("episode")

    def close(self) -> None:
        self._file.close()


def make_logger(cfg, out: Path, resume_from: int | None = None):
    """The run's torchrl logger (``cfg`` a :class:`cpgrl.config.LoggerConfig`) writing under
    ``<out>/logs``, or None for ``backend=none``. On a resume (``resume_from``: the episode
    it continues from, None for a fresh run), csv scalars logged past it are dropped first; the other backends keep what they
    have and take the repeated steps again (tensorboard and wandb show the latest)."""
    if cfg.backend == "none":
        return None
    from torchrl.record.loggers import get_logger

    logs = out / "logs"
    if cfg.backend == "csv" and resume_from is not None:
        _truncate_scalar_csvs(logs, resume_from)
    kwargs = {}
    if cfg.backend == "wandb":
        kwargs["wandb_kwargs"] = {"project": cfg.project, "mode": cfg.wandb_mode,
                                  "log_env_packages": False}  # fmt: skip
    elif cfg.backend == "mlflow":
        kwargs["mlflow_kwargs"] = {}
    try:  # csv and tensorboard write <out>/logs; wandb <out>/wandb; mlflow a store in logs/
        if cfg.backend == "mlflow":
            return get_logger("mlflow", str(logs), cfg.project, **kwargs)
        return get_logger(cfg.backend, str(out), "logs", **kwargs)
    except ImportError as err:
        raise RunError(f"logger={cfg.backend} needs its package ({err}); pip install "
                       f"{cfg.backend}, or choose logger=csv / none") from None  # fmt: skip


def _truncate_scalar_csvs(folder: Path, next_step: int) -> None:
    """Drop rows at or after ``next_step`` from torchrl's CSV scalars (an interrupted
    run may have logged episodes past its last checkpoint); each file atomically."""
    for f in folder.rglob("*.csv"):
        keep = [
            line
            for line in f.read_text().splitlines()
            if line and int(float(line.split(",")[0])) < next_step
        ]
        write_atomic(f, "".join(x + "\n" for x in keep))


def log_gait_video(logger, cfg, path: Path, step: int) -> None:
    """The gait video at ``path`` (written by walk.py) through the logger's video API, as
    ``(1, T, 3, H, W)`` uint8. A backend that cannot take it here (tensorboard without
    moviepy, a csv logger without ffmpeg) is reported in the log; the file stays."""
    if not cfg.video or not path.is_file():
        return
    import logging

    import imageio.v2 as imageio
    import numpy as np
    import torch

    frames = np.stack([f[..., :3] for f in imageio.mimread(path)])  # (T, H, W, 3)
    video = torch.from_numpy(frames).permute(0, 3, 1, 2)[None].contiguous()
    try:
        logger.log_video("result_gait", video, step=step)
    except Exception as err:  # noqa: BLE001  (each backend fails its own way without its codec)
        logging.getLogger("runfolder").warning(
            "the %s logger did not take the gait video (%s); it is in %s", cfg.backend, err, path
        )


def _differences(old, new, prefix: str = "") -> list[str]:
    """Dotted keys where ``new`` differs from ``old``; keys only ``new`` has (a newer
    cpgrl's, see :func:`_same`) do not count."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [d for k, v in old.items()
                for d in (_differences(v, new[k], f"{prefix}{k}.") if k in new else [f"{prefix}{k}"])]  # fmt: skip
    return [] if old == new else [prefix.rstrip(".")]


def _refuse_another_config(out: Path, current: DictConfig, run_dcfg: DictConfig,
                           resumable: tuple[str, ...]) -> None:  # fmt: skip
    """``resume=auto`` resumes only the run this very command would start: the whole
    composed config (not only the command line's overrides, as ``resume=true`` checks)
    must equal the run's, but for ``resumable`` keys."""
    drop = {"resume", *resumable}
    diffs = [k for k in _differences(_plain(run_dcfg), _plain(current)) if k not in drop]
    if diffs:
        shown = "; ".join(f"{k} ({_plain(OmegaConf.select(run_dcfg, k))!r} in the run, "
                          f"{_plain(OmegaConf.select(current, k, default=None))!r} now)" for k in diffs[:8])  # fmt: skip
        raise RunError(f"resume=auto: the run in {out} was made with another config than this "
                       f"command composes ({shown}); continue it with resume=true (its own "
                       "config), or move it away to start afresh")  # fmt: skip


def _read_json(path: Path) -> dict | None:
    """The JSON object in ``path``, or None where it is missing or unreadable (a run
    killed while writing its summary resumes and writes it again)."""
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


class RunStart(NamedTuple):
    """What :func:`start_run` hands a recipe: the typed ``config``, its ``dcfg`` (the
    run's own on a resume), the ``saved`` checkpoint (None: a fresh start, or a run
    killed before its first) and the ``changed`` resumable keys (``{key: [old, new]}``)."""

    config: Any
    dcfg: DictConfig
    saved: dict | None
    changed: dict


def start_run(out: Path, dcfg: DictConfig, schema: type, method: str,
              resumable: tuple[str, ...]) -> RunStart:  # fmt: skip
    """The :class:`RunStart` (config, its DictConfig, checkpoint or None, changed keys) of a fresh start
    (the folder must hold no run) or a resume (the folder's config, the command line
    allowed to change only ``resumable`` keys, the latest readable checkpoint of
    ``method``: None for a run killed before its first one).

    ``resume=auto``: a fresh start where the folder holds no run; otherwise a resume of a
    run made with this command's whole config (else :class:`RunError`), and
    :class:`RunDone` where that run is finished (``summary.json``) and no resumable key
    changes: the recipe prints its summary and does nothing more (no re-evaluation, no
    checkpoint rotated)."""
    from cpgrl import checkpoint
    from cpgrl.config import check_resume

    try:  # read below before the config is validated (auto is decided here)
        check_resume(dcfg.resume)
    except ValueError as err:
        raise RunError(str(err)) from None
    auto = dcfg.resume == "auto"
    if auto:  # decided here, once: the caller reads dcfg.resume after
        with open_dict(dcfg):
            dcfg.resume = bool(existing_run_files(out))
    recipe = RECIPES.get(schema.__name__)
    if not dcfg.resume:
        cfg = run_config(dcfg)  # the whole config first: a refused start writes nothing
        check_fresh(out, recipe=recipe)
        return RunStart(cfg, dcfg, None, {})
    held = recipe_of(out)
    if held in RECIPES.values() and recipe is not None and held != recipe:  # (unknown: the
        # config's own check below says what is wrong with it)
        raise RunError(f"{out} holds {whose(held)}, not a {recipe} one: resume it with "
                       f"{held}, or give {recipe} another folder")  # fmt: skip
    run_dcfg, changed = resumed_config(out, dcfg, resumable)
    check_config_file(out, schema)
    if auto:
        _refuse_another_config(out, dcfg, run_dcfg, resumable)
        summary = _read_json(out / "summary.json") if not changed else None
        if summary is not None:
            raise RunDone(summary)
    cfg = run_config(run_dcfg, schema)
    claim(out)
    if recipe is not None:
        guard(out, recipe)
    try:
        saved = checkpoint.load_latest(out / "checkpoint.pt", method)
    except checkpoint.CheckpointError as err:
        raise RunError(str(err)) from None
    if saved is not None:  # the checkpoint was made under config.yaml's config
        ck_cfg = OmegaConf.create(saved["config"])
        for key in resumable:
            OmegaConf.update(ck_cfg, key, OmegaConf.select(run_dcfg, key), merge=False)
        if to_yaml(ck_cfg) != to_yaml(run_dcfg):
            raise RunError(f"cannot resume: {out / 'config.yaml'} no longer matches the config "
                           f"its checkpoint keeps (cut short or edited by hand){_restore_hint(out)}")  # fmt: skip
    return RunStart(cfg, run_dcfg, saved, changed)
