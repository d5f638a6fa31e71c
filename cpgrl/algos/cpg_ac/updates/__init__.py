"""The actor updates, one module each, registered by kind in :data:`UPDATES`.

Every module of this package is imported here, so a new update is one new file (a
registered :class:`ActorUpdate` subclass) plus the preset yaml that selects it; an
update kept outside the package registers itself when its module is imported (then
``cpgrl.config.register_configs()`` shows it to Hydra)."""

import importlib
import pkgutil

from cpgrl.algos.cpg_ac.updates.advantage import AdvantageUpdate, CPGAdvantageLoss, nstep_advantage
from cpgrl.algos.cpg_ac.updates.base import UPDATES, ActorUpdate, OptimizerUpdate, learned
from cpgrl.algos.cpg_ac.updates.compatible import CompatibleUpdate, compatible_step, score
from cpgrl.algos.cpg_ac.updates.dq_du import CPGActorLoss, DqDuUpdate
from cpgrl.algos.cpg_ac.updates.natural import NaturalUpdate, fisher, natural_step
from cpgrl.algos.cpg_ac.updates.pair import PairUpdate, pair_backward

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["UPDATES", "ActorUpdate", "OptimizerUpdate", "learned", "AdvantageUpdate",
           "CPGAdvantageLoss", "nstep_advantage", "CompatibleUpdate", "compatible_step", "score",
           "CPGActorLoss", "DqDuUpdate", "NaturalUpdate", "fisher", "natural_step",
           "PairUpdate", "pair_backward"]  # fmt: skip
