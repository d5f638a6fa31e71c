"""The CPG-actor-critic (Sato, Nakamura & Ishii 2002) as parts with interfaces.

- :mod:`~cpgrl.algos.cpg_ac.exploration`: how a rollout explores (``algo/exploration``);
- :mod:`~cpgrl.algos.cpg_ac.updates`: the actor update, one module per rule
  (``algo/update``);
- the critic: :mod:`cpgrl.algos.critics` (``critic``);
- which controller a run returns: :class:`cpgrl.protocol.ResultTracker` (the
  benchmark's selection rule, shared with the search baselines);
- :mod:`~cpgrl.algos.cpg_ac.loop`: the two phases per batch, wiring the parts;
- :mod:`~cpgrl.algos.cpg_ac.config`: the loop's config, which selects the parts by kind.
"""

from cpgrl.algos.cpg_ac.config import AlgoConfig
from cpgrl.algos.cpg_ac.exploration import (
    EXPLORATIONS,
    ActionNoiseConfig,
    FlexorNoise,
    GainNoise,
    GainNoiseConfig,
    exploration_policy,
    make_exploration,
)
from cpgrl.algos.cpg_ac.loop import TrainState, build, metric_names, train
from cpgrl.algos.cpg_ac.updates import (
    UPDATES,
    ActorUpdate,
    CPGActorLoss,
    CPGAdvantageLoss,
    nstep_advantage,
    pair_backward,
)

__all__ = ["AlgoConfig", "EXPLORATIONS", "ActionNoiseConfig", "FlexorNoise", "GainNoise",
           "GainNoiseConfig", "exploration_policy", "make_exploration", "TrainState", "build",
           "metric_names", "train", "UPDATES", "ActorUpdate",
           "CPGActorLoss", "CPGAdvantageLoss", "nstep_advantage", "pair_backward"]  # fmt: skip
