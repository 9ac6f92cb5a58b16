"""Chi-square quantiles and probabilities through :mod:`scipy.special`.

The same formulas :class:`scipy.stats.chi2` evaluates (``ppf = 2 gammaincinv(df / 2, q)``,
``isf = chdtri(df, p)``, ``cdf = chdtr(df, x)`` on its support), so the numbers are those of
``scipy.stats.chi2`` to the bit (``tests/test_chi2.py``), without importing :mod:`scipy.stats`,
which costs about 0.6 s of a command's start-up (every distribution of the package is built at
import; 1.5 s before its bytecode is cached); :mod:`scipy.special` costs about 0.06 s and is
imported when a function is first called.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["band", "cdf", "isf", "ppf"]


def ppf(q: Any, df: Any) -> Any:
    """The ``q`` quantile of the chi-square distribution of ``df`` degrees of freedom (``scipy.stats.chi2.ppf``)."""
    from scipy.special import gammaincinv

    return 2.0 * gammaincinv(np.asarray(df, dtype=float) / 2.0, q)


def band(level: float, df: Any) -> tuple[float, float]:
    """The two-sided ``level`` band ``(ppf((1 - level) / 2), ppf((1 + level) / 2))`` of ``df`` degrees of freedom
    (where a consistent filter's NEES lies a ``level`` share of the time)."""
    lo, hi = ppf([(1.0 - level) / 2.0, (1.0 + level) / 2.0], df)
    return float(lo), float(hi)


def isf(p: Any, df: Any) -> Any:
    """The value exceeded with probability ``p`` (``scipy.stats.chi2.isf``)."""
    from scipy.special import chdtri

    return chdtri(df, p)


def cdf(x: Any, df: Any) -> Any:
    """``P(X <= x)`` for ``X`` chi-square of ``df`` degrees of freedom, 0 below its support (``scipy.stats.chi2.cdf``)."""
    from scipy.special import chdtr

    return chdtr(df, np.maximum(x, 0.0))
