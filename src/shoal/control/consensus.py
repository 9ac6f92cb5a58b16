"""Consensus-based generators of desired trajectories (thesis 3.2).

``disagreement`` below is ``e_i = sum_j a_ij ((z_i - z_j) - sigma^{ij}) + a_i0 ((z_i - z_0) - sigma^{i0})``,
which equals ``(H delta)_i`` with ``delta_i = z_i - z_0 - sigma_i``.

* Desired-trajectory consensus, eqs. (3.2.2) and (3.2.6)::

      z1d_dot_i = -xi1 e_i - xi2 e_i / (||e_i|| + smoothing)

  ``smoothing`` is the constant written epsilon (unnamed) in the thesis; it is
  a named parameter here, distinct from the DSC epsilon.
* Actual-state consensus, eqs. (3.2.4)-(3.2.5)::

      z1d_dot_i = -alpha1 e_i(z1),   z1d_ddot_i = -alpha2 e_i(z2; leader velocity)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from shoal.graphs.graph import CommGraph
from shoal.math.components import split, stack
from shoal.models import consensus as mc

FloatArray = NDArray[np.float64]

NormKind = Literal["vector", "component"]


@dataclass(frozen=True)
class ConsensusGains:
    """Gains of the smoothed finite-time consensus law (3.2.6).

    Parameters
    ----------
    xi1, xi2
        Linear and (smoothed) signum gains; Theorem 3.1 needs ``xi2`` larger
        than the leader speed bound.
    smoothing
        The constant added to the norm in the denominator (eq. 3.2.2).
    norm
        ``"vector"``: ``e_i / (||e_i|| + smoothing)`` as printed (the 3-vector
        mixes metres and radians); ``"component"``: ``e_ik / (|e_ik| + smoothing)``.
    """

    xi1: float
    xi2: float
    smoothing: float
    norm: NormKind = "vector"


def smoothed_sign(e: FloatArray, smoothing: float, norm: NormKind) -> FloatArray:
    """e / (||e|| + smoothing) (vector) or element-wise e / (|e| + smoothing)."""
    return e * _factors(e, smoothing, norm)[0]


def _factors(e: FloatArray, smoothing: float, norm: NormKind) -> tuple[FloatArray, FloatArray]:
    """``(g, h)`` of :mod:`shoal.models.consensus`, broadcastable against ``e``."""
    if norm == "vector":
        e0, e1, e2 = split(e)
        g, h = mc.vector_factors(e0, e1, e2, smoothing)
        return g[..., None], h[..., None]
    g = mc.component_factor(e, smoothing)
    return g, g


def smoothed_sign_rate(e: FloatArray, e_dot: FloatArray, smoothing: float, norm: NormKind) -> FloatArray:
    """Time derivative of :func:`smoothed_sign` along ``e_dot``."""
    g, h = _factors(e, smoothing, norm)
    if norm == "vector":
        return stack(*mc.desired_accel_vector(0.0, -1.0, split(e), split(e_dot), g[..., 0], h[..., 0]))
    return np.asarray(-mc.desired_accel_component(0.0, 1.0, smoothing, e_dot, g))


def desired_consensus(
    graph: CommGraph,
    gains: ConsensusGains,
    z1d: FloatArray,
    sigma: FloatArray,
    leader_p: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Return ``(z1d_dot, e)`` of eq. (3.2.6) for every agent."""
    e = graph.disagreement(z1d - sigma, leader_p, channel="z1d")
    g, _ = _factors(e, gains.smoothing, gains.norm)
    return np.asarray(mc.desired_rate(gains.xi1, gains.xi2, e, g)), e


def desired_consensus_rate(
    graph: CommGraph,
    gains: ConsensusGains,
    e: FloatArray,
    z1d_dot: FloatArray,
    leader_v: FloatArray,
) -> FloatArray:
    """Exact ``z1d_ddot``: the derivative of (3.2.6) along the generator's own motion.

    Needs the neighbours' ``z1d_dot`` (they are functions of what the
    neighbours already send, so it is one more 3-vector per message).
    """
    e_dot = graph.disagreement(z1d_dot, leader_v, channel="z1d_dot")
    g, h = _factors(e, gains.smoothing, gains.norm)
    if gains.norm == "vector":
        return stack(*mc.desired_accel_vector(gains.xi1, gains.xi2, split(e), split(e_dot), g[..., 0], h[..., 0]))
    return np.asarray(mc.desired_accel_component(gains.xi1, gains.xi2, gains.smoothing, e_dot, g))
