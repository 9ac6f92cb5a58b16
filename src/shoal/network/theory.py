"""Stability limits of consensus under communication effects, for checking the network block.

* Uniform constant delay, ``x' = -L x(t - tau)`` on an undirected connected graph:
  stable for every initial history exactly when ``tau < pi / (2 lambda_max(L))``
  (Olfati-Saber and Murray, "Consensus problems in networks of agents with switching
  topology and time-delays", IEEE TAC 49(9), 2004, Theorem 10).
* Sampled data with a zero-order hold, ``x_{k+1} = (I - h L) x_k``: stable when
  ``h < 2 / lambda_max(L)`` (the eigenvalues ``1 - h lambda`` inside the unit circle).

With leader pinning the matrix is ``H = L + diag(a_i0)`` instead of ``L``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def lambda_max(matrix: FloatArray) -> float:
    """Largest eigenvalue of a symmetric Laplacian-like matrix.

    Examples
    --------
    >>> from shoal.graphs.graph import ring
    >>> round(lambda_max(ring(6).laplacian), 12)
    4.0
    """
    m = np.asarray(matrix, dtype=float)
    if not np.allclose(m, m.T):
        raise ValueError("the delay bound is stated for undirected graphs: the matrix must be symmetric")
    return float(np.linalg.eigvalsh(m)[-1])


def consensus_delay_bound(matrix: FloatArray) -> float:
    """``pi / (2 lambda_max)``: the largest uniform delay (s) first-order consensus survives.

    Examples
    --------
    >>> from shoal.graphs.graph import ring
    >>> round(consensus_delay_bound(ring(6).laplacian), 4)
    0.3927
    """
    return float(np.pi / (2.0 * lambda_max(matrix)))


def sampled_consensus_bound(matrix: FloatArray) -> float:
    """``2 / lambda_max``: the largest sampling period (s) of zero-order-hold consensus."""
    return 2.0 / lambda_max(matrix)
