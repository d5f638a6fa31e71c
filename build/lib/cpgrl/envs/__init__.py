"""The biped as TorchRL environments: the body (torques) and the virtual system (CPG + body)."""

from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv
from cpgrl.envs.factory import make_env
from cpgrl.envs.virtual import VirtualBipedEnv, VirtualEnvConfig

__all__ = ["BipedEnvConfig", "TagaBipedEnv", "VirtualBipedEnv", "VirtualEnvConfig", "make_env"]
