"""The compiled 6-DOF navigation (``shoal.models.navigation6``, ``shoal.models.sensors6``,
``shoal.sim.engines.remus_navigation``) is the numpy one of ``shoal.sensing``: the filter step by step on random
states (prediction, each sensor's update, the gates, an excluded sensor, the NEES), model-aided, whole trajectories
with every sensor fault kind and the FDI's exclusion, and in the path-following engines; a singular innovation
covariance or a state that is not finite is a divergence on both."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from shoal.errors import SimulationError
from shoal.models import navigation6 as n6
from shoal.sensing import ekf6
from shoal.sensing import sensors6 as s6
from shoal.sensing.faults6 import SensorFault6
from shoal.sensing.navigation6 import Navigation6, navigate_trajectory
from shoal.sensing.sensor_fdi import SensorFdiParams
from shoal.sim.engines import remus_navigation as rn
from shoal.vehicles.remus_autopilot import follow

PATH = [[0.0, 0.0, 0.0], [300.0, 0.0, 15.0], [300.0, 100.0, 15.0]]
#: One step of the compiled filter against numpy's: the same arithmetic in another order (sums of 16 products, a
#: Gauss-Jordan inverse of S for LAPACK's solves), relative to the largest entry.
STEP_RTOL = 1e-12
BEACON = (40.0, -30.0, 0.0)


def _state(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=ekf6.NX6) * 0.5
    x[3:5] *= 0.4  # roll and pitch within +-30 degrees
    a = rng.normal(size=(ekf6.NX6, ekf6.NX6))
    P = a @ a.T * 0.01 + np.eye(ekf6.NX6) * 0.02
    return x, P, rng.normal(size=s6.N6_SLOTS)


def _measurement(x: np.ndarray, noise: np.ndarray, arrived: tuple[bool, ...], outlier: float = 0.0) -> np.ndarray:
    m = np.zeros(s6.N6_SLOTS)
    m[s6.M6_Z], m[s6.M6_ROLL], m[s6.M6_PITCH], m[s6.M6_YAW] = x[2], x[3], x[4], x[5] + x[15]
    m[s6.M6_P : s6.M6_R + 1] = x[9:12] + x[12:15]
    m[s6.M6_U : s6.M6_W + 1] = x[6:9]
    m[s6.M6_X], m[s6.M6_Y] = x[0] + outlier, x[1]
    m[s6.M6_RANGE] = np.linalg.norm(x[0:3] - np.array(BEACON))
    m[: s6.M6_RANGE + 1] += 0.05 * noise[: s6.M6_RANGE + 1]
    flags = (s6.M6_FIX_OK, s6.M6_RANGE_OK, s6.M6_Z_OK, s6.M6_ATT_OK, s6.M6_VEL_OK, s6.M6_RATE_OK)
    for flag, ok in zip(flags, arrived, strict=True):
        m[flag] = 1.0 if ok else 0.0
    return m


def _scale(a: np.ndarray) -> float:
    return float(np.max(np.abs(a)))


def _kernel(params: ekf6.Ekf6Params, model: Any = None) -> rn.CompiledFilter6:
    return rn.CompiledFilter6(ekf6.filter_numbers(params, params.gates()), ekf6.FILTER_LAYOUT, model)


def _mask(names: frozenset[str] | set[str]) -> np.ndarray:
    return np.array([name in names for name in ekf6.SENSORS6])


@pytest.mark.parametrize(
    ("seed", "arrived", "excluded", "beacon", "outlier"),
    [
        (0, (True,) * 6, frozenset(), BEACON, 0.0),
        (1, (True, False, True, True, False, True), frozenset({"attitude"}), BEACON, 0.0),
        (2, (True,) * 6, frozenset({"dvl", "gyro"}), None, 0.0),
        (3, (True, True, False, False, True, True), frozenset(), BEACON, 60.0),  # the fix gated out
        (4, (False,) * 6, frozenset(), BEACON, 0.0),
    ],
)
def test_a_compiled_step_is_the_numpy_step(
    seed: int, arrived: tuple[bool, ...], excluded: frozenset[str], beacon: Any, outlier: float
) -> None:
    params = ekf6.Ekf6Params(beacon=beacon)
    gates = params.gates()
    x, P, noise = _state(seed)
    m = _measurement(x, noise, arrived, outlier)
    q = params.process_psd()
    xa, Pa = ekf6.ekf6_predict(x, P, 0.05, q)
    xa, Pa, ups = ekf6.ekf6_update(xa, Pa, m, params, excluded, gates)
    k = _kernel(params)
    xb, Pb = x.copy(), P.copy()
    assert k.step(xb, Pb, q, 0.05, True, m, None, _mask(excluded)) == n6.OK
    np.testing.assert_allclose(xb, xa, rtol=0, atol=STEP_RTOL * _scale(xa))
    np.testing.assert_allclose(Pb, Pa, rtol=0, atol=STEP_RTOL * _scale(Pa))
    assert {name for s, name in enumerate(ekf6.SENSORS6) if k.arrived[s]} == set(ups)
    for s, name in enumerate(ekf6.SENSORS6):
        if name not in ups:
            assert np.isnan(k.nis[s]) and np.all(np.isnan(k.inno[s])), name
            continue
        up = ups[name]
        assert bool(k.used[s]) == up.used, name
        assert k.nis[s] == pytest.approx(up.nis, rel=1e-10), name
        np.testing.assert_allclose(k.inno[s], up.innovation, rtol=0, atol=1e-13)
    if outlier:
        assert not ups["position"].used  # the gate rejects the 60 m outlier, on both
    truth = x + 0.01
    nees, std = k.nees_std(xb, Pb, truth)
    assert nees == pytest.approx(ekf6.nees16(xa, Pa, truth), rel=1e-9)
    np.testing.assert_allclose(std, np.sqrt(np.diagonal(Pa)), rtol=1e-12)


def test_the_model_aided_prediction_is_numpys() -> None:
    """The REMUS 100's acceleration at the prior and its restoring moments' derivative, as Navigation6 adds them."""
    nav = Navigation6(seed=3)
    run = nav.start((0.0, 0.0, 5.0, 0.05, -0.1, 0.3), (1.4, 0.05, -0.02, 0.01, 0.02, -0.03), 0.05, 10)
    act = (0.1, -0.05, 1200.0)
    accel, jac = Navigation6._accel(run, act)
    assert accel is not None and jac is not None
    xa, Pa = ekf6.ekf6_predict(run.x, run.P, run.dt, run.q, accel, jac)
    k = _kernel(run.params, nav._model())
    xb, Pb = run.x.copy(), run.P.copy()
    m = np.zeros(s6.N6_SLOTS)  # nothing arrives: the prediction alone
    assert k.step(xb, Pb, run.q, run.dt, True, m, act, _mask(set())) == n6.OK
    assert not np.any(k.arrived)
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-13 * _scale(xa))
    np.testing.assert_allclose(Pb, Pa, rtol=0, atol=STEP_RTOL * _scale(Pa))
    assert np.max(np.abs(xb[6:12] - run.x[6:12])) > 1e-4  # the acceleration acted


@pytest.fixture(scope="module")
def trajectory() -> Any:
    return follow(PATH, dt=0.05, t_final=130.0)


def test_a_trajectory_navigated_compiled_is_navigated_by_numpy(trajectory: Any) -> None:
    """Over 130 s with the sensor FDI and a depth bias at 100 s: the same estimates, the same alarm at the same step,
    the same sensor excluded and the same re-run estimate of the bias."""
    sigma = s6.DepthParams().sigma_m
    suite = s6.SensorSuite6(faults=(SensorFault6(1, "depth", "bias", 100.0, magnitude=5 * sigma),))
    nav = Navigation6(suite, seed=4, fdi=SensorFdiParams())
    r = trajectory
    a = navigate_trajectory(nav, r.eta, r.nu, 0.05, r.actual)
    b = navigate_trajectory(nav, r.eta, r.nu, 0.05, r.actual, kernel=rn.CompiledFilter6)
    assert set(a.alarms) == set(b.alarms) == {"depth"} and a.excluded == b.excluded == ("depth",)
    assert a.alarms["depth"][0] == b.alarms["depth"][0]
    np.testing.assert_allclose(b.alarms["depth"][1], a.alarms["depth"][1], rtol=1e-9)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.std, a.std, rtol=1e-9)
    np.testing.assert_allclose(b.nees, a.nees, rtol=1e-7)
    np.testing.assert_array_equal(np.isnan(b.nis), np.isnan(a.nis))  # the same sensors arrived
    ok = ~np.isnan(a.nis)
    np.testing.assert_allclose(b.nis[ok], a.nis[ok], rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize(
    "faults",
    [
        (SensorFault6(1, "attitude", "stuck", 40.0, end=80.0), SensorFault6(1, "dvl", "dropout", 60.0, end=70.0)),
        (SensorFault6(1, "position", "outlier", 30.0, magnitude=5.0), SensorFault6(1, "gyro", "drift", 50.0,
                                                                                  magnitude=1e-4)),
        (SensorFault6(1, "yaw", "bias", 45.0, magnitude=3.1), SensorFault6(1, "range", "bias", 20.0, magnitude=2.0),
         SensorFault6(2, "depth", "bias", 10.0, magnitude=1.0)),  # another vehicle's: not applied
    ],
    ids=["stuck attitude, dvl dropout", "fix outliers, gyro drift", "yaw wrapped, range bias"],
)  # fmt: skip
def test_every_fault_kind_is_sensed_and_tested_as_numpy_does(trajectory: Any, faults: tuple[SensorFault6, ...]) -> None:
    """The whole compiled step (sensors, faults, filter, FDI tests) against the numpy one, beacon ranges on: the
    same arrivals, the same estimates, the same alarms at the same steps."""
    suite = s6.SensorSuite6(range=s6.RangeParams(beacon=BEACON), faults=faults)
    nav = Navigation6(suite, seed=6, fdi=SensorFdiParams(), agent=1)
    r = trajectory
    a = navigate_trajectory(nav, r.eta, r.nu, 0.05, r.actual)
    b = navigate_trajectory(nav, r.eta, r.nu, 0.05, r.actual, kernel=rn.CompiledFilter6)
    assert a.alarms.keys() == b.alarms.keys() and a.excluded == b.excluded
    for name, (t, _) in a.alarms.items():
        assert b.alarms[name][0] == t, name
    np.testing.assert_array_equal(b.truth, a.truth)  # the sensors' walks and the truth of the states: to the bit
    np.testing.assert_array_equal(np.isnan(b.nis), np.isnan(a.nis))
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-9)
    ok = ~np.isnan(a.nis)
    np.testing.assert_allclose(b.innovation[ok], a.innovation[ok], rtol=0, atol=1e-9)


def test_the_fault_slots_are_the_sensors_slots() -> None:
    from shoal.sensing.faults6 import FAULT_SLOTS, SLOTS

    for i, (slots, ok, _) in enumerate(SLOTS.values()):
        row = FAULT_SLOTS[i]
        assert int(row[0]) == len(slots) and tuple(int(v) for v in row[1 : 1 + len(slots)]) == slots and row[4] == ok


def test_a_state_that_is_not_finite_is_a_divergence_on_both() -> None:
    nav = Navigation6(agent=3)
    eta, nu = (0.0, 0.0, 5.0, 0.0, 0.0, 0.2), (1.5, 0.0, 0.0, 0.0, 0.0, 0.0)
    for kernel in (None, rn.CompiledFilter6):
        run = nav.start(eta, nu, 0.05, 4, kernel)
        nav.step(run, 0, eta, nu)
        run.x[7] = math.nan
        with pytest.raises(SimulationError, match=r"vehicle 3's navigation filter diverged at t = 0\.05 s"):
            nav.step(run, 1, eta, nu)


def test_a_singular_innovation_covariance_is_refused_as_numpy_refuses_it() -> None:
    params = ekf6.Ekf6Params()
    x, P, noise = _state(5)
    P[2, :] = P[:, 2] = 0.0
    P[2, 2] = -(params.depth_sigma**2)  # S = H P H^T + R = 0 for the depth
    m = _measurement(x, noise, (False, False, True, False, False, False))
    with pytest.raises(np.linalg.LinAlgError):
        ekf6.ekf6_update(x, P, m, params, frozenset(), params.gates())
    assert _kernel(params).step(x.copy(), P.copy(), params.process_psd(), 0.05, False, m, None, _mask(set())) == n6.SINGULAR
    # through the navigation: a divergence named with the vehicle and the time, on either filter
    nav = Navigation6(agent=2)
    for kernel in (None, rn.CompiledFilter6):
        run = nav.start(tuple(x[0:6]), tuple(x[6:12]), 0.05, 4, kernel)
        run.P = P.copy()  # the depth's innovation covariance is zero at the first update
        with pytest.raises(SimulationError, match="vehicle 2's navigation filter diverged at t = 0 s"):
            nav.step(run, 0, tuple(x[0:6]), tuple(x[6:12]))


def test_a_small_inverse_is_the_inverse() -> None:
    rng = np.random.default_rng(0)
    out, work = np.zeros((3, 3)), np.zeros((3, 3))
    for n in (1, 2, 3):
        a = rng.normal(size=(3, 3))
        if n > 1:
            a[0, 0] = 0.0  # a zero on the diagonal: pivoting needed
        assert n6.invert(a, n, out, work) == n6.OK
        np.testing.assert_allclose(out[:n, :n] @ a[:n, :n], np.eye(n), atol=1e-12)
    assert n6.invert(np.zeros((3, 3)), 2, out, work) == n6.SINGULAR


def test_a_navigating_survey_flies_the_same_on_both_engines(path_scenario_raw: Any) -> None:
    """The fleet flying on its compiled estimates flies as on numpy's (closed loop: the estimate steers)."""
    from shoal.scenarios.path_section import build_path_scenario
    from shoal.study.path_following import run_path_following

    raw = path_scenario_raw(depth=5, t_final=40.0, record_every=5, sensing6={"fdi": {}})
    sc = build_path_scenario(raw, "test")
    a, b = (run_path_following(sc.with_changes(engine=e)) for e in ("numpy", "numba"))
    assert a.eta_est is not None and b.eta_est is not None and a.navigation is not None and b.navigation is not None
    np.testing.assert_allclose(b.eta_est, a.eta_est, rtol=0, atol=1e-8)
    np.testing.assert_allclose(b.eta, a.eta, rtol=0, atol=1e-8)
    for ra, rb in zip(a.navigation, b.navigation, strict=True):
        np.testing.assert_allclose(rb.x, ra.x, rtol=0, atol=1e-8)
        assert ra.alarms.keys() == rb.alarms.keys()
    assert not math.isnan(float(a.eta_est[-1, 0, 0]))
