"""Consensus generators of desired trajectories (thesis 3.2), per agent from what it receives.

``e`` is the disagreement ``sum_j a_ij ((z_i - z_j) - sigma_ij) + a_i0 (z_i - z_0 - sigma_i0)``,
computed by the engine from the values the agent receives from its neighbours.

Desired-trajectory consensus (3.2.6), ``z1d_dot = -xi1 e - xi2 e g``, where the smoothed
signum factor is ``g = 1 / (||e|| + smoothing)`` (``norm="vector"``, as printed) or
``g_k = 1 / (|e_k| + smoothing)`` (``"component"``).  Its exact time derivative along
``e_dot`` (the ``"analytic"`` z1d_ddot) is ``-xi1 e_dot - xi2 (e_dot g - e (e . e_dot) h)``
with ``h = 1 / (||e|| (||e|| + smoothing)^2)`` (vector) or ``smoothing g_k^2`` per component.
"""

from __future__ import annotations

from typing import Any

from shoal.models.fossen3 import Vec
from shoal.models.ops import sqrt


def vector_factors(e0: Any, e1: Any, e2: Any, smoothing: Any) -> tuple[Any, Any]:
    """``(g, h)`` of the vector norm: ``1 / (|e| + sm)`` and ``1 / (|e| (|e| + sm)^2)`` (0 at e = 0).

    One division for both (finite while ``|e| (|e| + sm) > 1e-308``).
    """
    nrm = sqrt((e0 * e0 + e1 * e1) + e2 * e2)
    den = nrm + smoothing
    ns = nrm + (nrm <= 0.0)  # |e|, or 1 where e = 0 (the rate's e (e . e_dot) term is 0 there)
    inv = 1.0 / (den * ns)
    g = ns * inv
    return g, (den * inv) * (g * g)


def component_factor(e: Any, smoothing: Any) -> Any:
    """``g_k = 1 / (|e_k| + smoothing)`` of the component-wise norm."""
    return 1.0 / (abs(e) + smoothing)


def desired_rate(xi1: Any, xi2: Any, e: Any, g: Any) -> Any:
    """One component of z1d_dot = -xi1 e - xi2 e g (eq. 3.2.6)."""
    return -xi1 * e - xi2 * (e * g)


def desired_accel_vector(xi1: Any, xi2: Any, e: Vec, e_dot: Vec, g: Any, h: Any) -> Vec:
    """z1d_ddot of the vector norm: ``-xi1 e_dot - xi2 (e_dot g - e (e . e_dot) h)``."""
    q = ((e[0] * e_dot[0] + e[1] * e_dot[1]) + e[2] * e_dot[2]) * h
    return (
        -xi1 * e_dot[0] - xi2 * (e_dot[0] * g - e[0] * q),
        -xi1 * e_dot[1] - xi2 * (e_dot[1] * g - e[1] * q),
        -xi1 * e_dot[2] - xi2 * (e_dot[2] * g - e[2] * q),
    )


def desired_accel_component(xi1: Any, xi2: Any, smoothing: Any, e_dot: Any, g: Any) -> Any:
    """One component of z1d_ddot of the component-wise norm: ``-xi1 e_dot - xi2 e_dot sm g^2``."""
    return -xi1 * e_dot - xi2 * (e_dot * smoothing * (g * g))


def state_rates(alpha: Any, e: Any) -> Any:
    """Actual-state consensus (3.2.4)-(3.2.5): ``-alpha e``."""
    return -alpha * e


def filter_rate(x: Any, w: Any, gamma: Any) -> Any:
    """Rate of the DSC first-order filter ``gamma w_dot + w = x`` (eq. 2.3.7): ``(x - w) / gamma``."""
    return (x - w) / gamma
