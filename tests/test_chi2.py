"""``shoal.math.chi2`` gives scipy.stats.chi2's numbers to the bit (it replaces it to spare the start-up)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2 as reference

from shoal.math import chi2


@pytest.mark.parametrize("df", [1, 2, 3, 6, 16, 30, 48, 150])
def test_quantiles_and_probabilities_equal_scipy_stats(df: int) -> None:
    q = np.concatenate([[0.0, 1e-12, 1e-6, 0.001, 0.025, 0.5, 0.95, 0.975, 0.999, 1 - 1e-9, 1.0], np.linspace(0.01, 0.99, 37)])
    assert np.array_equal(chi2.ppf(q, df), reference.ppf(q, df))
    p = q[(q > 0) & (q < 1)]
    assert np.array_equal(chi2.isf(p, df), reference.isf(p, df))
    x = np.concatenate([[-5.0, -1e-9, 0.0, 1e-300, np.inf], np.linspace(0.0, 4.0 * df, 81)])
    assert np.array_equal(chi2.cdf(x, df), reference.cdf(x, df))
    grid = np.linspace(-3.0, 3.0 * df, 64)[None, :] - np.linspace(0.0, df, 5)[:, None]  # 2-D, as the CUSUM's chain
    assert np.array_equal(chi2.cdf(grid, df), reference.cdf(grid, df))


def test_the_quantiles_invert_the_distribution() -> None:
    q = np.linspace(0.001, 0.999, 50)
    for df in (1, 4, 16):
        assert np.allclose(chi2.cdf(chi2.ppf(q, df), df), q, rtol=0, atol=1e-12)
        assert np.allclose(chi2.cdf(chi2.isf(q, df), df), 1.0 - q, rtol=0, atol=1e-12)
    assert chi2.ppf(0.5, 2) == pytest.approx(2.0 * np.log(2.0), rel=1e-14)  # the median of chi2(2) is 2 ln 2


def test_bad_probabilities_give_nan_as_scipy_stats_does() -> None:
    for q in (-0.1, 1.5, np.nan):
        assert np.isnan(chi2.ppf(q, 3)) and np.isnan(reference.ppf(q, 3))


def test_the_band_is_the_two_sided_quantiles() -> None:
    for level, df in ((0.95, 16), (0.99, 3), (0.5, 1)):
        lo, hi = chi2.band(level, df)
        assert (lo, hi) == tuple(reference.ppf([(1.0 - level) / 2.0, (1.0 + level) / 2.0], df))
        assert reference.cdf(hi, df) - reference.cdf(lo, df) == pytest.approx(level, abs=1e-12)
