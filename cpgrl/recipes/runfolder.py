"""What every recipe does to its Hydra run folder: find it, start or resume a run in it,
write files atomically, and end with a JSON file that is also the last stdout line.

A run folder holds one run. A fresh start into a folder that already holds one is
refused; ``resume=true`` continues the run with the config saved in the folder (the
command line's values are compared with it: only the keys a recipe lists as safe to
change, such as ``algo.episodes``, may differ; any other difference is refused, naming
each key). ``resume=auto`` resumes where the folder holds a run and starts afresh where
it does not: what a sweep interrupted part way needs, run again with the same command
(``experiments/reproduce.py`` passes it). Every start is recorded in ``invocations.jsonl``.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import math
import os
import signal
import sys
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

# files that mean "a run lives here" (Hydra's own log and .hydra/ do not)
RUN_FILES = ("config.yaml", "episodes.csv", "checkpoint.pt", "checkpoint.prev.pt",
             "summary.json", "logs")  # fmt: skip


class RunDone(Exception):
    """``resume=auto`` found the run finished (its ``summary.json``) with the config this
    command composes: nothing to do. ``summary`` is the file's content, for the recipe to
    print as its last stdout line."""

    def __init__(self, summary: dict):
        super().__init__("the run is finished")
        self.summary = summary


class RunError(Exception):
    """A problem with the run folder or the command line, reported as one line."""


def run_config(dcfg: DictConfig, schema: type | None = None):
    """The validated dataclass config of ``dcfg`` (a composed config, or a saved one
    given with its ``schema``); any bad value is a :class:`RunError` naming the key."""
    from omegaconf.errors import OmegaConfBaseException

    from cpgrl.config import to_dataclass, typed

    try:
        return to_dataclass(dcfg if schema is None else typed(dcfg, schema))
    except (ValueError, OmegaConfBaseException) as err:
        raise RunError(f"invalid config: {err}") from None


def run_folder() -> Path:
    """The Hydra run (or multirun job) folder."""
    return Path(HydraConfig.get().runtime.output_dir)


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


def _refuse_if_run(out: Path, resumable: bool) -> None:
    found = existing_run_files(out)
    if found:
        how = (f"continue it with 'resume=true hydra.run.dir={out}' (a sweep: its own "
               "command with resume=auto), or give" if resumable
               else "this recipe has no resume: give")  # fmt: skip
        raise RunError(f"{out} already holds a run ({', '.join(found)}): {how} a new "
                       "hydra.run.dir (or delete the folder) to start afresh")  # fmt: skip


def check_fresh(out: Path, resumable: bool = True) -> None:
    """Refuse a fresh start into a folder that already holds a run or is in use, then
    hold it (:func:`claim`; checked again once held, for a start racing this one).
    ``resumable``: whether the refusal may suggest ``resume=true``."""
    _refuse_if_run(out, resumable)
    claim(out)
    _refuse_if_run(out, resumable)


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
    try:
        saved = OmegaConf.create(path.read_text())
    except Exception as err:  # a corrupt file, reported as such
        raise RunError(f"cannot resume: {path} is unreadable ({err})") from err
    changed, refused = {}, []
    for ov in command_overrides() if overrides is None else overrides:
        key = ov.split("=", 1)[0].lstrip("+~")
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


def record_invocation(out: Path, **fields) -> None:
    """Append one line to ``invocations.jsonl``: when, the command, and ``fields``."""
    line = {"time": datetime.datetime.now().isoformat(timespec="seconds"),
            "argv": sys.argv, **fields}  # fmt: skip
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


def start_run(out: Path, dcfg: DictConfig, schema: type, method: str,
              resumable: tuple[str, ...]) -> tuple:  # fmt: skip
    """``(config, its DictConfig, checkpoint or None, changed keys)`` of a fresh start
    (the folder must hold no run) or a resume (the folder's config, the command line
    allowed to change only ``resumable`` keys, the latest readable checkpoint of
    ``method``: None for a run killed before its first one).

    ``resume=auto``: a fresh start where the folder holds no run; otherwise a resume of a
    run made with this command's whole config (else :class:`RunError`), and
    :class:`RunDone` where that run is finished (``summary.json``) and no resumable key
    changes: the recipe prints its summary and does nothing more (no re-evaluation, no
    checkpoint rotated)."""
    from cpgrl import checkpoint

    if not (isinstance(dcfg.resume, bool) or dcfg.resume == "auto"):
        raise RunError(f"resume must be true, false or auto (got {dcfg.resume!r})")
    auto = dcfg.resume == "auto"
    if auto:  # decided here, once: the caller reads dcfg.resume after
        with open_dict(dcfg):
            dcfg.resume = bool(existing_run_files(out))
    if not dcfg.resume:
        check_fresh(out)
        return run_config(dcfg), dcfg, None, {}
    run_dcfg, changed = resumed_config(out, dcfg, resumable)
    if auto:
        _refuse_another_config(out, dcfg, run_dcfg, resumable)
        summary = _read_json(out / "summary.json") if not changed else None
        if summary is not None:
            raise RunDone(summary)
    cfg = run_config(run_dcfg, schema)
    claim(out)
    try:
        saved = checkpoint.load_latest(out / "checkpoint.pt", method)
    except checkpoint.CheckpointError as err:
        raise RunError(str(err)) from None
    if saved is not None:  # the checkpoint was made under config.yaml's config
        ck_cfg = OmegaConf.create(saved["config"])
        for key in resumable:
            OmegaConf.update(ck_cfg, key, OmegaConf.select(run_dcfg, key), merge=False)
        if to_yaml(ck_cfg) != to_yaml(run_dcfg):
            raise RunError(f"{out / 'config.yaml'} no longer matches the config its checkpoint "
                           "was made with (edited by hand?); restore it to resume")  # fmt: skip
    return cfg, run_dcfg, saved, changed
