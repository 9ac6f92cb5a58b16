"""The 3-DOF plant in an ocean current and the known current's feed-forward, componentwise.

With the body-frame current ``nu_c = R(psi)^T [V_x, V_y, 0]`` and the relative velocity
``nu_r = nu - nu_c``, the kinetics act on ``nu_r`` (Fossen 2011, eq. 10.21)::

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau

while the state stays the ground velocity ``nu``: its rate adds the body-frame current
turning with the vehicle, ``d(nu_c)/dt = -S(r) nu_c = (r nu_c,v, -r nu_c,u, 0)`` (the
current's own rate of change is dropped: quasi-static, :mod:`shoal.environment.relative`).

One definition for every engine: the numpy engine calls these with component arrays
(:meth:`shoal.sim.plant.FleetPlant.derivatives_in_current`,
:meth:`shoal.sim.onboard.OnboardRun.command`), the scalar kernel
(:mod:`shoal.sim.engines.scalar_onboard`) with the numbers of one agent.
"""

from __future__ import annotations

from typing import Any

from shoal.models.fossen3 import Fossen3, Vec, body_acceleration, coriolis_times, damping_times, mass_times
from shoal.models.ops import maximum
from shoal.models.uncertainty import with_uncertainty


def earth_current(speed: Any, cos_dir: Any, sin_dir: Any) -> tuple[Any, Any]:
    """``(V_x, V_y)`` of a current of speed ``V_c`` flowing towards ``beta_c`` (``cos_dir = cos beta_c``, ...)."""
    return speed * cos_dir, speed * sin_dir


def shear_speed(surface_speed: Any, shear: Any, z: Any) -> Any:
    """The speed of a linearly sheared current at depth ``z``: ``max(0, V_0 + s z)``."""
    return maximum(0.0, surface_speed + shear * z)


def body_current(c: Any, s: Any, vx: Any, vy: Any) -> tuple[Any, Any]:
    """``(nu_c,u, nu_c,v)``: the earth-frame current ``(V_x, V_y)`` in the body frame (``c = cos psi``, ``s = sin psi``)."""
    return c * vx + s * vy, -s * vx + c * vy


def acceleration_in_current(
    p: Fossen3, earth: Any, c: Any, s: Any, n0: Any, n1: Any, n2: Any, cu: Any, cv: Any,
    t0: Any, t1: Any, t2: Any, f0: Any, f1: Any, f2: Any,
) -> Vec:  # fmt: skip
    """``nu_dot`` of the ground velocity ``nu`` in the body-frame current ``(cu, cv)`` for the delivered thrust ``t``.

    ``f`` is the model uncertainty Delta f and ``earth`` its frame weight, as in
    :func:`~shoal.models.uncertainty.with_uncertainty` (evaluated on the ground state).
    """
    a0, a1, a2 = body_acceleration(p, n0 - cu, n1 - cv, n2, t0, t1, t2)
    b0, b1, b2 = with_uncertainty(p, earth, c, s, a0, a1, a2, f0, f1, f2)
    return b0 + n2 * cv, b1 - n2 * cu, b2


def known_current_command(p: Fossen3, cu: Any, cv: Any, n0: Any, n1: Any, n2: Any, t0: Any, t1: Any, t2: Any) -> Vec:
    """The thrust ``t`` of a still-water controller plus the feed-forward of a known body-frame current ``(cu, cv)``.

    ``t + (C(nu_r) nu_r + D(nu_r) nu_r - C(nu) nu - D(nu) nu) - M (r cv, -r cu, 0)``
    with ``nu_r = nu - nu_c``, evaluated on the controller's view of ``nu``: it makes the
    nominal closed loop in the current the still-water one.
    """
    r0, r1 = n0 - cu, n1 - cv
    k0, k1, k2 = coriolis_times(p, r0, r1, n2, r0, r1, n2)
    e0, e1, e2 = damping_times(p, r0, r1, n2, r0, r1, n2)
    g0, g1, g2 = coriolis_times(p, n0, n1, n2, n0, n1, n2)
    h0, h1, h2 = damping_times(p, n0, n1, n2, n0, n1, n2)
    m0, m1, m2 = mass_times(p, n2 * cv, -n2 * cu, 0.0 * n2)
    return (t0 + ((k0 + e0) - (g0 + h0))) - m0, (t1 + ((k1 + e1) - (g1 + h1))) - m1, (t2 + ((k2 + e2) - (g2 + h2))) - m2
