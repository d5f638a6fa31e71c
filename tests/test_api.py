"""The public API: make_env, the top-level exports, and the README's Python example."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

import cpgrl

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("kind,n_action,dt", [("virtual", 12, 0.03), ("body", 6, 0.005)])
def test_make_env_builds_the_torchrl_env(kind, n_action, dt):
    env = cpgrl.make_env(kind, batch_size=(2,), episode_s=1.0)
    assert isinstance(env, cpgrl.TagaBipedEnv) and env.batch_size == torch.Size([2])
    assert env.action_spec.shape == (2, n_action)
    assert env.config.control_dt == pytest.approx(dt) and env.config.episode_s == 1.0
    check_env_specs(env)


def test_make_env_takes_nested_and_dotted_overrides():
    env = cpgrl.make_env("virtual", terrain={"kind": "slope", "slope_deg": 2.0},
                         **{"physics.dt": 0.001}, backend="native")  # fmt: skip
    assert env.config.terrain.kind == "slope" and env.config.terrain.slope_deg == 2.0
    assert env.config.backend == "native"


@pytest.mark.parametrize("kind,kw,match", [
    ("virtual", {"episodez": 3}, "episodez"),
    ("virtual", {"physics.dtt": 1}, "dtt"),
    ("virtual", {"episode_s": -1.0}, "episode_s"),
    ("legs", {}, "kind must be one of"),
    ("body", {"cpg": cpgrl.CPGConfig()}, "virtual env"),
])  # fmt: skip
def test_make_env_names_what_is_wrong(kind, kw, match):
    with pytest.raises(ValueError, match=match):
        cpgrl.make_env(kind, **kw)


def readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README.md has no ```python block"
    return blocks[0]


def test_the_readme_example_runs_and_walks(capsys):
    exec(compile(readme_example(), "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "walks: True" in out  # Taga's gains pass the walk test (docs/physics.md)
    moved = float(re.search(r"hip moved ([-\d.]+) m", out).group(1))
    assert 3.0 < moved < 4.5  # 3 s at about 1.3 m/s
