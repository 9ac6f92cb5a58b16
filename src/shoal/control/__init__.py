"""Controllers: DSC, the cooperative schemes and the model-dependent baseline."""

from shoal.control.base import SCHEME_IDS, Controller, ControlOutput
from shoal.control.consensus import ConsensusGains
from shoal.control.dsc import DSCGains, dsc_law
from shoal.control.model_dependent import ModelDependentTracking
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC, StateConsensusDSC

__all__ = [
    "SCHEME_IDS",
    "ConsensusDSC",
    "ConsensusGains",
    "ControlOutput",
    "Controller",
    "DSCGains",
    "DecentralizedDSC",
    "ModelDependentTracking",
    "StateConsensusDSC",
    "dsc_law",
]
