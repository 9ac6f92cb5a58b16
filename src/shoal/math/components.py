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
    """The inverse of :func:`split`: components (broadcast together) along a new last axis.

    Filled into one preallocated array (the values are copied exactly; no broadcast views
    or intermediate list, which cost more than the arithmetic on a small fleet).
    """
    shape: tuple[int, ...] = ()
    for c in components:
        s = c.shape if isinstance(c, np.ndarray) else np.shape(c)
        if s != shape and s != ():  # the common case (equal shapes, or scalars) needs no broadcast rule
            shape = s if shape == () else np.broadcast_shapes(shape, s)
    out = np.empty((*shape, len(components)))
    for k, c in enumerate(components):
        out[..., k] = c
    return out
