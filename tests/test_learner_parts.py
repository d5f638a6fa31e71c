"""The learner as parts (issue 31): a new actor update is one module and one preset, a
key of another part cannot be written, and the rooms import only through their doors
(docs/architecture.md, "The learner's rooms and their doors")."""

from __future__ import annotations

import ast
import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cpgrl.algos.cpg_ac import AlgoConfig
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
PKG = ROOT / "cpgrl" / "algos" / "cpg_ac"

# tests/doubles/ascent_flip.py registered, then the real train.py recipe on its preset
# (tests/doubles/conf/algo/flipped.yaml, found through Hydra's search path) and on the
# paper's update at the same step (SGD, lr 1): one episode each, seed 0
TWO_RUNS = """
import sys
from pathlib import Path
sys.path[:0] = [{tests!r}, {doubles!r}]
import ascent_flip  # the new update: one module
from cpgrl.config import register_configs
register_configs()
from identity import BASE, run_train
out = Path({out!r})
common = [*BASE, "algo.episodes=1", "algo.eval_every=1000", "algo.eval_min_gap=1000"]
(out / "flip").mkdir(); (out / "dq_du").mkdir()
run_train([*common, "algo=flipped", "hydra.searchpath=[file://{conf}]"], out / "flip")
run_train([*common, "algo.update.optimizer=sgd", "algo.update.lr=1.0"], out / "dq_du")
"""


def _first_row(path: Path) -> dict:
    with open(path, newline="") as f:
        return next(csv.DictReader(f))


def test_a_new_update_is_one_module_and_one_preset(tmp_path):
    """The double's first step is exactly the paper's first step negated: the same
    rollout and critic pass (the actor is the same before its first step), the gradient
    of the opposite sign, plain SGD of the same rate. Its own metric reaches the
    episodes.csv header, and the run record names its part."""
    code = TWO_RUNS.format(tests=str(TESTS), doubles=str(TESTS / "doubles"), out=str(tmp_path),
                           conf=str(TESTS / "doubles" / "conf"))  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    flip, paper = (
        _first_row(tmp_path / "flip" / "episodes.csv"),
        _first_row(tmp_path / "dq_du" / "episodes.csv"),
    )
    assert "flipped_norm" in flip and "dq_du_norm" not in flip
    assert flip["flipped_norm"] == paper["dq_du_norm"] and flip["q_mean"] == paper["q_mean"]
    start = FeedbackActor(ActorConfig(preset="random_small", seed=0)).gains.detach().double()
    a_flip = torch.tensor([float(flip[f"a{i}"]) for i in range(1, 9)], dtype=torch.float64)
    a_paper = torch.tensor([float(paper[f"a{i}"]) for i in range(1, 9)], dtype=torch.float64)
    assert (a_paper - start).abs().max() > 1e-2  # the step moved the gains
    torch.testing.assert_close(a_flip - start, -(a_paper - start), rtol=0, atol=1e-6)
    summary = json.loads((tmp_path / "flip" / "summary.json").read_text())
    assert summary["variant"] == "dq_du_flipped/action" and summary["method"] == "cpg_actor_critic"


def _compose(overrides):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="cpgrl.conf", version_base="1.3"):
        return compose("train", overrides=overrides)


@pytest.mark.parametrize("override, key", [
    ("algo.update.lr=0.1", "lr"),  # the natural step has no learning rate
    ("algo.update.window=5", "window"),  # compatible's key
    ("algo.update.optimizer=sgd", "optimizer"),
])  # fmt: skip
def test_a_key_of_another_part_is_refused_by_name(override, key):
    """Set, a key the chosen kind does not have fails as Hydra composes; added (``+``),
    as the config is typed, before any work: both name it."""
    from hydra.errors import ConfigCompositionException

    from cpgrl.config import to_dataclass

    with pytest.raises(
        ConfigCompositionException, match=rf"Could not override 'algo\.update\.{key}'"
    ):
        _compose(["algo=cpg_nac", override])
    with pytest.raises(ValueError, match=rf"unknown config keys \['algo\.update\.{key}'\]"):
        to_dataclass(_compose(["algo=cpg_nac", f"+{override}"]))


def test_a_flag_from_before_the_parts_is_refused():
    """The flat keys of the old AlgoConfig are gone: ``algo.actor_lr`` names nothing."""
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="actor_lr"):
        _compose(["algo.actor_lr=0.1"])


def test_a_saved_config_is_typed_by_its_kind():
    """A run's config.yaml gives the parts as mappings: typed by their kind, a foreign
    key named with its full path."""
    algo = AlgoConfig(update={"kind": "natural", "step": 0.2},
                      exploration={"kind": "action", "corr": 0.5})  # fmt: skip
    assert (type(algo.update).__name__, algo.update.step, algo.method) == (
        "NaturalConfig",
        0.2,
        "cpg_nac",
    )
    assert algo.exploration.corr == 0.5 and algo.variant == "natural/action"
    with pytest.raises(
        ValueError, match=r"algo\.exploration\.corr does not apply to algo\.exploration=gains"
    ):
        AlgoConfig(exploration={"kind": "gains", "corr": 0.5})
    with pytest.raises(ValueError, match=r"algo\.update\.kind must be one of"):
        AlgoConfig(update={"kind": "sarsa"})


def test_the_group_options_are_the_registered_kinds():
    from cpgrl.algos.cpg_ac import EXPLORATIONS, UPDATES

    cfg = _compose(["algo/update=pair", "algo/exploration=gains", "algo.exploration.antithetic=true",
                    "algo.rollout_batch=2", "algo.episodes_per_update=2"])  # fmt: skip
    # (a DictConfig's .update is dict's method: the key reads as cfg.algo["update"])
    assert cfg.algo["update"].kind == "pair" and cfg.algo.exploration.kind == "gains"
    assert {"dq_du", "advantage", "pair", "natural", "compatible"} <= set(UPDATES)
    assert set(EXPLORATIONS) == {"action", "gains"}


# docs/architecture.md's "may import" column, as module prefixes each room must not import
FORBIDDEN = {
    "exploration.py": ("cpgrl.algos.cpg_ac.loop", "cpgrl.algos.cpg_ac.updates", "cpgrl.protocol"),
    "updates": ("cpgrl.algos.cpg_ac.loop", "cpgrl.protocol", "cpgrl.algos.cpg_ac.exploration",
                "cpgrl.algos.cpg_ac.config"),
    "parts.py": ("cpgrl.",),
}  # fmt: skip


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_the_rooms_import_only_through_their_doors():
    # the result tracker (cpgrl.protocol) is shared with the search baselines: it knows
    # no learner
    assert not any(m.startswith("cpgrl.algos") for m in _imports(PKG.parents[1] / "protocol.py"))
    for path in PKG.rglob("*.py"):
        mods = _imports(path)
        assert not any(m.startswith("cpgrl.recipes") for m in mods), path  # I/O is injected
        room = "updates" if path.parent.name == "updates" else path.name
        for bad in FORBIDDEN.get(room, ()):
            assert not any(m.startswith(bad) for m in mods), f"{path.name} imports {bad}"


# the group a yaml file of conf/ fills, and its schema; the keys that name the option
GROUPS = {"env": "cpgrl.envs.virtual.VirtualEnvConfig", "cpg": "cpgrl.cpg.network.CPGConfig",
          "actor": "cpgrl.cpg.feedback.ActorConfig", "critic": "cpgrl.algos.critics.CriticConfig",
          "logger": "cpgrl.config.LoggerConfig", "algo": "cpgrl.algos.cpg_ac.AlgoConfig"}  # fmt: skip
SELECTORS = {"preset", "backend", "kind"}


def _restated(yaml_node, default, prefix=""):
    from omegaconf import DictConfig, OmegaConf

    same = []
    for key in yaml_node:
        if key == "defaults" or key in SELECTORS or OmegaConf.is_interpolation(yaml_node, key):
            continue
        value = yaml_node[key]
        if isinstance(value, DictConfig):
            same += _restated(value, default[key], f"{prefix}{key}.")
        elif value == default[key]:
            same.append(f"{prefix}{key}")
    return same


def test_no_preset_restates_a_default():
    """Defaults live in the dataclasses: a yaml value equal to its dataclass's default is
    a second copy that an edit of the default would silently not reach. (Each algo
    preset is compared with the dataclasses of the parts it selects.)"""
    import importlib

    from omegaconf import OmegaConf

    from cpgrl.algos.cpg_ac import EXPLORATIONS, UPDATES

    bad = []
    for group, dotted in GROUPS.items():
        module, name = dotted.rsplit(".", 1)
        schema = getattr(importlib.import_module(module), name)
        for path in sorted((ROOT / "conf" / group).glob("*.yaml")):
            y = OmegaConf.load(path)
            default = OmegaConf.structured(schema)
            if group == "algo":  # the parts its defaults list selects
                picks = {k: v for d in y.get("defaults", []) if not isinstance(d, str)
                         for k, v in d.items()}  # fmt: skip
                for room, registry in (("exploration", EXPLORATIONS), ("update", UPDATES)):
                    default[room] = OmegaConf.structured(registry[picks[room]].Config)
            bad += [f"{path.relative_to(ROOT)}: {k}" for k in _restated(y, default)]
    assert not bad, f"yaml values equal to their dataclass defaults: {bad}"


def test_resume_refuses_another_part(tmp_path):
    """``resume=true algo/update=natural`` on a dq_du run: the group override selects the
    node at algo.update, which differs from the run's; refused, naming it (it was read as
    the key 'algo/update', found in neither config, and the run went on as it was)."""
    from omegaconf import OmegaConf

    from cpgrl.recipes.runfolder import RunError, resumed_config

    OmegaConf.save(_compose([]), tmp_path / "config.yaml")
    current = _compose(["algo/update=natural"])
    with pytest.raises(RunError, match=r"algo\.update \(\{'kind': 'dq_du'"):
        resumed_config(tmp_path, current, ("algo.episodes",), overrides=["algo/update=natural"])
    same, changed = resumed_config(tmp_path, _compose([]), ("algo.episodes",),
                                   overrides=["algo/update=dq_du"])  # fmt: skip
    assert changed == {} and same.algo["update"].kind == "dq_du"


def test_the_legacy_reader_keeps_what_mattered_and_refuses_what_has_no_counterpart():
    """from_legacy (the flat algo of a folder written before the parts): the natural
    update's grad_normalize turned its step with several episodes per update, so it
    stays (normalize); cpg_nac with the advantage signal ran an update that no part is:
    refused, not silently read as the natural update."""
    from cpgrl.algos.cpg_ac.config import from_legacy

    got = from_legacy({"name": "cpg_nac", "grad_normalize": "sum", "natural_step": 0.2,
                       "actor_lr": 9.0, "noise_sigma": 0.3, "episodes": 5})  # fmt: skip
    assert got == {"exploration": {"kind": "action", "sigma": 0.3, "corr": 0.0},
                   "update": {"kind": "natural", "step": 0.2, "normalize": "sum"},
                   "episodes": 5}  # fmt: skip
    assert AlgoConfig(**got).update.normalize == "sum"
    with pytest.raises(ValueError, match="no counterpart"):
        from_legacy({"name": "cpg_nac", "actor_signal": "advantage"})
    assert AlgoConfig(update="natural").update.step == 0.1  # a kind alone: its defaults


def test_an_old_folder_is_labelled_and_replayed_as_it_ran(tmp_path):
    """compare.py names an old cpg_nac folder whose summary predates "method" by its
    config's algo.name; a folder with the cpg.learnable that no recipe learned still
    replays (the key is dropped on reading, refused only for a new run)."""
    import shutil

    from omegaconf import OmegaConf

    import cpgrl
    from cpgrl.recipes.compare import label

    run = tmp_path / "old"
    shutil.copytree(TESTS / "data" / "legacy" / "nac_compatible", run)
    summary = json.loads((run / "summary.json").read_text())
    assert label({k: v for k, v in summary.items() if k != "method"}, run) == "cpg_nac"
    cfg = OmegaConf.load(run / "config.yaml")
    cfg.cpg.learnable = ["beta"]
    OmegaConf.save(cfg, run / "config.yaml")
    assert list(cpgrl.load_controller(run).actor.gains) == summary["result_gains"]
