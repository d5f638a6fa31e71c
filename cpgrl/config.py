"""Typed run configurations, registered in Hydra's ConfigStore.

One dataclass per constructor lives beside its constructor (``PhysicsConfig``,
``VirtualEnvConfig``, ``CPGConfig``, ``ActorConfig``, ...); this module assembles them
into the schemas of the experiment entry points. Hydra validates every override against
them (an unknown key or a wrong type fails before any work, naming the key), and the
library receives the dataclasses (``OmegaConf.to_object``), never a ``DictConfig``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from dataclasses import dataclass, field
from typing import Any, ClassVar

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf, open_dict

from cpgrl.algos.cpg_ac import EXPLORATIONS, UPDATES, AlgoConfig
from cpgrl.algos.cpg_ac.config import from_legacy, is_legacy
from cpgrl.algos.cpg_ac.parts import typed_part
from cpgrl.algos.critics import CriticConfig
from cpgrl.baselines.cmaes import CMAESConfig
from cpgrl.baselines.ppo import PPOConfig
from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.evaluate import EvalConfig
from cpgrl.gait import WalkCriterion
from cpgrl.protocol import ProtocolConfig
from cpgrl.robustness import BatteryConfig
from cpgrl.search import SEARCHES, SearchLoopConfig
from cpgrl.validation import check_choice, check_float, check_int, choice_enum


@dataclass
class VideoConfig:
    """Video of a controller from PyBullet's software renderer.

    Args:
        enabled: write the video at all.
        fps: frames per second (snapped to whole control steps).
        seconds: length of the video (the start of the run).
        width, height: frame size in pixels.
        format: ``"gif"`` or ``"mp4"`` (mp4 needs imageio's ffmpeg plugin).
    """

    enabled: bool = True
    fps: float = 25.0
    seconds: float = 8.0
    width: int = 320
    height: int = 240
    format: str = "gif"

    def __post_init__(self):
        check_float("video.fps", self.fps, 0.0, 120.0, lo_open=True)
        check_float("video.seconds", self.seconds, 0.0, lo_open=True)
        check_int("video.width", self.width, 16, 4096)
        check_int("video.height", self.height, 16, 4096)
        check_choice("video.format", self.format, ("gif", "mp4"))
        if self.enabled and self.format == "mp4":
            if importlib.util.find_spec("imageio_ffmpeg") is None:
                raise ValueError("video.format=mp4 needs imageio's ffmpeg plugin "
                                 "(pip install imageio-ffmpeg); use video.format=gif")  # fmt: skip


# a walk.py run longer than an hour of simulated time is a typo (1e9 ran until killed)
MAX_WALK_S = 3600.0


@dataclass
class WalkRunConfig:
    """``experiments/walk.py``: run one controller and measure its gait.

    Args:
        from_run: a finished run folder (``train.py``, ``train_cmaes.py``): replay its
            ``controller`` (``"result"``, ``"final"``, ``"first_walk"``) on the run's own
            env, CPG, walk criterion and seed (``env``, ``cpg``, ``actor``, ``criterion``
            and ``seed`` here are then ignored).
    """

    env: VirtualEnvConfig = field(default_factory=VirtualEnvConfig)
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=lambda: ActorConfig(preset="taga"))
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    video: VideoConfig = field(default_factory=VideoConfig)
    duration_s: float = 20.0
    seed: int = 0
    from_run: str | None = None
    controller: str = "result"

    def __post_init__(self):
        check_choice("controller", self.controller, ("result", "final", "first_walk"))
        check_float("duration_s", self.duration_s, 0.0, MAX_WALK_S, lo_open=True)
        check_run(self)


LOGGER_BACKENDS = ("none", "csv", "tensorboard", "wandb", "mlflow")
# the package each torchrl logger backend imports: checked with the config, before a run
# folder is claimed (a refusal after it left a folder that neither a retry nor a resume took)
LOGGER_MODULES = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}
LoggerBackend = choice_enum("LoggerBackend", LOGGER_BACKENDS)


@dataclass
class LoggerConfig:
    """Where the per-episode scalars go besides the run's own ``episodes.csv`` (always
    written: summarize.py, compare.py and resume read it), through torchrl's
    ``get_logger``.

    Args:
        backend: ``"none"`` (episodes.csv only), ``"csv"`` (torchrl's CSVLogger, one file
            per scalar under ``<run>/logs``), ``"tensorboard"`` (event files under
            ``<run>/logs``), ``"wandb"`` or ``"mlflow"`` (where installed).
        project: the wandb project / mlflow experiment.
        wandb_mode: ``"offline"`` (no network: sync later with ``wandb sync <run>/logs``)
            or ``"online"``.
        video: also log the result controller's gait video through the logger's video API.
    """

    backend: LoggerBackend = LoggerBackend.none
    project: str = "cpgrl"
    wandb_mode: str = "offline"
    video: bool = True

    def __post_init__(self):
        check_choice("logger.backend", self.backend, LOGGER_BACKENDS)
        check_choice("logger.wandb_mode", self.wandb_mode, ("offline", "online"))
        module = LOGGER_MODULES.get(str(self.backend))
        if module is not None and importlib.util.find_spec(module) is None:
            raise ValueError(f"logger={self.backend} needs its package ({module} is not "
                             f"installed): pip install {module}, or choose logger=csv / none")  # fmt: skip


@dataclass
class TrainRunConfig:
    """``experiments/train.py``: learn the feedback gains with the CPG-actor-critic. The
    defaults are the recipe's (conf/train.yaml restates none of them): the native
    backend, and the benchmark protocol's whole budget (its last mark ends the run;
    ``algo.episodes`` only caps it, and a settled result does not stop it)."""

    env: VirtualEnvConfig = field(default_factory=lambda: VirtualEnvConfig(backend="native"))
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    algo: AlgoConfig = field(
        default_factory=lambda: AlgoConfig(episodes=100_000, stop_when_settled=False)
    )
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    evaluation: EvalConfig = field(default_factory=EvalConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    seed: int = 0
    resume: Any = False  # true, false or "auto" (runfolder.start_run)
    torch_threads: int = 1  # torch and the native physics kernel (set_threads)

    def __post_init__(self):
        check_run(self)
        check_in_box(self.actor.gains, self.actor.gain_box, "actor.gain_box")  # train clips to it


@dataclass
class CMAESRunConfig:
    """``experiments/train_cmaes.py``: CMA-ES over the eight gains (the baseline)."""

    env: VirtualEnvConfig = field(default_factory=VirtualEnvConfig)
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    cmaes: CMAESConfig = field(default_factory=CMAESConfig)
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    evaluation: EvalConfig = field(default_factory=EvalConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    video: VideoConfig = field(default_factory=lambda: VideoConfig(enabled=False))
    seed: int = 0
    torch_threads: int = 1  # torch and the native physics kernel (set_threads)

    def __post_init__(self):
        check_run(self)
        check_in_box(self.actor.gains, self.cmaes.bound, "cmaes.bound")  # CMA-ES searches in it


@dataclass
class SearchRunConfig:
    """``experiments/train_search.py``: a black-box search over the eight gains
    (``search=cmaes|random|ars|pgpe|bo``, :mod:`cpgrl.search`), its loop keys ``loop.*``."""

    env: VirtualEnvConfig = field(default_factory=lambda: VirtualEnvConfig(backend="native"))
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    search: Any = None
    PARTS: ClassVar[tuple[str, ...]] = ("search",)  # chosen by kind
    loop: SearchLoopConfig = field(default_factory=SearchLoopConfig)
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    evaluation: EvalConfig = field(default_factory=EvalConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    video: VideoConfig = field(default_factory=lambda: VideoConfig(enabled=False))
    seed: int = 0
    resume: Any = False  # true, false or "auto" (runfolder.start_run)
    torch_threads: int = 1  # torch and the native physics kernel (set_threads)

    def __post_init__(self):
        self.search = typed_part("search", self.search, SEARCHES, "cmaes")
        check_run(self)
        check_in_box(self.actor.gains, self.loop.bound, "loop.bound")  # the search's box


@dataclass
class PPORunConfig:
    """``experiments/train_ppo.py``: TorchRL's PPO on the torque or the virtual env, or
    CPG-PPO (``ppo.env=cpg``: the feedback actor from ``actor``'s initial gains)."""

    env: VirtualEnvConfig = field(default_factory=lambda: VirtualEnvConfig(backend="native"))
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    evaluation: EvalConfig = field(default_factory=EvalConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    video: VideoConfig = field(default_factory=lambda: VideoConfig(enabled=False))
    seed: int = 0
    resume: Any = False  # true, false or "auto" (runfolder.start_run)
    torch_threads: int = 1  # torch and the native physics kernel (set_threads)

    def __post_init__(self):
        check_run(self)
        default = VirtualEnvConfig.__dataclass_fields__["n_substeps"].default
        if str(self.ppo.env) == "torque" and self.env.n_substeps != default:
            # the body env's control interval is ppo.n_substeps: env.n_substeps did nothing
            raise ValueError(f"env.n_substeps={self.env.n_substeps} is the virtual system's "
                             "control interval; ppo.env=torque steps the body env at "
                             "ppo.n_substeps (5 ms by default): set that instead")  # fmt: skip


@dataclass
class RobustnessRunConfig:
    """``experiments/robustness.py``: the robustness battery on one controller.

    Args:
        actor: the controller's gains (ignored with ``from_run``).
        from_run: a run folder: its controller (``controller``) and its env and CPG.
        controller: ``"result"``, ``"final"`` or ``"first_walk"``.
    """

    env: VirtualEnvConfig = field(default_factory=VirtualEnvConfig)
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=lambda: ActorConfig(preset="taga"))
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    from_run: str | None = None
    controller: str = "result"
    seed: int = 0

    def __post_init__(self):
        check_choice("controller", self.controller, ("result", "final", "first_walk"))
        check_run(self)


# The largest run seed: torch's CPU generator keeps 32 bits of a seed and cma's
# (numpy's legacy) seed must be below 2**32, and CMA-ES is seeded with seed + 1; a larger
# seed would silently repeat a smaller one or fail deep inside a library.
MAX_SEED = 2**32 - 2


def check_run(cfg) -> None:
    """What every recipe's config must satisfy beyond its parts' own checks: the seed's
    range, the resume value, the threads, the CPG's stability at the physics step."""
    check_int("seed", cfg.seed, 0, MAX_SEED)
    if hasattr(cfg, "resume"):
        check_resume(cfg.resume)
    if hasattr(cfg, "torch_threads"):
        check_int("torch_threads", cfg.torch_threads, 1, 256)
    if hasattr(cfg, "cpg") and hasattr(cfg, "env"):
        cfg.cpg.check_step(cfg.env.physics.dt)
    if getattr(getattr(cfg, "cpg", None), "learnable", None):
        # the env integrates the CPG in its compiled kernel from the config's constants:
        # MatsuokaCPG's nn.Parameters reach no recipe, so the key would do nothing
        raise ValueError(f"cpg.learnable={list(cfg.cpg.learnable)}: no recipe learns the CPG's "
                         "own parameters (the env integrates it from cpg.*'s constants); it is "
                         "for MatsuokaCPG in a user's own gradient loop: leave it empty here")  # fmt: skip


def check_resume(value) -> None:
    """``resume`` must be true, false or ``"auto"`` (:func:`cpgrl.recipes.runfolder.start_run`)."""
    if not (isinstance(value, bool) or value == "auto"):
        raise ValueError(f"resume must be true, false or auto, got {value!r}")


def check_in_box(gains, box: float, key: str) -> None:
    """Initial gains (``None``: a preset's, all inside) outside the box the learner keeps
    them in would run one episode unclipped and then be clipped without a word: refused
    instead."""
    out = [f"a{i + 1}={g:g}" for i, g in enumerate(gains or []) if abs(float(g)) > box]
    if out:
        raise ValueError(f"actor.gains must lie in [-{box:g}, {box:g}] ({key}), the box the "
                         f"learner keeps them in; got {', '.join(out)}")  # fmt: skip


def register_configs() -> ConfigStore:
    """Store the schemas (idempotent); the yaml files in ``conf/`` build on them."""
    cs = ConfigStore.instance()
    # the learner's parts: one group option per registered kind, typed by its dataclass
    for group, registry in (("algo/exploration", EXPLORATIONS), ("algo/update", UPDATES)):
        for kind, part in registry.items():
            cs.store(group=group, name=kind, node=part.Config)
    cs.store(name="walk_schema", node=WalkRunConfig)
    cs.store(name="train_schema", node=schema_node(TrainRunConfig))
    cs.store(name="cmaes_schema", node=CMAESRunConfig)
    for kind, part in SEARCHES.items():
        cs.store(group="search", name=kind, node=part.Config)
    cs.store(name="search_schema", node=schema_node(SearchRunConfig))
    cs.store(name="ppo_schema", node=PPORunConfig)
    cs.store(name="robustness_schema", node=RobustnessRunConfig)
    return cs


def schema_node(schema: type) -> DictConfig:
    """``schema`` as the typed node a config is merged into, its parts chosen by kind
    (``AlgoConfig.PARTS``: ``algo.exploration``, ``algo.update``) left open (None): a
    dataclass instance fills them with the default kinds' configs, into which another
    kind's config would not merge. The chosen option (Hydra's group, or a saved
    config's mapping) fills them; ``AlgoConfig`` types a mapping by its ``kind``."""
    node = OmegaConf.structured(schema)

    def walk(n):
        parts = getattr(OmegaConf.get_type(n), "PARTS", ())
        for key in n.keys():
            if key in parts:
                n[key] = None
            elif isinstance(n._get_node(key), DictConfig):
                walk(n._get_node(key))

    walk(node)
    return node


def unknown_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    """Keys of ``cfg`` that its schema does not have (``+algo.bogus=3`` adds one past
    Hydra's struct check, and ``OmegaConf.to_object`` would keep it silently)."""
    schema = OmegaConf.get_type(cfg)
    if not dataclasses.is_dataclass(schema):
        return []
    fields = {f.name for f in dataclasses.fields(schema)}
    bad = []
    for key in cfg.keys():
        if key not in fields:
            bad.append(prefix + str(key))
        elif isinstance(cfg._get_node(key), DictConfig):
            bad += unknown_keys(cfg._get_node(key), f"{prefix}{key}.")
    return bad


def typed(cfg: DictConfig, schema: type) -> DictConfig:
    """A plain config (a saved ``config.yaml``) merged into its typed ``schema``: types are
    checked and unknown keys refused, as when Hydra composes it. A train.py folder written
    before the learner had parts reads in today's layout (``cpg_ac.config.from_legacy``),
    one with a ``cpg.learnable`` (which no recipe ever learned) without it, and one with
    the old ``algo.result_rank`` (before the benchmark protocol) without that."""
    algo = cfg.get("algo") if isinstance(cfg, DictConfig) else None
    if isinstance(algo, DictConfig) and is_legacy(algo):
        cfg = cfg.copy()
        cfg.algo = from_legacy(OmegaConf.to_container(algo, resolve=False))
    if OmegaConf.select(cfg, "algo.result_rank", default=None) is not None:
        # a folder written before the benchmark protocol (issue 33): the result was ranked
        # by one push phase then; it replays, but does not resume (no budget ledger)
        cfg = cfg.copy()
        with open_dict(cfg):
            del cfg.algo["result_rank"]
    if OmegaConf.select(cfg, "cpg.learnable", default=None):
        # a folder written before cpg.learnable was refused: the key did nothing (check_run)
        cfg = cfg.copy()
        cfg.cpg.learnable = []
    return OmegaConf.merge(schema_node(schema), cfg)


def to_dataclass(cfg: DictConfig):
    """The typed dataclass tree of a composed config (runs each ``__post_init__``).

    Raises:
        ValueError: naming any key the schema does not know.
    """
    bad = unknown_keys(cfg)
    if bad:
        raise ValueError(f"unknown config keys {bad}: not in the schema "
                         f"{OmegaConf.get_type(cfg).__name__}; check the spelling")  # fmt: skip
    try:
        return OmegaConf.to_object(cfg)
    except ValueError as err:
        raise ValueError(full_key(str(err), cfg)) from None


def full_key(message: str, cfg: DictConfig) -> str:
    """``message`` with its leading key as the user types it in ``cfg``: a part usable
    alone names its own keys (``NGnetConfig``: ``ngnet.lam``), and inside a run's config
    it sits deeper (``critic.ngnet.lam``). Unchanged where the key is already a full one,
    or where its group stands at more than one place."""
    head = message.split(" ", 1)[0]
    group = head.split(".", 1)[0]
    if "." not in head or group in cfg:
        return message
    places = []

    def walk(node, prefix):
        for k in node.keys():
            child = node._get_node(k)
            if isinstance(child, DictConfig):
                if k == group:
                    places.append(prefix)
                walk(child, f"{prefix}{k}.")

    walk(cfg, "")
    return places[0] + message if len(places) == 1 else message


register_configs()
