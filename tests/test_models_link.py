"""shoal.models.link: the network's arithmetic, once for both engines (numpy arrays, numba scalars)."""

from __future__ import annotations

import numpy as np
import pytest

from shoal.models import link
from shoal.network.draws import STREAM_LOSS, link_prefix, uniform


def test_cubic_weights_reproduce_a_cubic_and_sum_to_one() -> None:
    x = np.linspace(-0.5, 3.5, 41)
    w = link.cubic_weights(x)
    np.testing.assert_allclose(sum(w), 1.0, rtol=0, atol=1e-13)
    f = [q**3 - 2.0 * q + 0.5 for q in range(4)]
    np.testing.assert_allclose(link.cubic_value(*w, *f), x**3 - 2.0 * x + 0.5, rtol=1e-12, atol=1e-12)


def test_history_stencil_centres_the_cubic_and_clips_to_the_samples() -> None:
    # 10 samples at t = 0, 0.1, ..., 0.9 (k = 9), buffer not wrapped (a = -1)
    p, fp, lo, x = link.history_stencil(np.array([0.43, -1.0, 5.0, 0.05]), 0.0, 0.1, 9, -1)
    np.testing.assert_allclose(p, [4.3, 0.0, 9.0, 0.5])
    np.testing.assert_array_equal(lo, [3.0, -1.0, 6.0, -1.0])  # two nodes below 4.3 and two above
    np.testing.assert_allclose(x, p - lo)
    assert fp[1] == p[1] and fp[2] == p[2]  # the ends are samples themselves
    _, _, lo2, _ = link.history_stencil(0.05, 0.0, 0.1, 1, -1)  # two samples: linear
    assert lo2 == 0.0
    assert link.history_span(3, 5) == (2, -1) and link.history_span(12, 5) == (11, 7)


def test_delay_quantization_weight_and_loss() -> None:
    assert link.travel_time(np.array([300.0, 300.0]), np.array([1500.0, 0.0])).tolist() == [0.2, 0.0]
    assert link.packet_delay(0.5, 0.064, 0.0, 0.2) == pytest.approx(0.764, rel=1e-15)
    assert link.quantize(np.array([0.26, -7.0, 1.0e9]), 0.5, 100.0).tolist() == [0.5, -7.0, 100.0]
    w = link.weight_in_range(np.array([2.0, 2.0, 2.0]), np.array([1.0, 0.0, 1.0]), np.array([50.0, 50.0, 5.0]), 10.0, np.inf)
    assert w.tolist() == [0.0, 2.0, 2.0]  # the leader's link has no proximity cutoff
    assert link.weight_in_range(3.0, 0.0, 120.0, np.inf, 100.0) == 0.0
    assert link.range_loss(0.1, np.array([300.0, 800.0, 2000.0]), 400.0, 1200.0).tolist() == [0.1, 0.55, 1.0]
    # Gilbert-Elliott: good -> bad if v < p_gb, bad -> good if v < p_bg
    assert link.gilbert_elliott_bad(np.array([0, 0, 1, 1]), np.array([0.1, 0.3, 0.1, 0.3]), 0.2, 0.25).tolist() == [1, 0, 0, 1]
    assert link.is_lost(np.array([0.1, 0.9, 0.9]), 0.5, np.array([1.0, 1.0, 99.0]), 50.0).tolist() == [True, False, True]
    assert link.held_value(1.0, 2.0, 0.25, 1.0) == 1.5 and link.held_value(1.0, 2.0, 0.25, 0.0) == 1.0
    assert link.schedule_entry(np.array([-np.inf, 1.0, 2.0]), 3, 1.0 - 1e-12) == 1  # within TIME_EPS of a start
    assert link.next_send(0.3, 1.0, 0.3) == pytest.approx(1.2) and link.is_due(1.0 + 1e-10, 1.0)


def test_unit_draw_is_the_last_round_of_the_numpy_draws() -> None:
    keys = np.array([3, 8, 11], dtype=np.int64)
    packets = np.array([0, 5, 123456], dtype=np.int64)
    with np.errstate(over="ignore"):
        got = link.unit_draw(link_prefix(17, STREAM_LOSS, keys), packets)
    np.testing.assert_array_equal(got, uniform(17, STREAM_LOSS, keys, packets))


def test_numba_scalars_give_the_numpy_arrays_bits() -> None:
    """The functions inlined into the compiled kernel give, link by link, what numpy gives on arrays."""
    numba = pytest.importorskip("numba")
    from shoal.models.compiled import register_models

    register_models()

    def scalar(t_d: float, d: float, c: float, v: float, s: float, u: float, r0: float, r1: float) -> tuple[float, ...]:
        _, _, lo, x = link.history_stencil(t_d, 0.0, 0.01, 40, -1)
        w0, w1, w2, w3 = link.cubic_weights(x)
        return (
            lo,
            link.cubic_value(w0, w1, w2, w3, v, s, u, d),
            link.packet_delay(0.1, 0.05, 0.3 * u, link.travel_time(d, c)),
            link.quantize(v, s, 3.0),
            link.range_loss(0.2, d, r0, r1),
            1.0 * link.gilbert_elliott_bad((u > 0.5) * 1, u, 0.3, 0.4),
            link.weight_in_range(0.7, 1.0, d, 90.0, 120.0),
            link.ahead_fraction(t_d, 0.3, 0.005),
        )

    compiled = numba.njit(scalar)
    rng = np.random.default_rng(5)
    n = 64
    cols = (rng.uniform(-0.1, 0.5, n), rng.uniform(0, 200, n), rng.choice([0.0, 1500.0], n), rng.normal(0, 2, n),
            rng.uniform(0.01, 1, n), rng.uniform(0, 1, n), rng.uniform(0, 50, n), rng.uniform(100, 150, n))  # fmt: skip
    want = scalar(*cols)  # numpy arrays through the same function
    for i in range(n):
        got = compiled(*(float(col[i]) for col in cols))
        for j, (g, w) in enumerate(zip(got, want, strict=True)):
            assert g == np.broadcast_to(w, (n,))[i], (i, j)
