"""Typed run configurations, registered in Hydra's ConfigStore.

One dataclass per constructor lives beside its constructor (``PhysicsConfig``,
``VirtualEnvConfig``, ``CPGConfig``, ``ActorConfig``, ...); this module assembles them
into the schemas of the experiment entry points. Hydra validates every override against
them (an unknown key or a wrong type fails before any work, naming the key), and the
library receives the dataclasses (``OmegaConf.to_object``), never a ``DictConfig``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from cpgrl.cpg.feedback import ActorConfig
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig
from cpgrl.gait import WalkCriterion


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


@dataclass
class WalkRunConfig:
    """``experiments/walk.py``: run one controller and measure its gait."""

    env: VirtualEnvConfig = field(default_factory=VirtualEnvConfig)
    cpg: CPGConfig = field(default_factory=CPGConfig)
    actor: ActorConfig = field(default_factory=lambda: ActorConfig(preset="taga"))
    criterion: WalkCriterion = field(default_factory=WalkCriterion)
    video: VideoConfig = field(default_factory=VideoConfig)
    duration_s: float = 20.0
    seed: int = 0


def register_configs() -> ConfigStore:
    """Store the schemas (idempotent); the yaml files in ``conf/`` build on them."""
    cs = ConfigStore.instance()
    cs.store(name="walk_schema", node=WalkRunConfig)
    return cs


def to_dataclass(cfg: DictConfig):
    """The typed dataclass tree of a composed config (runs each ``__post_init__``)."""
    return OmegaConf.to_object(cfg)


register_configs()
