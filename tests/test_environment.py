"""Currents and the relative-velocity plant (Fossen 2011, ch. 10)."""

from __future__ import annotations

import numpy as np
import pytest

from shoal.environment import (
    ConstantCurrent,
    ExpressionCurrent,
    GaussMarkovParams,
    ShearCurrent,
    body_current,
    gauss_markov_step,
    ground_velocity,
    relative_plant_derivative,
    sample_gauss_markov,
)
from shoal.errors import ScenarioError
from shoal.vehicles.catalog import get_vehicle
from shoal.vehicles.model import FleetModel, VehicleModel


def _rk4(fleet: FleetModel, eta: np.ndarray, nu_r: np.ndarray, vc: np.ndarray, dt: float, n: int) -> list[tuple]:
    tau = np.zeros_like(nu_r)
    out = [(eta.copy(), nu_r.copy())]
    for _ in range(n):

        def f(e: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return relative_plant_derivative(fleet, e, w, tau, vc)

        k1 = f(eta, nu_r)
        k2 = f(eta + 0.5 * dt * k1[0], nu_r + 0.5 * dt * k1[1])
        k3 = f(eta + 0.5 * dt * k2[0], nu_r + 0.5 * dt * k2[1])
        k4 = f(eta + dt * k3[0], nu_r + dt * k3[1])
        eta = eta + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        nu_r = nu_r + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append((eta.copy(), nu_r.copy()))
    return out


def test_surge_drift_matches_the_analytic_exponential() -> None:
    """Vehicle at rest heading north, 0.3 m/s current to the north: u_r = -V exp(-d t/m)."""
    fleet = FleetModel((get_vehicle("thesis-model-2"),))
    V, dt, n = 0.3, 0.05, 2000
    vc = np.array([[V, 0.0]])
    eta0 = np.zeros((1, 3))
    nu_r0 = -body_current(eta0[:, 2], vc)  # at rest over ground
    traj = _rk4(fleet, eta0, nu_r0, vc, dt, n)
    m, d = fleet.M[0, 0, 0], fleet.D[0, 0, 0]
    for k in (0, 100, 500, 2000):
        t = k * dt
        eta, nu_r = traj[k]
        assert nu_r[0, 0] == pytest.approx(-V * np.exp(-d * t / m), abs=1e-9)
        x_exact = V * t - V * m / d * (1.0 - np.exp(-d * t / m))
        assert eta[0, 0] == pytest.approx(x_exact, abs=1e-8)
        assert abs(eta[0, 1]) < 1e-12 and abs(eta[0, 2]) < 1e-12


def test_oblique_current_transient_matches_the_analytic_exponentials() -> None:
    """m11 = m22, diagonal D: the Coriolis terms vanish for r = 0, surge and sway decay apart.

    Heading 0.7 rad, current towards 2.0 rad: u_r(t) = u_r(0) exp(-d11 t / m), v_r likewise
    with d22, and the position is the integral of R(psi) nu_r + V_c in closed form.
    """
    vehicle = VehicleModel("round", np.diag([30.0, 30.0, 4.0]), np.diag([3.0, 9.0, 1.0]))
    fleet = FleetModel((vehicle,))
    V, beta, psi = 0.25, 2.0, 0.7
    vc = np.array([[V * np.cos(beta), V * np.sin(beta)]])
    eta0 = np.array([[0.0, 0.0, psi]])
    w0 = -body_current(eta0[:, 2], vc)[0]
    traj = _rk4(fleet, eta0, w0[None, :], vc, 0.02, 1500)
    m, d1, d2 = 30.0, 3.0, 9.0
    R = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    for k in (50, 400, 1500):
        t = k * 0.02
        u = w0[0] * np.exp(-d1 * t / m)
        v = w0[1] * np.exp(-d2 * t / m)
        np.testing.assert_allclose(traj[k][1][0], [u, v, 0.0], atol=1e-9)
        integral = np.array([w0[0] * m / d1 * (1 - np.exp(-d1 * t / m)), w0[1] * m / d2 * (1 - np.exp(-d2 * t / m))])
        np.testing.assert_allclose(traj[k][0][0, :2], R @ integral + vc[0] * t, atol=1e-8)


@pytest.mark.parametrize("name", ["thesis-model-2", "cybership2"])
def test_uncontrolled_vehicle_ends_moving_with_the_current(name: str) -> None:
    """Steady state of any dissipative plant in a steady current: ground velocity = current."""
    fleet = FleetModel((get_vehicle(name), get_vehicle(name)))
    vc = np.array([[0.2, -0.1], [0.0, 0.35]])
    eta0 = np.array([[0.0, 0.0, 0.4], [5.0, 1.0, -1.0]])
    nu0 = np.array([[0.5, 0.0, 0.05], [0.0, 0.0, 0.0]])
    nu_r0 = nu0 - body_current(eta0[:, 2], vc)
    traj = _rk4(fleet, eta0, nu_r0, vc, 0.1, 6000)
    eta, nu_r = traj[-1]
    np.testing.assert_allclose(nu_r, 0.0, atol=1e-4)
    eta_prev = traj[-2][0]
    np.testing.assert_allclose((eta - eta_prev)[:, :2] / 0.1, vc, atol=1e-4)
    nu = ground_velocity(eta[:, 2], nu_r, vc)
    np.testing.assert_allclose(np.hypot(nu[:, 0], nu[:, 1]), np.hypot(vc[:, 0], vc[:, 1]), atol=1e-4)


def test_body_current_rotates_with_heading() -> None:
    nu_c = body_current(np.array([np.pi / 2]), np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(nu_c, [[0.0, -1.0, 0.0]], atol=1e-15)


def test_fields() -> None:
    vx, vy = ConstantCurrent(0.5, np.pi / 2).velocity(np.zeros(4), 0.0, 0.0)
    np.testing.assert_allclose(vx, 0.0, atol=1e-15)
    np.testing.assert_allclose(vy, 0.5)
    sx, _ = ShearCurrent(surface_speed=0.4, shear=-0.01).velocity(0.0, 0.0, 0.0, np.array([0.0, 10.0, 100.0]))
    np.testing.assert_allclose(sx, [0.4, 0.3, 0.0])
    ex, ey = ExpressionCurrent("0.1*t", "x - y + z").velocity(np.array([1.0, 2.0]), 3.0, 1.0, 0.5)
    np.testing.assert_allclose(ex, [0.1, 0.2])
    np.testing.assert_allclose(ey, [2.5, 2.5])


def test_bad_input_names_the_key() -> None:
    with pytest.raises(ScenarioError, match=r"current\.speed"):
        ConstantCurrent(-1.0)
    with pytest.raises(ScenarioError, match=r"current\.vx"):
        ExpressionCurrent("__import__('os')", "0")
    with pytest.raises(ScenarioError, match=r"current\.mean_speed"):
        GaussMarkovParams(mean_speed=1.0, speed_max=0.5)


def test_gauss_markov_is_seeded_saturated_and_has_its_stationary_statistics() -> None:
    p = GaussMarkovParams(mean_speed=0.3, speed_sigma=0.05, speed_mu=0.05, speed_min=0.0, speed_max=1.0, direction_mu=0.05)
    a = sample_gauss_markov(p, seed=7, dt=1.0, n_steps=20000)
    b = sample_gauss_markov(p, seed=7, dt=1.0, n_steps=20000)
    c = sample_gauss_markov(p, seed=8, dt=1.0, n_steps=20000)
    np.testing.assert_array_equal(a.speed, b.speed)
    assert not np.array_equal(a.speed, c.speed)
    # stationary mean and std (correlation time 20 s -> ~1000 independent samples: 5 sigma bounds)
    assert abs(a.speed.mean() - 0.3) < 5 * 0.05 / np.sqrt(500)
    assert abs(a.speed.std() - 0.05) < 0.15 * 0.05
    # lag-1 autocorrelation exp(-mu dt)
    d = a.speed - a.speed.mean()
    assert np.dot(d[1:], d[:-1]) / np.dot(d, d) == pytest.approx(np.exp(-0.05), abs=0.01)
    # saturation
    tight = GaussMarkovParams(mean_speed=0.3, speed_sigma=1.0, speed_mu=0.1, speed_min=0.2, speed_max=0.4)
    s = sample_gauss_markov(tight, seed=1, dt=1.0, n_steps=2000).speed
    assert s.min() >= 0.2 and s.max() <= 0.4 and np.any(s == 0.4)
    # the step is pure
    state = np.array([0.3, 0.0])
    gauss_markov_step(p, state, np.ones(2), 1.0)
    np.testing.assert_array_equal(state, [0.3, 0.0])
    # zero-order hold on the grid
    vx, _ = a.velocity(np.array([0.0, 0.99, 1.0, 1e9]), 0.0, 0.0)
    assert vx[0] == vx[1] and vx[2] != vx[1]
    assert vx[3] == pytest.approx(a.speed[-1] * np.cos(a.direction[-1]))


def test_the_sampled_series_is_the_step_function_iterated_to_the_bit() -> None:
    """sample_gauss_markov runs gauss_markov_step's arithmetic on floats: the same values, saturation included."""
    p = GaussMarkovParams(speed_sigma=0.2, speed_mu=0.01, speed_max=0.3, direction_mu=0.0, direction_sigma=0.1)
    from shoal.environment.currents import gauss_markov_init, gauss_markov_noise

    s = sample_gauss_markov(p, seed=5, dt=0.5, n_steps=3000)
    noise = gauss_markov_noise(5, 3000)
    state = gauss_markov_init(p)
    ref = [state]
    for k in range(3000):
        state = gauss_markov_step(p, state, noise[k], 0.5)
        ref.append(state)
    ref_arr = np.array(ref)
    np.testing.assert_array_equal(s.speed, ref_arr[:, 0])
    np.testing.assert_array_equal(s.direction, ref_arr[:, 1])
    assert s.speed.max() == 0.3  # the saturation was exercised
