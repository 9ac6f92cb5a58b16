"""The REMUS 100's actuator FDI as a pure function of plain numbers (both path-following engines' source).

The residuals, thresholds and models are those of :mod:`shoal.faults.remus_faults` (its :class:`FdiSpec` as
:class:`FdiParams`, its :class:`FdiState` as a :data:`FdiNumbers` tuple): ``computed`` (the fins' measured angles
against the nominal first-order fin model, the surge speed against the steady speed of the measured rpm, each
isolated once high for ``persistence`` s), ``model`` (the true fault isolated ``delay`` s after its onset) or ``none``.
:func:`shoal.faults.remus_faults.fdi_step` calls :func:`fdi_update` for one vehicle; the compiled fleet plant
(:mod:`shoal.sim.engines.remus_plant`) calls it, compiled from this source, for every vehicle after its step.
"""

from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ["FDI_COMPUTED", "FDI_MODEL", "FDI_NONE", "NOT_ISOLATED", "FdiParams", "fdi_update", "first_order"]

#: :attr:`FdiParams.model`: the computed residuals, the thesis' delay model, no FDI.
FDI_COMPUTED, FDI_MODEL, FDI_NONE = 0, 1, 2
#: The isolated actuator's index in :data:`FdiNumbers` before any is isolated.
NOT_ISOLATED = -1

#: One vehicle's FDI state as numbers: the expected rudder, stern plane and rpm, the filtered speed residual, how
#: long each residual has been high (s, three), the isolated actuator's index (:data:`NOT_ISOLATED`: none) and when
#: (s; nan).
FdiNumbers = tuple[float, float, float, float, float, float, float, int, float]


class FdiParams(NamedTuple):
    """The FDI's numbers: the model (:data:`FDI_COMPUTED`, ...), the fin threshold (rad), the persistence (s), the
    speed threshold (m/s), the speed filter's time constant (s), the arming time (s), the delay model's delay (s)."""

    model: int
    threshold: float
    persistence: float
    speed_threshold: float
    speed_filter: float
    arm_time: float
    delay: float


def first_order(x: Any, cmd: Any, limit: Any, tc: Any, dt: Any) -> Any:
    """One step ``dt`` of the plant's actuator model (:func:`shoal.models.fossen6.remus_actuator_rates`, Fossen's
    scheme) from the saturated state ``x`` towards ``cmd``, time constant ``tc``."""
    x = min(max(x, -limit), limit)
    return x + dt * (cmd - x) / tc


def fdi_update(
    p: FdiParams,
    st: Any,
    t: Any,
    dt: Any,
    measured: Any,
    commanded: Any,
    surge: Any,
    rpm_per_speed: Any,
    d_max: Any,
    n_max: Any,
    t_d: Any,
    t_n: Any,
    fault_actuator: Any,
    fault_onset: Any,
) -> FdiNumbers:
    """One vehicle's FDI state ``st`` (:data:`FdiNumbers`) after the step ending at ``t``: the ``measured`` actuators
    (rudder, stern plane, rpm) and ``surge`` speed, the ``commanded`` ones, the speed autopilot's ``rpm_per_speed``,
    the fin and rpm limits and time constants; ``fault_actuator`` (-1: none) and ``fault_onset`` the true fault (what
    the delay model reads).  An isolated vehicle's state is kept."""
    e0, e1, e2, res_u, h0, h1, h2, iso, iso_at = st
    if iso != NOT_ISOLATED or p.model == FDI_NONE:
        return st
    if p.model == FDI_MODEL:
        if fault_actuator >= 0 and t >= fault_onset + p.delay:
            return (e0, e1, e2, res_u, h0, h1, h2, fault_actuator, t)
        return st
    # the expected actuators after this step's commands, then the residuals of the measured ones
    e0 = first_order(e0, commanded[0], d_max, t_d, dt)
    e1 = first_order(e1, commanded[1], d_max, t_d, dt)
    e2 = first_order(e2, commanded[2], n_max, t_n, dt)
    a = dt / p.speed_filter
    steady = measured[2] / rpm_per_speed
    res_u += a * ((steady - surge) - res_u)
    h0 = h0 + dt if abs(measured[0] - e0) > p.threshold else 0.0
    h1 = h1 + dt if abs(measured[1] - e1) > p.threshold else 0.0
    h2 = h2 + dt if t >= p.arm_time and res_u > p.speed_threshold else 0.0
    if h0 >= p.persistence:
        iso, iso_at = 0, t
    elif h1 >= p.persistence:
        iso, iso_at = 1, t
    elif h2 >= p.persistence:
        iso, iso_at = 2, t
    return (e0, e1, e2, res_u, h0, h1, h2, iso, iso_at)
