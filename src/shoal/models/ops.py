"""The two non-arithmetic operations the model functions use, valid on floats and arrays.

``numpy.sqrt`` works on numpy arrays and on floats, and numba compiles it to the
``sqrt`` instruction; ``abs`` is the builtin (numpy arrays implement it).
"""

from __future__ import annotations

from numpy import sqrt

__all__ = ["sqrt"]
