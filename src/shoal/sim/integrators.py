"""Time integrators: fixed-step explicit Runge-Kutta and an adaptive wrapper.

Fixed-step methods are given by their Butcher tableau, so the nodes ``c``
at which the leader must be sampled are known in advance and the reference
is evaluated once, vectorised, before the time loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ExplicitRK:
    """An explicit Runge-Kutta method with a fixed step.

    Parameters
    ----------
    name
        Method name.
    order
        Declared convergence order (checked by the test suite).
    a, b, c
        Butcher tableau.
    dt
        Step size (s).
    """

    name: str
    order: int
    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    c: tuple[float, ...]
    dt: float = 0.01
    adaptive: bool = field(default=False, init=False)

    def with_dt(self, dt: float) -> ExplicitRK:
        """The same method with another step."""
        return ExplicitRK(self.name, self.order, self.a, self.b, self.c, float(dt))


def rk4(dt: float = 0.01) -> ExplicitRK:
    """Classical fourth-order Runge-Kutta."""
    return ExplicitRK(
        "rk4",
        4,
        ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)),
        (1 / 6, 1 / 3, 1 / 3, 1 / 6),
        (0.0, 0.5, 0.5, 1.0),
        float(dt),
    )


def heun(dt: float = 0.01) -> ExplicitRK:
    """Heun's second-order method."""
    return ExplicitRK("heun", 2, ((), (1.0,)), (0.5, 0.5), (0.0, 1.0), float(dt))


def euler(dt: float = 0.01) -> ExplicitRK:
    """Forward Euler (first order)."""
    return ExplicitRK("euler", 1, ((),), (1.0,), (0.0,), float(dt))


@dataclass(frozen=True)
class Adaptive:
    """Adaptive stepping through :func:`scipy.integrate.solve_ivp`.

    Parameters
    ----------
    method
        ``"DOP853"``, ``"RK45"`` or ``"LSODA"``.
    rtol, atol
        Tolerances.
    max_step
        Largest step (s); bounds the step near the fault and FDI switching times.
    dt
        Spacing of the recorded output (s).
    """

    method: str = "DOP853"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_step: float = 0.1
    dt: float = 0.01
    adaptive: bool = field(default=True, init=False)
    name: str = field(default="adaptive", init=False)


Integrator = ExplicitRK | Adaptive

_FIXED = {"rk4": rk4, "heun": heun, "euler": euler}


def make_integrator(name: str, dt: float, *, rtol: float = 1e-8, atol: float = 1e-10) -> Integrator:
    """Build an integrator by name: ``rk4``, ``heun``, ``euler``, or an adaptive ``DOP853``/``RK45``/``LSODA``."""
    if name in _FIXED:
        return _FIXED[name](dt)
    if name in ("DOP853", "RK45", "LSODA", "adaptive"):
        return Adaptive(method="DOP853" if name == "adaptive" else name, rtol=rtol, atol=atol, dt=dt)
    raise ValueError(f"unknown integrator {name!r}; use rk4, heun, euler, DOP853, RK45 or LSODA")
