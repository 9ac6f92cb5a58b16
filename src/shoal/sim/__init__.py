"""Simulation: plant, integrators, the closed loop and :func:`simulate`."""

from shoal.sim.engines.kernel_cache import kernels_cached
from shoal.sim.integrators import Adaptive, ExplicitRK, euler, heun, make_integrator, rk4
from shoal.sim.plant import FleetPlant
from shoal.sim.problem import Actuator, FleetProblem
from shoal.sim.result import Result
from shoal.sim.simulate import simulate

__all__ = [
    "Actuator",
    "Adaptive",
    "ExplicitRK",
    "FleetPlant",
    "FleetProblem",
    "Result",
    "euler",
    "heun",
    "kernels_cached",
    "make_integrator",
    "rk4",
    "simulate",
]
