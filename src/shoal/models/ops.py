"""The few non-arithmetic operations the model functions use, valid on floats and arrays.

numpy's ``sqrt``, ``floor``, ``rint`` (round half to even), ``minimum`` and ``maximum``
work on numpy arrays and on floats, and numba compiles them on scalars to single
instructions; ``abs`` is the builtin (numpy arrays implement it).  ``uint64`` and
``float64`` convert a number or an array (the 64-bit integer arithmetic of the
network's counter-based draws, :func:`shoal.models.link.unit_draw`).
"""

from __future__ import annotations

from math import pi

from numpy import float64, floor, maximum, minimum, rint, sqrt, uint64

__all__ = ["float64", "floor", "maximum", "minimum", "pi", "rint", "sqrt", "uint64"]
