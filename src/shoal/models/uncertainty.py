"""The model uncertainty Delta f of thesis 3.7 and how it enters the plant, componentwise.

Delta f = ``scale * (psi sin psi, psi cos(psi^2), 0)`` with the bound
``rho = |scale| (|psi|, |psi|, 0)`` (thesis 3.7); ``sin psi`` and ``cos(psi^2)`` are inputs.
Frame (docs/thesis-notes.md): ``earth_acceleration`` (eq. 2.2.15) adds ``R^T Delta f``
to ``nu_dot``; ``body_force`` (eq. 2.2.6) subtracts ``M^-1 Delta f``.
"""

from __future__ import annotations

from typing import Any

from shoal.models.fossen3 import Fossen3, Vec, mass_inv_times, to_body


def thesis_value(scale: Any, psi: Any, sin_psi: Any, cos_psi2: Any) -> Vec:
    """Delta f of thesis 3.7 (``cos_psi2 = cos(psi^2)``)."""
    a = scale * psi
    return a * sin_psi, a * cos_psi2, 0.0 * psi


def thesis_bound(scale: Any, psi: Any) -> Vec:
    """rho = |scale| (|psi|, |psi|, 0), the bound printed below the definition in 3.7."""
    a = abs(scale) * abs(psi)
    return a, a, 0.0 * psi


def earth_acceleration(c: Any, s: Any, a0: Any, a1: Any, a2: Any, f0: Any, f1: Any, f2: Any) -> Vec:
    """Body acceleration ``a`` plus an earth-frame acceleration ``f``: ``a + R^T f``."""
    b0, b1, b2 = to_body(c, s, f0, f1, f2)
    return a0 + b0, a1 + b1, a2 + b2


def body_force(p: Fossen3, a0: Any, a1: Any, a2: Any, f0: Any, f1: Any, f2: Any) -> Vec:
    """Body acceleration ``a`` with a body-frame force ``f`` on the left-hand side: ``a - M^-1 f``."""
    g0, g1, g2 = mass_inv_times(p, f0, f1, f2)
    return a0 - g0, a1 - g1, a2 - g2
