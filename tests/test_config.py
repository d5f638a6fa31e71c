"""Every config composes into its typed schema; bad overrides fail naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf.errors import OmegaConfBaseException

import cpgrl.config as config

CONF = str(Path(__file__).resolve().parents[1] / "conf")
PRIMARY = sorted(p.stem for p in Path(CONF).glob("*.yaml"))


def load(name, overrides=()):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


@pytest.mark.parametrize("name", PRIMARY)
def test_every_primary_config_composes_to_dataclasses(name):
    cfg = config.to_dataclass(load(name))
    assert type(cfg).__module__ == "cpgrl.config"


def test_walk_overrides_reach_the_dataclasses():
    cfg = config.to_dataclass(load("walk", ["cpg.u0=6.0", "actor.gains=[1,2,3,4,5,6,7,8]"]))
    assert cfg.cpg.u0 == 6.0 and cfg.actor.gains == [1, 2, 3, 4, 5, 6, 7, 8]
    assert cfg.env.physics.dt == 1e-3 and cfg.env.n_substeps == 30


@pytest.mark.parametrize(
    "override,key",
    [("env.n_substepz=3", "n_substepz"), ("duration_s=abc", "duration_s"), ("cpg.u0=[1]", "u0")],
)
def test_bad_overrides_fail_naming_the_key(override, key):
    with pytest.raises((ConfigCompositionException, OmegaConfBaseException)) as err:
        load("walk", [override])
    assert key in str(err.value) + str(err.value.__cause__)


def test_bad_values_fail_in_post_init():
    with pytest.raises(ValueError, match="actor.preset must be one of"):
        config.to_dataclass(load("walk", ["actor.preset=tagga"]))
    with pytest.raises(ValueError, match="integrator"):
        config.to_dataclass(load("walk", ["cpg.integrator=midpoint"]))


@pytest.mark.parametrize(
    "preset,target", [("local_parallel", "JoblibLauncher"), ("slurm", "SlurmLauncher")]
)
def test_sweep_presets_pick_their_launcher(preset, target):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"+sweep={preset}"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith(target)
    assert str(cfg.hydra.sweeper.params.seed) == "0,1,2,3,4"


def test_batched_learner_preset_and_its_constraint():
    cfg = config.to_dataclass(load("train", ["algo=batched8"]))
    assert (cfg.algo.rollout_batch, cfg.algo.episodes_per_update) == (8, 8)
    assert cfg.algo.update.lr == 0.05
    with pytest.raises(ValueError, match="rollout_batch"):
        config.to_dataclass(load("train", ["algo=batched8", "algo.episodes_per_update=4"]))


def test_the_config_groups_compose_to_what_they_say():
    """Each group option reaches the dataclasses with its own values."""
    full = config.to_dataclass(load("train", ["critic=ngnet_full"]))
    assert full.critic.features == ["cpg_u", "cpg_v", "hip_z", "hip_vel", "theta", "dtheta",
                                    "action_delta_flexor"]  # fmt: skip
    assert full.critic.in_dim == 41
    reduced = config.to_dataclass(load("train"))
    assert reduced.critic.in_dim == 19 and reduced.critic.features[-2] == "contact"
    zero = config.to_dataclass(load("train", ["actor=zero"]))
    assert zero.actor.preset == "zero"
    from cpgrl.cpg.feedback import initial_gains

    assert initial_gains(zero.actor).abs().sum() == 0
    assert config.to_dataclass(load("train")).logger.backend == "none"  # episodes.csv only
    import importlib.util

    for backend in ("csv", "tensorboard", "wandb", "mlflow"):
        module = config.LOGGER_MODULES.get(backend)
        if module is None or importlib.util.find_spec(module) is not None:
            assert (
                config.to_dataclass(load("train", [f"logger={backend}"])).logger.backend == backend
            )
        else:  # its package is absent: refused with the config, before a folder is claimed
            with pytest.raises(ValueError, match=f"logger={backend} needs its package"):
                config.to_dataclass(load("train", [f"logger={backend}"]))
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        swept = compose(config_name="train", overrides=["+sweep=seeds5"], return_hydra_config=True)
    assert str(swept.hydra.sweeper.params.seed) == "0,1,2,3,4"
    assert swept.hydra.launcher._target_.endswith("BasicLauncher")


def test_world_options_compose():
    cfg = config.to_dataclass(load("walk", ["env.terrain.kind=slope", "env.terrain.slope_deg=-4",
                                           "env.perturbations=[{kind:push,time_s:5,value:40}]",
                                           "env.reward.preset=locomotion"]))  # fmt: skip
    assert cfg.env.terrain.slope_deg == -4.0 and cfg.env.perturbations[0].value == 40.0
    assert cfg.env.reward.terms == ("reward_forward", "reward_alive", "reward_ctrl")


@pytest.mark.parametrize("override,choices", [
    ("env.backend=nativ", "[bullet, native]"),
    ("env.reward.preset=gym", "[paper, locomotion, walker]"),
    ("env.terrain.kind=hills", "[flat, slope, steps, uneven]"),
    ("logger.backend=neptune", "[none, csv, tensorboard, wandb, mlflow]"),
])  # fmt: skip
def test_a_choice_outside_its_enum_names_the_choices(override, choices):
    with pytest.raises(ConfigCompositionException) as err:
        load("train", [override])
    assert f"expected one of {choices}" in str(err.value.__cause__)


def test_a_learner_part_outside_its_group_names_the_options():
    """The learner's parts are group options (algo/update, algo/exploration): an unknown
    one is refused listing the options, and a key of another kind's part naming the key."""
    with pytest.raises(ConfigCompositionException) as err:
        load("train", ["algo/update=ppo"])
    assert "Available options in 'algo/update'" in str(err.value)
    assert all(kind in str(err.value) for kind in ("dq_du", "natural", "compatible"))
    with pytest.raises(ConfigCompositionException) as err:
        load("train", ["algo/update=natural", "algo.update.lr=0.1"])
    assert "Key 'lr' not in 'NaturalConfig'" in str(err.value.__cause__)


def test_a_learnable_cpg_is_refused_by_the_recipes():
    """cpg.learnable makes MatsuokaCPG's constants nn.Parameters; the env integrates the
    CPG in its kernel from the config, so in a recipe the key did nothing: refused."""
    from cpgrl.config import TrainRunConfig
    from cpgrl.cpg.network import CPGConfig, MatsuokaCPG

    with pytest.raises(ValueError, match=r"cpg\.learnable=\['beta'\]: no recipe learns"):
        TrainRunConfig(cpg=CPGConfig(learnable=["beta"]))
    assert any(n.endswith("beta") for n, _ in MatsuokaCPG(CPGConfig(learnable=["beta"])).named_parameters())


def test_ppo_torque_refuses_the_virtual_control_interval():
    """ppo.env=torque steps the body env at ppo.n_substeps; env.n_substeps was silently
    ignored there (issue 31): refused, naming the key that applies."""
    from cpgrl.baselines.ppo import PPOConfig
    from cpgrl.config import PPORunConfig
    from cpgrl.envs.virtual import VirtualEnvConfig

    with pytest.raises(ValueError, match=r"env\.n_substeps=10 .*ppo\.n_substeps"):
        PPORunConfig(env=VirtualEnvConfig(n_substeps=10, backend="native"), ppo=PPOConfig(env="torque"))
    assert PPORunConfig(env=VirtualEnvConfig(n_substeps=10, backend="native"),
                        ppo=PPOConfig(env="virtual")).env.n_substeps == 10  # fmt: skip


@pytest.mark.parametrize("recipe", ["train", "walk", "cmaes", "search", "ppo", "robustness"])
def test_every_recipe_shares_the_run_folder_settings(recipe):
    """conf/run_folder/default.yaml, in every recipe's defaults once (it was copied into five
    files): the job stays in the caller's directory and Hydra writes no .hydra/ copy of
    the config (the recipe writes the run's own)."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="cpgrl.conf", version_base="1.3"):
        cfg = compose(recipe, return_hydra_config=True)
    assert cfg.hydra.output_subdir is None and cfg.hydra.job.chdir is False
    assert cfg.hydra.run.dir.startswith(f"outputs/{recipe}/")


@pytest.mark.parametrize("kind", ["cmaes", "random", "ars", "pgpe", "bo"])
def test_every_search_composes_with_its_own_keys(kind):
    """search=<kind> types to that method's config (its keys only: another method's key
    is refused by name); the screen and benchmark experiments compose with each."""
    from cpgrl.search import SEARCHES

    for extra in ([], ["experiment=screen_search"], ["experiment=benchmark_search"]):
        cfg = config.to_dataclass(load("search", [f"search={kind}", *extra]))
        assert isinstance(cfg.search, SEARCHES[kind].Config) and cfg.env.backend == "native"
    foreign = "search.directions=3" if kind != "ars" else "search.sigma0=1"
    with pytest.raises((ConfigCompositionException, ValueError)):
        config.to_dataclass(load("search", [f"search={kind}", foreign]))


def test_the_paper_preset_is_the_paper_as_written():
    """algo=paper (docs/spec/cpg_actor_critic.md section 2): the critic on z = (nu, x, u),
    41 inputs with u itself (not u - pi(S)), the one-step Sarsa target, plain gradient
    ascent (SGD, no momentum) of eq. 9 at the executed u, noise on u; a critic given on
    the command line still wins."""
    cfg = config.to_dataclass(load("train", ["algo=paper"]))
    assert cfg.critic.features == ["cpg_u", "cpg_v", "hip_z", "hip_vel", "theta", "dtheta",
                                   "action_flexor"] and cfg.critic.in_dim == 24 + 11 + 6  # fmt: skip
    assert cfg.algo.nstep == 1 and cfg.algo.update.kind == "dq_du" and cfg.algo.update.at == "executed"
    assert cfg.algo.update.optimizer == "sgd" and cfg.algo.exploration.kind == "action"
    assert cfg.algo.update.lr == 0.1  # the step screen's choice (docs/paper.md)
    other = config.to_dataclass(load("train", ["algo=paper", "critic=ngnet_reduced"]))
    assert other.critic.features[-1] == "action_delta_flexor" and other.algo.nstep == 1


def test_the_ppo_experiments_compose_to_their_stated_setups():
    """conf/experiment's PPO setups (docs/ppo.md): PPO-torque on the walker MDP and CPG-PPO
    with a sized step, both under the benchmark protocol with a constant step and the
    reward scaled; the screens at the benchmark's own marks; the five-seed runs of
    docs/results.md with marks past their frame budgets, so each ends at its frames."""
    from cpgrl.config import PPORunConfig

    def ppo_cfg(*overrides):
        cfg = config.to_dataclass(load("ppo", list(overrides)))
        assert isinstance(cfg, PPORunConfig)
        return cfg

    bench = [250, 500, 1000, 2000, 3000]
    walker = ppo_cfg("experiment=ppo_walker")
    assert (walker.ppo.env, walker.env.reward.preset, walker.ppo.num_envs) == ("torque", "walker", 64)
    assert walker.ppo.normalize_reward and not walker.ppo.anneal_lr and walker.ppo.separate_clip
    assert walker.protocol.budgets_episodes == [*bench, 6000, 10000]
    screen = ppo_cfg("experiment=screen_ppo", "ppo.n_substeps=20")
    assert screen.protocol.budgets_episodes == bench and screen.ppo.n_substeps == 20
    assert screen.ppo.eval_interval(0.02) * 0.02 == pytest.approx(1250)
    cpg = ppo_cfg("experiment=cpg_ppo")
    assert (cpg.ppo.env, cpg.env.reward.preset, cpg.ppo.actor_lr, cpg.ppo.lr) == ("cpg", "paper", 0.03, 3e-4)
    assert cpg.protocol.budgets_episodes == bench and cpg.ppo.normalize_reward
    assert ppo_cfg("experiment=screen_cpg_ppo", "ppo.actor_lr=0.1").ppo.actor_lr == 0.1
    for kind, dt in (("torque", 0.005), ("cpg", 0.03), ("virtual", 0.03)):
        five = ppo_cfg("experiment=ppo_five_seeds", f"ppo.env={kind}")
        # the frames end the run first, and the step anneals over them, as recorded
        assert five.protocol.budgets_s()[-1] >= five.ppo.frames * dt


@pytest.mark.parametrize("recipe", ["train", "search", "ppo", "cmaes", "walk", "robustness"])
def test_a_recipe_yaml_restates_no_default_of_its_schema(recipe):
    """A default lives in its dataclass only (issue 31: a yaml that restated one made an
    edit of the default do nothing): conf/<recipe>.yaml holds its defaults list and its
    Hydra block, no config key; and the Python API's default run is the recipe's
    (TrainRunConfig: the native backend, the protocol's whole budget)."""
    from omegaconf import OmegaConf

    own = OmegaConf.load(Path(CONF) / f"{recipe}.yaml")
    assert set(own.keys()) <= {"defaults", "hydra"}, set(own.keys())
    if recipe == "train":
        from cpgrl.config import TrainRunConfig

        cfg, plain = config.to_dataclass(load("train", [])), TrainRunConfig()
        assert cfg.env.backend == plain.env.backend == "native"
        assert (cfg.algo.episodes, cfg.algo.stop_when_settled) == (plain.algo.episodes, False) == (100_000, False)
