"""The model uncertainty Delta f of thesis 3.7 and how it enters the plant, componentwise.

Delta f = ``scale * (psi sin psi, psi cos(psi^2), 0)`` with the bound
``rho = |scale| (|psi|, |psi|, 0)`` (thesis 3.7); ``sin psi`` and ``cos(psi^2)`` are inputs.
Frame (docs/thesis-notes.md): ``earth_acceleration`` (eq. 2.2.15) adds ``R^T Delta f``
to ``nu_dot``; ``body_force`` (eq. 2.2.6) subtracts ``M^-1 Delta f`` (:func:`with_uncertainty`).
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


def with_uncertainty(p: Fossen3, earth: Any, c: Any, s: Any, a0: Any, a1: Any, a2: Any, f0: Any, f1: Any, f2: Any) -> Vec:
    """Body acceleration ``a`` with the uncertainty ``f`` in its frame: ``a + w R^T f - (1 - w) M^-1 f``.

    ``earth = 1.0``: an earth-frame acceleration (eq. 2.2.15); ``earth = 0.0``: a body-frame
    force on the left-hand side (eq. 2.2.6).  Exact for either (a weight, not a branch, so the
    SIMD lanes need none).
    """
    e0, e1, e2 = to_body(c, s, f0, f1, f2)
    g0, g1, g2 = mass_inv_times(p, f0, f1, f2)
    w = 1.0 - earth
    return (a0 + earth * e0) - w * g0, (a1 + earth * e1) - w * g1, (a2 + earth * e2) - w * g2
