"""``make_env``: the TorchRL env of the biped from a name and config overrides."""

from __future__ import annotations

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

KINDS = ("virtual", "body")


def make_env(kind: str = "virtual", batch_size=(), seed: int | None = None, cpg=None,
             **overrides):  # fmt: skip
    """The biped as a TorchRL ``EnvBase``.

    Args:
        kind: ``"virtual"`` (:class:`~cpgrl.envs.virtual.VirtualBipedEnv`: the basic CPG
            and the body; the action is the 12 neuron inputs u, 30 ms per step) or
            ``"body"`` (:class:`~cpgrl.envs.biped_env.TagaBipedEnv`: six joint torques,
            5 ms per step).
        batch_size: ``()`` or ``(N,)``: N sub-envs in this process.
        seed: the env's generator seed; cpg: a :class:`~cpgrl.cpg.network.CPGConfig`
            (``virtual`` only).
        overrides: fields of the env's config (:class:`~cpgrl.envs.virtual.VirtualEnvConfig`
            or :class:`~cpgrl.envs.biped_env.BipedEnvConfig`); nested ones as dicts
            (``terrain={"kind": "slope", "slope_deg": 3}``) or dotted names in a dict
            (``**{"physics.dt": 0.001}``). Values are checked as the recipes check them.

    Raises:
        ValueError: an unknown kind or key, or a bad value, named.

    Example::

        env = cpgrl.make_env("virtual", backend="native", batch_size=(8,))
        td = env.rollout(100)
    """
    from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv
    from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig

    if kind not in KINDS:
        raise ValueError(f"make_env: kind must be one of {KINDS}, got {kind!r}")
    schema = VirtualEnvConfig if kind == "virtual" else BipedEnvConfig
    if cpg is not None and kind != "virtual":
        raise ValueError("make_env: cpg= is for the virtual env (the body env has no CPG)")
    dotted = {k: v for k, v in overrides.items() if "." in k}
    nested = {k: v for k, v in overrides.items() if "." not in k}
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(schema), nested,
                              OmegaConf.from_dotlist([f"{k}={v}" for k, v in dotted.items()]))  # fmt: skip
        config = OmegaConf.to_object(cfg)
    except (OmegaConfBaseException, ValueError) as err:
        raise ValueError(f"make_env({kind!r}): {err}".splitlines()[0]) from None
    if kind == "virtual":
        return VirtualBipedEnv(config, cpg=cpg, batch_size=batch_size, seed=seed)
    return TagaBipedEnv(config, batch_size=batch_size, seed=seed)
