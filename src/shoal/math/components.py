"""Split arrays of vectors into component tuples and back (for the functions of :mod:`shoal.models`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def split(x: FloatArray) -> Any:
    """``x[..., k]`` for every k of the last axis, as a tuple (typed ``Any``: its length is the DOF count)."""
    return tuple(x[..., k] for k in range(x.shape[-1]))


def stack(*components: Any) -> FloatArray:
    """The inverse of :func:`split`: components (broadcast together) along a new last axis."""
    arrays = np.broadcast_arrays(*(np.asarray(c, dtype=float) for c in components))
    return np.stack(arrays, axis=-1)
