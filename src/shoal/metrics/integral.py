"""Integral performance indices: IAE, ISE and control energy, as pure functions of a Result.

These are not in the thesis' tables (and not in ``metrics.csv``'s default list);
the report shows them beside the thesis' metrics.  Every integral is the
trapezoidal rule over the recorded samples (``record_every`` decimates them, so
a coarser record gives a coarser integral), per agent and dof, shape (N, 3).

Units follow the signal: positions in m, heading in rad, so an IAE is m·s for
x and y and rad·s for psi; the three columns are never summed.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from shoal.metrics.definitions import MetricSpec, effort
from shoal.sim.result import Result

FloatArray = NDArray[np.float64]

INTEGRAL_METRIC_NAMES: Final = ("iae", "ise", "control_energy")

_EFFORT_UNITS: Final = {"tau_body": ("N", "N", "N m"), "tau_earth": ("N", "N", "N m"), "u": ("m/s²", "m/s²", "rad/s²")}


def _window(result: Result, t_from: float | None) -> NDArray[np.bool_]:
    return result.t >= (result.t[0] if t_from is None else t_from) if result.t.size else np.zeros(0, dtype=bool)


def _integrate(t: FloatArray, y: FloatArray) -> FloatArray:
    """Trapezoidal integral of y (T, N, 3) over t (T,); NaN with fewer than two samples."""
    if t.size < 2:
        return np.full(y.shape[1:], np.nan)
    return np.asarray(np.trapezoid(y, t, axis=0), dtype=float)


def iae(result: Result, spec: MetricSpec, t_from: float | None = None) -> FloatArray:
    """Integral of the absolute error, IAE = ∫ |e(t)| dt, per agent and dof (N, 3).

    The error is ``result.error(spec.error_reference)``; the integral runs over
    the recorded samples from ``t_from`` (default: the start) to the end.
    Definition: the IAE performance index of Dorf & Bishop, *Modern Control
    Systems*, sec. 5.9 "Performance indices" (also Ogata, *Modern Control
    Engineering*).  Units: m·s (x, y), rad·s (psi).
    """
    sel = _window(result, t_from)
    return _integrate(result.t[sel], np.abs(result.error(spec.error_reference)[sel]))


def ise(result: Result, spec: MetricSpec, t_from: float | None = None) -> FloatArray:
    """Integral of the squared error, ISE = ∫ e(t)² dt, per agent and dof (N, 3).

    Same error and window as :func:`iae`; the ISE index of Dorf & Bishop,
    *Modern Control Systems*, sec. 5.9.  It weighs large (early) errors more
    than the IAE does.  Units: m²·s (x, y), rad²·s (psi).
    """
    sel = _window(result, t_from)
    e = result.error(spec.error_reference)[sel]
    return _integrate(result.t[sel], e * e)


def control_energy(result: Result, spec: MetricSpec, t_from: float | None = None) -> FloatArray:
    """Control energy E = ∫ w(t)² dt of the control-effort signal w, per agent and dof (N, 3).

    ``w`` is the signal :func:`shoal.metrics.definitions.effort` picks
    (``spec.effort_signal``: body thrust tau, earth-frame tau_eta or the
    auxiliary control u).  This is the "energy" of a signal in the L2 sense,
    the quadratic control-cost term ∫ uᵀRu dt (R = I) of the
    minimum-control-effort problems in Kirk, *Optimal Control Theory* (1970),
    sec. 2.3 — not a mechanical energy in joules.  Units: N²·s for forces,
    N²·m²·s for the yaw moment (or (m/s²)²·s, (rad/s²)²·s for u).
    """
    sel = _window(result, t_from)
    w = effort(result, spec)[sel]
    return _integrate(result.t[sel], w * w)


def integral_metrics(result: Result, spec: MetricSpec, t_from: float | None = None) -> dict[str, FloatArray]:
    """``{"iae": ..., "ise": ..., "control_energy": ...}``, each (N, 3)."""
    return {
        "iae": iae(result, spec, t_from),
        "ise": ise(result, spec, t_from),
        "control_energy": control_energy(result, spec, t_from),
    }


def integral_units(name: str, spec: MetricSpec) -> tuple[str, str, str]:
    """Units of one integral metric per dof (x, y, psi or surge, sway, yaw)."""
    if name == "iae":
        return ("m s", "m s", "rad s")
    if name == "ise":
        return ("m² s", "m² s", "rad² s")
    if name == "control_energy":
        return tuple(f"({u})² s" if " " in u or "/" in u else f"{u}² s" for u in _EFFORT_UNITS[spec.effort_signal])  # type: ignore[return-value]
    raise KeyError(f"unknown integral metric {name!r}; use one of {', '.join(INTEGRAL_METRIC_NAMES)}")
