"""What every recipe does to its Hydra run folder: find it, save the resolved config,
and end with a JSON file that is also the last stdout line."""

from __future__ import annotations

import json
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf


def run_folder() -> Path:
    """The Hydra run (or multirun job) folder."""
    return Path(HydraConfig.get().runtime.output_dir)


def save_config(out: Path, dcfg: DictConfig) -> str:
    """Write ``config.yaml`` (resolved) and return its text."""
    text = OmegaConf.to_yaml(dcfg, resolve=True)
    (out / "config.yaml").write_text(text)
    return text


def finish(out: Path, result: dict, name: str = "summary.json") -> None:
    """Write ``result`` to ``out/name`` and print it as the last stdout line."""
    (out / name).write_text(json.dumps(result, indent=2))
    print(json.dumps(result))
