"""Metrics on synthetic Result objects with known signals (thesis 3.7 metric definitions)."""

from __future__ import annotations

import numpy as np
import pytest

from shoal.metrics import (
    METRIC_NAMES,
    MetricSpec,
    compute_metrics,
    max_abs_control_effort,
    max_error,
    settling_time,
    steady_state_error,
    team_rms,
)
from shoal.sim.result import Result

DT = 0.01
T = np.round(np.arange(0.0, 10.0 + DT / 2, DT), 10)


def _spec(**kw: object) -> MetricSpec:
    """The metric spec these tests were written for: error z1 - z1d, max over the window."""
    base: dict[str, object] = {"error_reference": "desired", "steady_statistic": "max"}
    base.update(kw)
    return MetricSpec(**base)  # type: ignore[arg-type]


def make_result(
    error: np.ndarray,
    *,
    tau: np.ndarray | None = None,
    u: np.ndarray | None = None,
    psi: np.ndarray | None = None,
    leader: np.ndarray | None = None,
    sigma: np.ndarray | None = None,
    t: np.ndarray = T,
) -> Result:
    """A Result whose desired-trajectory error z1 - z1d equals ``error`` (T, N, 3)."""
    n_t, n = error.shape[:2]
    z1d = np.zeros((n_t, n, 3))
    z1d[..., 0] = 1.0 + t[:, None]  # some non-trivial desired trajectory
    eta = z1d + error
    if psi is not None:  # override the heading (and keep the error definition consistent)
        eta[..., 2] = psi
        z1d[..., 2] = psi - error[..., 2]
    zeros = np.zeros((n_t, n, 3))
    return Result(
        scheme="semi_desired",
        t=t,
        eta=eta,
        nu=zeros,
        tau=zeros if tau is None else tau,
        tau_applied=zeros if tau is None else tau,
        z1d=z1d,
        z1d_dot=zeros,
        u=zeros if u is None else u,
        leader=np.zeros((n_t, 3)) if leader is None else leader,
        sigma=np.zeros((n, 3)) if sigma is None else sigma,
    )


def decays(rates: np.ndarray) -> np.ndarray:
    """Errors exp(-rate t) for rates (N, 3)."""
    return np.exp(-T[:, None, None] * rates[None])


RATES = np.array([[1.0, 2.0, 0.5], [1.5, 3.0, 0.8]])


def first_grid_time_at_or_after(x: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(T, x - 1e-12)
    return T[idx]


def test_settling_time_zero_reference_exponential() -> None:
    r = make_result(decays(RATES))
    spec = _spec(settling_reference="zero", settling_band_relative=0.02)
    ts = settling_time(r, spec)
    expected = first_grid_time_at_or_after(np.log(50.0) / RATES)  # exp(-a t) = 0.02
    np.testing.assert_allclose(ts, expected, atol=1e-9)


def test_settling_time_final_reference_exponential() -> None:
    r = make_result(decays(RATES))
    spec = _spec(settling_reference="final", settling_band_relative=0.05)
    ts = settling_time(r, spec)
    eT = np.exp(-10.0 * RATES)
    # |e - e(T)| = exp(-a t) - e(T) <= 0.05 (1 - e(T))
    expected = first_grid_time_at_or_after(-np.log(0.05 * (1 - eT) + eT) / RATES)
    np.testing.assert_allclose(ts, expected, atol=1e-9)


def test_settling_time_final_reference_ignores_offset() -> None:
    """A constant steady-state offset settles under 'final' but not under 'zero'."""
    e = 3.0 + decays(RATES)
    r = make_result(e)
    ts_final = settling_time(r, _spec(settling_reference="final", settling_band_relative=0.02))
    assert np.all(np.isfinite(ts_final)) and np.all(ts_final < 10.0)
    ts_zero = settling_time(r, _spec(settling_reference="zero", settling_band_relative=0.02))
    assert np.all(np.isnan(ts_zero))


def test_settling_time_late_excursion_and_absolute_band() -> None:
    e = np.zeros((T.size, 1, 3))
    e[:, 0, 0] = np.where(T < 1.0, 1.0, 0.0)
    e[(T >= 6.0) & (T < 6.5), 0, 0] = 0.5  # leaves the band again at t = 6
    e[:, 0, 1] = np.where(T < 2.0, 1.0, 0.0)
    e[:, 0, 2] = 0.001 * np.sin(T)  # small wiggle: inside a 0.01 absolute band throughout
    spec = _spec(settling_reference="zero", settling_band_relative=0.0, settling_band_absolute=0.01)
    ts = settling_time(r := make_result(e), spec)
    assert ts[0, 0] == pytest.approx(6.5)
    assert ts[0, 1] == pytest.approx(2.0)
    assert ts[0, 2] == pytest.approx(0.0)
    # counted from t_from
    ts2 = settling_time(r, spec, t_from=1.5)
    assert ts2[0, 1] == pytest.approx(0.5)
    assert ts2[0, 0] == pytest.approx(5.0)


def test_steady_state_error_statistics() -> None:
    e = np.zeros((T.size, 2, 3))
    e[:, 0, 0] = np.where(T >= 8.0, 2.0, 100.0)  # constant 2 in the last 2 s
    e[:, 1, 1] = np.where(T >= 8.0, T - 8.0, 100.0)  # ramp 0..2 in the last 2 s
    e[:, 1, 2] = -np.where(T >= 8.0, 1.0, 100.0)  # sign does not matter
    r = make_result(e)
    ramp = T[T >= 8.0 - 1e-9] - 8.0

    def sse(stat: str) -> np.ndarray:
        return steady_state_error(r, _spec(steady_window=2.0, steady_statistic=stat))  # type: ignore[arg-type]

    mx, mean, rms, final = sse("max"), sse("mean"), sse("rms"), sse("final")
    assert mx[0, 0] == mean[0, 0] == rms[0, 0] == final[0, 0] == pytest.approx(2.0)
    assert mx[1, 1] == pytest.approx(2.0)
    assert mean[1, 1] == pytest.approx(ramp.mean())
    assert rms[1, 1] == pytest.approx(np.sqrt(np.mean(ramp**2)))
    assert final[1, 1] == pytest.approx(2.0)
    assert mx[1, 2] == pytest.approx(1.0)
    assert mean[1, 1] == pytest.approx(1.0, abs=1e-9)
    assert rms[1, 1] == pytest.approx(np.sqrt(4.0 / 3.0), rel=3e-3)
    np.testing.assert_array_equal(mx[0, 1:], 0.0)
    # a longer window reaches the large early values
    assert steady_state_error(r, _spec(steady_window=9.0))[0, 0] == 100.0


def test_max_error() -> None:
    e = np.zeros((T.size, 2, 3))
    e[:, 0, 0] = np.sin(T)
    e[:, 1, 2] = -5.0 * np.exp(-T)
    r = make_result(e)
    m = max_error(r, _spec())
    assert m.shape == (2, 3)
    assert m[0, 0] == pytest.approx(1.0, abs=1e-4)
    assert m[1, 2] == pytest.approx(5.0)
    assert m[0, 1] == 0.0
    late = max_error(r, _spec(), t_from=5.0)
    assert late[1, 2] == pytest.approx(5.0 * np.exp(-5.0))


def test_max_abs_control_effort_signals() -> None:
    n = 2
    tau = np.zeros((T.size, n, 3))
    tau[:, 0, 0] = 3.0 * np.cos(T)
    tau[:, 1, 1] = -7.0
    tau[:, 1, 2] = 2.0 * T
    u = np.zeros((T.size, n, 3))
    u[:, 0, 2] = -0.25
    psi = np.full((T.size, n), np.pi / 2)  # heading north: body surge is earth y
    r = make_result(np.zeros((T.size, n, 3)), tau=tau, u=u, psi=psi)
    body = max_abs_control_effort(r, _spec(effort_signal="tau_body"))
    assert body[0, 0] == pytest.approx(3.0)
    assert body[1, 1] == pytest.approx(7.0)
    assert body[1, 2] == pytest.approx(20.0)
    earth = max_abs_control_effort(r, _spec(effort_signal="tau_earth"))
    assert earth[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert earth[0, 1] == pytest.approx(3.0)
    assert earth[1, 0] == pytest.approx(7.0)
    assert earth[1, 2] == pytest.approx(20.0)
    acc = max_abs_control_effort(r, _spec(effort_signal="u"))
    assert acc[0, 2] == 0.25 and acc[1].sum() == 0.0
    assert max_abs_control_effort(r, _spec(), t_from=5.0)[1, 2] == pytest.approx(20.0)
    assert max_abs_control_effort(r, _spec(), t_from=0.0)[0, 0] == pytest.approx(3.0)


def test_team_rms() -> None:
    v = np.array([[3.0, 1.0, 0.0], [4.0, 1.0, 2.0]])
    np.testing.assert_allclose(team_rms(v, axis=0), [np.sqrt(12.5), 1.0, np.sqrt(2.0)])
    assert float(team_rms(v.reshape(-1), axis=0)) == pytest.approx(np.sqrt((9 + 1 + 16 + 1 + 4) / 6))
    assert float(team_rms(v, axis=(0, 1))) == pytest.approx(np.sqrt(31 / 6))
    # NaN entries (never settled) are left out
    w = np.array([[np.nan, 2.0], [4.0, np.nan]])
    np.testing.assert_allclose(team_rms(w, axis=0), [4.0, 2.0])
    assert np.isnan(team_rms(np.array([[np.nan], [np.nan]]), axis=0)[0])


def test_team_rms_reproduces_thesis_table_3_16_style_value() -> None:
    # three agents x three dofs: the RMS of nine values
    vals = np.arange(1.0, 10.0).reshape(3, 3)
    assert float(team_rms(vals.reshape(-1))) == pytest.approx(np.sqrt(np.mean(vals**2)))


def test_error_reference_desired_vs_formation() -> None:
    n = 2
    e = 0.1 * np.ones((T.size, n, 3))
    leader = np.stack([T, 2 * T, np.zeros_like(T)], axis=1)
    sigma = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    r = make_result(e, leader=leader, sigma=sigma)
    np.testing.assert_allclose(r.error("desired"), e, atol=1e-12)
    np.testing.assert_allclose(r.error("formation"), r.eta - leader[:, None] - sigma[None], atol=1e-12)
    md = max_error(r, MetricSpec(error_reference="desired"))
    mf = max_error(r, MetricSpec(error_reference="formation"))
    np.testing.assert_allclose(md, 0.1)
    expected_f = np.abs(r.eta - leader[:, None] - sigma[None]).max(axis=0)
    np.testing.assert_allclose(mf, expected_f)
    assert not np.allclose(md, mf)


def test_compute_metrics_keys_and_shapes() -> None:
    r = make_result(decays(RATES))
    m = compute_metrics(r, _spec(steady_window=1.0))
    assert tuple(m) == METRIC_NAMES
    for v in m.values():
        assert v.shape == (2, 3)
    np.testing.assert_allclose(m["max_error"], 1.0)
    np.testing.assert_allclose(m["steady_state_error"], np.exp(-9.0 * RATES))


def test_envelope_settling_handles_an_oscillating_steady_state() -> None:
    """A decaying transient onto a sinusoid of amplitude 0.2: settled once inside 0.2 + 2 % of the peak."""
    from shoal.metrics.definitions import MetricSpec, settling_time
    from shoal.sim.result import Result

    t = np.linspace(0.0, 60.0, 6001)
    e = 5.0 * np.exp(-t) + 0.2 * np.sin(t)
    n = t.size
    eta = np.zeros((n, 1, 3))
    eta[:, 0, 0] = e
    z = np.zeros((n, 1, 3))
    r = Result("semi_desired", t, eta, z, z, z, z, z, z, np.zeros((n, 3)), np.zeros((1, 3)))
    ts = settling_time(
        r,
        MetricSpec(
            error_reference="desired", settling_reference="envelope", settling_band_relative=0.02, settling_envelope_fraction=0.5
        ),
    )
    band = 0.2 + 0.02 * np.abs(e).max()
    expected = t[np.flatnonzero(np.abs(e) > band)[-1] + 1]
    assert ts[0, 0] == pytest.approx(expected)
    assert 1.0 < ts[0, 0] < 5.0


def test_formation_distance_error_is_zero_in_formation_and_measures_shape() -> None:
    from shoal.metrics import formation_distance_error

    sigma = np.array([[6.0, 0.0, 0.0], [3.0, 3.0, 0.0], [-3.0, 3.0, 0.0]])
    t = np.array([0.0, 1.0])
    eta = np.stack([sigma + np.array([10.0, -4.0, 0.3]), sigma * np.array([1.0, 1.0, 0.0])])  # translated, then exact
    eta[1, 2, 0] += 1.0  # agent 3 one metre out of shape at t = 1
    z = np.zeros_like(eta)
    r = Result("semi_desired", t, eta, z, z, z, z, z, z, np.zeros((2, 3)), sigma)
    ring3 = np.ones((3, 3)) - np.eye(3)
    fe = formation_distance_error(r, ring3)
    assert np.allclose(fe[0], 0.0)  # a translated formation has no shape error
    d23 = np.hypot(-2.0 - 3.0, 0.0)
    d13 = np.hypot(-2.0 - 6.0, 3.0)
    assert fe[1, 2] == pytest.approx(0.5 * (abs(d13 - np.hypot(9.0, 3.0)) + abs(d23 - 6.0)))
    assert fe[1, 0] == pytest.approx(0.5 * abs(d13 - np.hypot(9.0, 3.0)))


def test_recovery_time_counts_from_detection_inside_the_steady_envelope() -> None:
    """A fault bump on top of a steady 0.2 oscillation: recovered once back inside 0.2 + 5 % of the bump."""
    from shoal.metrics.definitions import recovery_time

    t = np.linspace(0.0, 60.0, 60001)
    bump = np.where(t >= 20.0, 2.0 * (1.0 - np.exp(-(t - 20.0))), 0.0)
    bump = np.where(t >= 25.0, bump[np.searchsorted(t, 25.0)] * np.exp(-(t - 25.0)), bump)
    e = 0.2 * np.sin(t / 3.0) + bump
    n = t.size
    eta = np.zeros((n, 1, 3))
    eta[:, 0, 0] = e
    z = np.zeros((n, 1, 3))
    r = Result("semi_desired", t, eta, z, z, z, z, z, z, np.zeros((n, 3)), np.zeros((1, 3)))
    spec = MetricSpec(error_reference="desired", recovery_band_relative=0.05, recovery_band_absolute=0.01)
    rt = recovery_time(r, spec, t_fault=20.0, t_detect=25.0)
    band = 0.05 * np.abs(e[t >= 20.0]).max() + np.abs(e[t >= 30.0]).max()
    expected = t[np.flatnonzero(np.abs(e) > band)[-1] + 1] - 25.0
    assert rt[0, 0] == pytest.approx(expected, abs=2e-3)
    assert 1.0 < rt[0, 0] < 5.0
    assert rt[0, 1] == 0.0  # never left the band
    # a run that ends before detection has no recovery time
    early = Result(
        "semi_desired",
        t[:20000],
        eta[:20000],
        z[:20000],
        z[:20000],
        z[:20000],
        z[:20000],
        z[:20000],
        z[:20000],
        np.zeros((20000, 3)),
        np.zeros((1, 3)),
    )
    assert np.isnan(recovery_time(early, spec, t_fault=20.0, t_detect=25.0)).all()


# ---------------------------------------------------------------------------- integral indices (IAE, ISE, energy)


def test_iae_ise_of_known_signals() -> None:
    from shoal.metrics import iae, ise

    e = np.zeros((T.size, 2, 3))
    e[:, 0, 0] = -2.0  # constant: IAE = 2 * 10 s, ISE = 4 * 10 s
    e[:, 1, 1] = np.exp(-T)  # IAE = 1 - exp(-10), ISE = (1 - exp(-20)) / 2
    e[:, 1, 2] = np.sin(T)  # |sin| over [0, 10]: three half-periods (2 each) + the rest
    r = make_result(e)
    got_iae, got_ise = iae(r, _spec()), ise(r, _spec())
    assert got_iae[0, 0] == pytest.approx(20.0, rel=1e-12)
    assert got_ise[0, 0] == pytest.approx(40.0, rel=1e-12)
    assert got_iae[1, 1] == pytest.approx(1 - np.exp(-10.0), rel=1e-4)  # trapezoid, dt = 0.01
    assert got_ise[1, 1] == pytest.approx((1 - np.exp(-20.0)) / 2, rel=1e-4)
    assert got_iae[1, 2] == pytest.approx(3 * 2 + (1 - np.cos(10.0 - 3 * np.pi)), rel=1e-4)
    assert got_iae[0, 1] == 0.0 and got_ise[1, 0] == 0.0
    # from t_from on: the constant error integrates over the last 4 s only
    assert iae(r, _spec(), t_from=6.0)[0, 0] == pytest.approx(8.0, rel=1e-9)


def test_control_energy_uses_the_chosen_effort_signal() -> None:
    from shoal.metrics import control_energy

    e = np.zeros((T.size, 1, 3))
    tau = np.zeros_like(e)
    tau[:, 0, 0] = 3.0
    u = np.zeros_like(e)
    u[:, 0, 2] = T  # integral of t^2 over [0, 10] = 1000 / 3
    r = make_result(e, tau=tau, u=u)
    body = control_energy(r, _spec(effort_signal="tau_body"))
    assert body[0, 0] == pytest.approx(9.0 * 10.0, rel=1e-12) and body[0, 2] == 0.0
    acc = control_energy(r, _spec(effort_signal="u"))
    assert acc[0, 2] == pytest.approx(1000.0 / 3.0, rel=1e-5) and acc[0, 0] == 0.0


def test_integral_metrics_units_and_short_runs() -> None:
    from shoal.metrics import INTEGRAL_METRIC_NAMES, integral_metrics
    from shoal.metrics.integral import integral_units

    assert integral_units("iae", _spec()) == ("m s", "m s", "rad s")
    assert integral_units("control_energy", _spec(effort_signal="tau_body")) == ("N² s", "N² s", "(N m)² s")
    assert integral_units("control_energy", _spec(effort_signal="u"))[2] == "(rad/s²)² s"
    with pytest.raises(KeyError, match="unknown integral metric"):
        integral_units("nope", _spec())
    one = make_result(np.ones((1, 2, 3)), t=np.array([0.0]))
    out = integral_metrics(one, _spec())
    assert tuple(out) == INTEGRAL_METRIC_NAMES
    assert all(v.shape == (2, 3) and np.isnan(v).all() for v in out.values())  # one sample: no integral


def test_integral_metrics_stay_out_of_the_default_metric_list() -> None:
    from shoal.metrics import INTEGRAL_METRIC_NAMES

    r = make_result(np.ones((T.size, 1, 3)))
    assert set(compute_metrics(r, _spec())) == set(METRIC_NAMES)
    assert not set(INTEGRAL_METRIC_NAMES) & set(METRIC_NAMES)


def test_envelope_settling_of_an_error_still_growing_at_the_end_is_not_settled() -> None:
    """An error that grows to the end never leaves a band that holds its peak: not settled (NaN), not 0 s.

    (A delay of 5 s on a 5 s run once gave "settled at 0 s" beside an 11 m steady-state error.)
    A constant error, inside its band from the start and steady, settles at 0 s; the batched
    metrics agree with the per-run ones.
    """
    from shoal.metrics.batched import batched_metrics

    growing = 0.1 + T[:, None, None] * np.array([[[1.0, 0.0, 0.0]]])  # grows to the end in x
    growing[..., 1] = 0.3  # constant: steady from the start
    growing[..., 2] = np.exp(-T)[:, None]  # decays
    r = make_result(growing)
    spec = _spec(settling_reference="envelope")
    ts = settling_time(r, spec)
    assert np.isnan(ts[0, 0])
    assert ts[0, 1] == 0.0
    assert 0.0 < ts[0, 2] < 10.0
    np.testing.assert_array_equal(batched_metrics([r], spec)[0]["settling_time"], ts)
    # the other references are unchanged: "zero" does not settle (outside its band at the end) either
    assert np.isnan(settling_time(r, _spec(settling_reference="zero"))[0, 0])
