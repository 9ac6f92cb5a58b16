"""Actuator faults (plant side) and the FDI model (what the controller is told).

The two are deliberately separate objects: a fault acts on the plant's
actuators (:class:`FaultyActuators`), while the fault-tolerant controller
only ever receives an :class:`FDIModel`, built from the scenario's ``[fdi]``
section.  No controller holds a reference to the true faults.
"""

from shoal.faults.actuator import ActuatorFault, ActuatorLimits, FaultyActuators
from shoal.faults.fdi import FDIModel, FDIReport

__all__ = ["ActuatorFault", "ActuatorLimits", "FDIModel", "FDIReport", "FaultyActuators"]
