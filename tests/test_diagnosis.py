"""The computed FDI against analytic residuals, implied detection times and long fault-free runs.

A small self-contained simulation drives it: the relative-velocity plant (FleetModel
methods, RK4, thrust held over each step), the thesis DSC law (read-only) or a constant
command, white sensor noise on the measured body velocity, an optional current and the
thesis uncertainty.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from shoal.control.dsc import DSCGains, dsc_law
from shoal.diagnosis import (
    FdiParams,
    current_bound_body,
    discretisation_bound,
    fdi_init,
    fdi_step,
    hessian_bound,
    implied_detection_time,
    jacobian_bound,
    noise_sigma,
    summarize,
    uncertainty_bound_body,
)
from shoal.environment import GaussMarkovParams, body_current, relative_plant_derivative, sample_gauss_markov
from shoal.errors import ScenarioError
from shoal.math.rotation import earth_to_body
from shoal.vehicles.catalog import get_vehicle
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import ThesisUncertainty

SIGMA_NU = np.array([0.01, 0.01, 0.002])  # DVL and gyro noise of shoal.sensing's defaults


@dataclass
class Run:
    t: np.ndarray
    residual: np.ndarray  # smoothed (n, N, 3)
    raw: np.ndarray  # raw observer residual
    threshold: np.ndarray
    severity: np.ndarray
    state: object


def _simulate(
    fleet: FleetModel,
    params: FdiParams,
    n_steps: int,
    nu0: np.ndarray,
    command: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
    fault: Callable[[float, np.ndarray], np.ndarray],
    *,
    noise: float = 0.0,  # actual noise as a multiple of the design level SIGMA_NU
    seed: int = 0,
    current: Callable[[float], np.ndarray] | None = None,
    current_max: float = 0.0,
    uncertainty: ThesisUncertainty | None = None,
    speed_max: float = 2.0,
    yaw_rate_max: float = 0.3,
    eta0: np.ndarray | None = None,
) -> Run:
    dt, n = params.dt, fleet.n_agents
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    eta = np.zeros((n, 3)) if eta0 is None else eta0.copy()
    vc_of = current or (lambda t: np.zeros((n, 2)))
    nu_r = nu0 - body_current(eta[:, 2], vc_of(0.0))
    noise_thr = params.n_sigma * noise_sigma(params, fleet, SIGMA_NU, speed_max, yaw_rate_max)  # design level
    cur_bound = current_bound_body(fleet, current_max, speed_max, yaw_rate_max)
    jac, hess = jacobian_bound(fleet, speed_max, yaw_rate_max), hessian_bound(fleet)

    def bound(eta: np.ndarray, nu: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        b = cur_bound.copy()
        if tau is not None:
            b += discretisation_bound(params, fleet, jac, hess, nu, tau)
        if uncertainty is not None:
            b += uncertainty_bound_body(fleet, uncertainty.bound(eta, nu))
        return b

    def disturbance(e: np.ndarray, w: np.ndarray) -> np.ndarray | None:
        if uncertainty is None:
            return None
        return -fleet.mass_times(earth_to_body(e[:, 2], uncertainty.value(e, w)))

    meas = nu0 + noise * SIGMA_NU * rng.standard_normal((n, 3))
    st = fdi_init(fleet, meas, bound(eta, nu0))
    out = {k: np.empty((n_steps, n, 3)) for k in ("residual", "raw", "threshold", "severity")}
    for k in range(n_steps):
        t = k * dt
        vc = vc_of(t)
        tau_cmd = command(t, eta, meas)
        tau = fault(t, tau_cmd)
        b = bound(eta, meas, tau_cmd)

        def f(e: np.ndarray, w: np.ndarray, tau: np.ndarray = tau, vc: np.ndarray = vc) -> tuple[np.ndarray, np.ndarray]:
            return relative_plant_derivative(fleet, e, w, tau, vc, disturbance(e, w + body_current(e[:, 2], vc)))

        k1 = f(eta, nu_r)
        k2 = f(eta + 0.5 * dt * k1[0], nu_r + 0.5 * dt * k1[1])
        k3 = f(eta + 0.5 * dt * k2[0], nu_r + 0.5 * dt * k2[1])
        k4 = f(eta + dt * k3[0], nu_r + dt * k3[1])
        eta = eta + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        nu_r = nu_r + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        nu = nu_r + body_current(eta[:, 2], vc)
        meas = nu + noise * SIGMA_NU * rng.standard_normal((n, 3))
        st, o = fdi_step(params, fleet, st, meas, tau_cmd, b, noise_thr)
        out["residual"][k], out["raw"][k], out["threshold"][k], out["severity"][k] = o.residual, st.r, o.threshold, o.severity
    return Run(t=(np.arange(n_steps) + 1) * dt, state=st, **out)


def _loe(agent: int, actuator: int, severity: float, onset: float) -> Callable[[float, np.ndarray], np.ndarray]:
    def apply(t: float, tau: np.ndarray) -> np.ndarray:
        out = tau.copy()
        if t >= onset - 1e-9:
            out[agent, actuator] *= 1.0 - severity
        return out

    return apply


def _healthy(t: float, tau: np.ndarray) -> np.ndarray:
    return tau


def _open_loop_surge(fleet: FleetModel, params: FdiParams, tau0: float, n_steps: int, severity: float, onset: float) -> Run:
    """Constant surge thrust from the matching steady speed: nu = (u, 0, 0), a linear plant."""
    u0 = tau0 / fleet.D[0, 0, 0]
    return _simulate(
        fleet,
        params,
        n_steps,
        np.array([[u0, 0.0, 0.0]]),
        lambda t, e, w: np.array([[tau0, 0.0, 0.0]]),
        _loe(0, 0, severity, onset),
        speed_max=0.0,
        yaw_rate_max=0.0,
    )


def test_residual_on_a_linear_case_matches_the_analytic_value() -> None:
    """Step fault f = -s tau0 at t_F: r = f (1 - exp(-K (t - t_F))), r_s the two-pole step response."""
    fleet = FleetModel((get_vehicle("thesis-model-2"),))
    params = FdiParams(dt=0.05, gain=(0.8, 0.8, 0.8), smoothing_time=2.0)
    tau0, s, t_f = 3.0, 0.6, 10.0
    run = _open_loop_surge(fleet, params, tau0, 1200, s, t_f)
    f = -s * tau0
    before = run.t <= t_f + 1e-9
    assert np.max(np.abs(run.raw[before])) < 1e-6  # the model is exact: no fault, no residual
    after = ~before
    tt = run.t[after] - t_f
    K, T = 0.8, 2.0
    np.testing.assert_allclose(run.raw[after, 0, 0], f * (1 - np.exp(-K * tt)), rtol=0, atol=1e-4 * abs(f))
    g = 1 - (K * T * np.exp(-tt / T) - np.exp(-K * tt)) / (K * T - 1)
    np.testing.assert_allclose(run.residual[after, 0, 0], f * g, rtol=0, atol=2e-2 * abs(f))
    assert np.max(np.abs(run.raw[:, 0, 1:])) < 1e-12  # sway and yaw see nothing


def test_sixty_percent_loe_found_within_the_implied_time_noise_free() -> None:
    fleet = FleetModel((get_vehicle("thesis-model-2"),))
    params = FdiParams(dt=0.05)
    tau0, s, t_f = 3.0, 0.6, 10.0
    run = _open_loop_surge(fleet, params, tau0, 2400, s, t_f)
    J = params.n_sigma * noise_sigma(params, fleet, SIGMA_NU)[0] + np.asarray(params.floor)
    implied = implied_detection_time(params, np.array([s * tau0, 0.0, 0.0]), J)
    summary = summarize(run.state)  # type: ignore[arg-type]
    assert np.isfinite(implied[0]) and np.all(np.isinf(implied[1:]))
    assert summary.detected_at[0] - t_f == pytest.approx(implied[0], abs=params.dt + 1e-9)
    np.testing.assert_array_equal(summary.isolated[0], [True, False, False])
    assert summary.severity[0, 0] == pytest.approx(s, abs=5e-3)
    # and not before the fault
    assert np.all(np.abs(run.residual[run.t < t_f]) < run.threshold[run.t < t_f])


def test_below_the_threshold_a_fault_goes_undetected() -> None:
    """A 2 % loss of 3 N (0.06 N) is under J: the threshold says so, and the FDI agrees."""
    fleet = FleetModel((get_vehicle("thesis-model-2"),))
    params = FdiParams(dt=0.05)
    J = params.n_sigma * noise_sigma(params, fleet, SIGMA_NU)[0] + np.asarray(params.floor)
    assert np.isinf(implied_detection_time(params, np.array([0.06, 0.0, 0.0]), J)[0])
    run = _open_loop_surge(fleet, params, 3.0, 1200, 0.02, 10.0)
    assert np.all(np.isnan(summarize(run.state).detected_at))  # type: ignore[arg-type]


def _dsc(fleet: FleetModel, speed: float = 1.0) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    gains = DSCGains.uniform(0.3, 0.8, 1.0, fleet.n_agents)
    lane = 10.0 * np.arange(fleet.n_agents)
    w = 2 * np.pi / 120.0

    def law(t: float, eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
        z = np.zeros((fleet.n_agents, 3))
        zd, zdd = z.copy(), z.copy()
        z[:, 0], zd[:, 0] = speed * t, speed
        z[:, 1] = lane + 5.0 * np.sin(w * t)
        zd[:, 1], zdd[:, 1] = 5.0 * w * np.cos(w * t), -5.0 * w * w * np.sin(w * t)
        z[:, 2], zd[:, 2], zdd[:, 2] = 0.3 * np.sin(w * t), 0.3 * w * np.cos(w * t), -0.3 * w * w * np.sin(w * t)
        return dsc_law(fleet, gains, eta, nu, z, zd, zdd, np.zeros_like(eta)).tau

    return law


def _fleet() -> FleetModel:
    return FleetModel(tuple(get_vehicle(n) for n in ("thesis-model-1", "thesis-model-2", "cybership2") * 2))


def _on_lanes(n: int, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Vehicles start on their lanes at the reference speed (the FDI watches steady operation)."""
    eta0 = np.zeros((n, 3))
    eta0[:, 1] = 10.0 * np.arange(n)
    nu0 = np.zeros((n, 3))
    nu0[:, 0] = speed
    return eta0, nu0


def test_closed_loop_loe_is_detected_isolated_and_sized_with_noise() -> None:
    fleet = _fleet()
    params = FdiParams(dt=0.1)
    t_f = 60.0
    eta0, nu0 = _on_lanes(6, 1.5)
    run = _simulate(fleet, params, 1800, nu0, _dsc(fleet, speed=1.5), _loe(1, 0, 0.6, t_f), noise=1.0, seed=3, eta0=eta0)
    summary = summarize(run.state)  # type: ignore[arg-type]
    assert np.isfinite(summary.detected_at[1]) and t_f < summary.detected_at[1] < t_f + 10.0
    np.testing.assert_array_equal(summary.isolated[1], [True, False, False])
    assert np.all(np.isnan(np.delete(summary.detected_at, 1)))
    assert summary.severity[1, 0] == pytest.approx(0.6, abs=0.05)


def test_no_false_alarm_over_a_long_fault_free_run_at_the_design_level() -> None:
    """Six vehicles, 10 minutes each (one vehicle-hour): noise, a Gauss-Markov current, the thesis uncertainty."""
    fleet = _fleet()
    params = FdiParams(dt=0.1)
    n_steps = 6000
    gm = GaussMarkovParams(mean_speed=0.15, speed_sigma=0.05, speed_mu=1 / 300, speed_max=0.25, direction_mu=1 / 300)
    series = sample_gauss_markov(gm, seed=4, dt=params.dt, n_steps=n_steps)

    def current(t: float) -> np.ndarray:
        vx, vy = series.velocity(np.full(6, t), 0.0, 0.0)
        return np.stack([vx, vy], axis=-1)

    eta0, nu0 = _on_lanes(6, 1.0)
    run = _simulate(
        fleet, params, n_steps, nu0, _dsc(fleet), _healthy, eta0=eta0,
        noise=1.0, seed=5, current=current, current_max=gm.speed_max,
        uncertainty=ThesisUncertainty(scale=0.2), speed_max=1.5, yaw_rate_max=0.2,
    )  # fmt: skip
    assert np.all(np.isnan(summarize(run.state).detected_at))  # type: ignore[arg-type]
    margin = np.max(np.abs(run.residual) / run.threshold)
    assert margin < 1.0
    # the run is informative: the residual uses a sizeable part of the threshold
    assert margin > 0.05


def test_bad_fdi_parameters_name_the_key() -> None:
    with pytest.raises(ScenarioError, match=r"fdi\.gain"):
        FdiParams(dt=0.1, gain=(30.0, 1.0, 1.0))
    with pytest.raises(ScenarioError, match=r"fdi\.confirm_steps"):
        FdiParams(dt=0.1, confirm_steps=0)


def test_a_float_fault_on_an_idle_actuator_is_invisible_and_on_a_working_one_is_not() -> None:
    """Float (u_a = 0): the discrepancy is -tau_cmd, so it shows only where |tau_cmd| > J."""
    fleet = FleetModel((get_vehicle("thesis-model-2"), get_vehicle("thesis-model-2")))
    params = FdiParams(dt=0.05)

    def float_fault(t: float, tau: np.ndarray) -> np.ndarray:
        out = tau.copy()
        if t >= 10.0 - 1e-9:
            out[0, 1] = 0.0  # agent 0: sway, commanded 0
            out[1, 0] = 0.0  # agent 1: surge, commanded 3 N
        return out

    u0 = 3.0 / fleet.D[0, 0, 0]
    run = _simulate(
        fleet, params, 1200, np.array([[u0, 0.0, 0.0], [u0, 0.0, 0.0]]),
        lambda t, e, w: np.array([[3.0, 0.0, 0.0], [3.0, 0.0, 0.0]]), float_fault, speed_max=0.0, yaw_rate_max=0.0,
    )  # fmt: skip
    summary = summarize(run.state)  # type: ignore[arg-type]
    assert np.isnan(summary.detected_at[0])
    np.testing.assert_array_equal(summary.isolated[1], [True, False, False])
    assert summary.severity[1, 0] == pytest.approx(1.0, abs=0.01)
