"""Active fault-tolerant compensation (thesis 4.1-4.2, eq. 4.1.14), componentwise.

``tau_C = -S2 * gain`` with ``gain = (||tau_H|| + delta1 ||tau_H|| / varsigma) / (||S2|| + delta2)``,
``varsigma = 1 - max_j f_hat_j`` (per agent; the stacked centralized law 4.2.1 uses the
norms of the stacked vectors and ``min_i varsigma_i``).
"""

from __future__ import annotations

from typing import Any

from shoal.models.ops import sqrt


def norm3(x0: Any, x1: Any, x2: Any) -> Any:
    """Euclidean norm of a 3-vector."""
    return sqrt((x0 * x0 + x1 * x1) + x2 * x2)


def compensation_gain(tau_norm: Any, s2_norm: Any, varsigma: Any, delta1: Any, delta2: Any) -> Any:
    """The gain of eq. (4.1.14): ``(|tau_H| + delta1 |tau_H| / varsigma) / (|S2| + delta2)``."""
    return (tau_norm + delta1 * tau_norm / varsigma) / (s2_norm + delta2)
