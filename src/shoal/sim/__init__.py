"""Simulation: plant, integrators, the closed loop, :func:`simulate` and the step function (:func:`init`, :func:`advance`)."""

from shoal.sim.engines.kernel_cache import kernels_cached
from shoal.sim.integrators import Adaptive, ExplicitRK, euler, heun, make_integrator, rk4
from shoal.sim.plant import FleetPlant
from shoal.sim.problem import Actuator, FleetProblem
from shoal.sim.result import Result
from shoal.sim.simulate import simulate
from shoal.sim.stepping import (
    INPUTS,
    BatchState,
    Received,
    RunState,
    StepSignals,
    advance,
    estimate,
    init,
    received,
    received_each,
    with_values,
)

__all__ = [
    "INPUTS",
    "Actuator",
    "Adaptive",
    "BatchState",
    "ExplicitRK",
    "FleetPlant",
    "FleetProblem",
    "Received",
    "Result",
    "RunState",
    "StepSignals",
    "advance",
    "estimate",
    "euler",
    "heun",
    "init",
    "kernels_cached",
    "make_integrator",
    "received",
    "received_each",
    "rk4",
    "simulate",
    "with_values",
]
