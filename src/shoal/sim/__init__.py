"""Simulation: plant, integrators, the closed loop and :func:`simulate`."""

from shoal.sim.integrators import Adaptive, ExplicitRK, euler, heun, make_integrator, rk4
from shoal.sim.plant import FleetPlant
from shoal.sim.result import Result
from shoal.sim.simulate import FleetProblem, simulate

__all__ = [
    "Adaptive",
    "ExplicitRK",
    "FleetPlant",
    "FleetProblem",
    "Result",
    "euler",
    "heun",
    "make_integrator",
    "rk4",
    "simulate",
]
