"""cpgrl: CPG-based reinforcement learning (the CPG-actor-critic on Taga's biped).

The main pieces, importable from here::

    import cpgrl
    env = cpgrl.make_env("virtual")                 # a TorchRL EnvBase
    actor = cpgrl.FeedbackActor(cpgrl.ActorConfig(preset="taga"))
    c = cpgrl.load_controller("outputs/train/<run>")  # a run's learned controller
"""

from cpgrl.algos.cpg_ac import AlgoConfig, CPGActorLoss, TrainState, build, train
from cpgrl.algos.critics import CriticConfig, NGnetCritic
from cpgrl.cpg.feedback import ActorConfig, FeedbackActor, make_actor_module
from cpgrl.cpg.network import CPGConfig, MatsuokaCPG
from cpgrl.envs import BipedEnvConfig, TagaBipedEnv, VirtualBipedEnv, VirtualEnvConfig, make_env
from cpgrl.evaluate import EvalConfig, evaluate_controller, evaluate_walk
from cpgrl.gait import WalkCriterion
from cpgrl.ngnet import NGnet, NGnetConfig
from cpgrl.runs import load_controller

__version__ = "0.1.0"

__all__ = [
    "ActorConfig", "AlgoConfig", "BipedEnvConfig", "CPGActorLoss", "CPGConfig", "CriticConfig",
    "EvalConfig", "FeedbackActor", "MatsuokaCPG", "NGnet", "NGnetConfig", "NGnetCritic",
    "TagaBipedEnv", "TrainState", "VirtualBipedEnv", "VirtualEnvConfig", "WalkCriterion",
    "build", "evaluate_controller", "evaluate_walk", "load_controller", "make_actor_module",
    "make_env", "train",
]  # fmt: skip
