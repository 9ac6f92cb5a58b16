"""Controllers: exact desired-trajectory derivatives, the DSC law, consensus second derivative."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from shoal.control.consensus import ConsensusGains, desired_consensus, desired_consensus_rate, smoothed_sign, smoothed_sign_rate
from shoal.control.dsc import DSCGains, dsc_law
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC
from shoal.formation.offsets import Formation, thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs.graph import ring
from shoal.math.rotation import body_to_earth, rotation, rotation_dot
from shoal.sim.integrators import rk4
from shoal.sim.plant import FleetPlant
from shoal.sim.simulate import FleetProblem, simulate
from shoal.vehicles.catalog import get_vehicle
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import NoUncertainty, ThesisUncertainty

ROTATING = Reference.from_text("3*sin(t) + t", "2*t - cos(t/2)", "0.5*t + 0.1*sin(2*t)")


def _decentralized(n: int = 6) -> DecentralizedDSC:
    fleet = FleetModel(tuple(get_vehicle("thesis-model-2") for _ in range(n)))
    beta, alpha = thesis_formation(n).polar(0.0)
    return DecentralizedDSC(fleet, DSCGains.uniform(1.8, 2.9, 10.0, n), NoUncertainty(), beta, alpha)


def test_decentralized_desired_has_exact_derivatives_for_rotating_leader() -> None:
    ctrl = _decentralized()
    h = 1e-5

    def at(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = ROTATING.sample([t])
        return ctrl.desired(s.p[0], s.v[0], s.a[0])

    for t in (0.0, 0.7, 2.3, 5.1):
        z, zd, zdd = at(t)
        zp, zdp, _ = at(t + h)
        zm, zdm, _ = at(t - h)
        np.testing.assert_allclose(zd, (zp - zm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(zdd, (zdp - zdm) / (2 * h), atol=1e-6)
        # the leader turns, so the rotational terms are exercised
        assert abs(ROTATING.sample([t]).v[0, 2]) > 0.1
        # every target sits at distance beta from the leader
        lp = ROTATING.sample([t]).p[0]
        np.testing.assert_allclose(np.hypot(z[:, 0] - lp[0], z[:, 1] - lp[1]), ctrl.beta, rtol=1e-12)


def test_decentralized_targets_equal_formation_at_initial_heading() -> None:
    sigma = thesis_formation(6).offsets
    psi0 = 0.4
    beta, alpha = Formation(sigma).polar(psi0)
    ctrl = _decentralized()
    ctrl = DecentralizedDSC(ctrl.fleet, ctrl.gains, ctrl.bound, beta, alpha)
    leader = np.array([2.0, -1.0, psi0])
    z, _, _ = ctrl.desired(leader, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(z[:, :2], leader[:2] + sigma[:, :2], atol=1e-12)
    np.testing.assert_allclose(z[:, 2], psi0)
    # rotating the leader by 90 degrees rotates the formation with it
    z90, _, _ = ctrl.desired(leader + np.array([0.0, 0.0, np.pi / 2]), np.zeros(3), np.zeros(3))
    rel = z90[:, :2] - leader[:2]
    np.testing.assert_allclose(rel, (rotation(np.pi / 2)[:2, :2] @ sigma[:, :2].T).T, atol=1e-12)


@pytest.mark.parametrize("vehicle", ["thesis-model-1", "thesis-model-2", "cybership2"])
def test_dsc_law_commands_acceleration_u_with_exact_model(vehicle: str) -> None:
    """With the nominal model the applied tau yields z2_dot = R_dot nu + R nu_dot = u exactly."""
    rng = np.random.default_rng(7)
    n = 4
    fleet = FleetModel(tuple(get_vehicle(vehicle) for _ in range(n)))
    gains = DSCGains.uniform(1.8, 2.9, 10.0, n)
    plant = FleetPlant(fleet, NoUncertainty())
    eta = rng.normal(size=(n, 3)) * [3, 3, 2]
    nu = rng.normal(size=(n, 3))
    z1d, z1d_dot, z1d_ddot = (rng.normal(size=(n, 3)) for _ in range(3))
    rho = np.abs(rng.normal(size=(n, 3)))
    out = dsc_law(fleet, gains, eta, nu, z1d, z1d_dot, z1d_ddot, rho)
    _, nu_dot = plant.derivatives(eta, nu, out.tau)
    z2_dot = np.einsum("nij,nj->ni", rotation_dot(eta[:, 2], nu[:, 2]), nu) + body_to_earth(eta[:, 2], nu_dot)
    np.testing.assert_allclose(z2_dot, out.u, rtol=1e-9, atol=1e-9)
    # surfaces as defined in eqs. (2.3.15), (2.3.19)
    np.testing.assert_allclose(out.S1, eta - z1d)
    np.testing.assert_allclose(out.S2, body_to_earth(eta[:, 2], nu) - z1d_dot + 1.8 * (eta - z1d))
    # and u makes S2_dot = -lambda2 S2 - S2 rho^2 / (2 eps) along z1d's own motion
    S1_dot = body_to_earth(eta[:, 2], nu) - z1d_dot
    S2_dot = out.u - z1d_ddot + 1.8 * S1_dot
    np.testing.assert_allclose(S2_dot, -2.9 * out.S2 - out.S2 * rho**2 / 20.0, rtol=1e-9, atol=1e-9)


def test_dsc_law_zero_at_perfect_tracking_of_resting_target() -> None:
    fleet = FleetModel((get_vehicle("thesis-model-1"),))
    z = np.array([[1.0, 2.0, 0.3]])
    out = dsc_law(
        fleet, DSCGains.uniform(1.0, 1.0, 1.0, 1), z, np.zeros((1, 3)), z, np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3))
    )
    np.testing.assert_array_equal(out.tau, 0.0)
    np.testing.assert_array_equal(out.S2, 0.0)


@pytest.mark.parametrize("norm", ["vector", "component"])
def test_smoothed_sign_rate_is_derivative(norm: str) -> None:
    rng = np.random.default_rng(4)
    e = rng.normal(size=(5, 3))
    ed = rng.normal(size=(5, 3))
    h = 1e-6
    fd = (smoothed_sign(e + h * ed, 0.5, norm) - smoothed_sign(e - h * ed, 0.5, norm)) / (2 * h)  # type: ignore[arg-type]
    np.testing.assert_allclose(smoothed_sign_rate(e, ed, 0.5, norm), fd, atol=1e-8)  # type: ignore[arg-type]
    assert np.all(np.abs(smoothed_sign(e, 0.5, norm)) < 1)  # type: ignore[arg-type]


def test_consensus_analytic_second_derivative_matches_finite_difference(make_problem: Callable[..., FleetProblem]) -> None:
    problem = make_problem("semi_desired", t_final=2.0, reference=("9*cos(t/9)", "t/3", "0.2*t"))
    ctrl = problem.controller
    assert isinstance(ctrl, ConsensusDSC) and ctrl.second_derivative == "analytic"
    h = 0.002
    r = simulate(problem, integrator=rk4(h))
    s = problem.reference.sample(r.t)
    zdd = np.stack(
        [
            desired_consensus_rate(
                ctrl.graph,
                ctrl.consensus,
                desired_consensus(ctrl.graph, ctrl.consensus, r.z1d[k], ctrl.sigma, s.p[k])[1],
                r.z1d_dot[k],
                s.v[k],
            )
            for k in range(r.t.size)
        ]
    )
    fd = (r.z1d_dot[2:] - r.z1d_dot[:-2]) / (2 * h)
    scale = float(np.max(np.abs(zdd)))
    assert scale > 0.1  # the consensus is actually moving
    np.testing.assert_allclose(zdd[1:-1], fd, atol=1e-4 * scale)


def test_consensus_second_derivative_options(make_problem: Callable[..., FleetProblem]) -> None:
    """'filter' approaches the analytic value after the filter transient; 'zero' differs."""
    analytic = simulate(make_problem("semi_desired", t_final=2.0), integrator=rk4(0.005))
    filt = simulate(make_problem("semi_desired", t_final=2.0, second_derivative="filter"), integrator=rk4(0.005))
    zero = simulate(make_problem("semi_desired", t_final=2.0, second_derivative="zero"), integrator=rk4(0.005))
    # z1d is generated by the consensus alone, independent of the derivative option
    np.testing.assert_allclose(filt.z1d, analytic.z1d, atol=1e-12)
    np.testing.assert_allclose(zero.z1d, analytic.z1d, atol=1e-12)
    # the tracking differs
    d_filt = np.max(np.abs(filt.eta[-1] - analytic.eta[-1]))
    d_zero = np.max(np.abs(zero.eta[-1] - analytic.eta[-1]))
    assert d_zero > d_filt > 0


def test_consensus_generator_reaches_formation_point() -> None:
    """Desired trajectories converge to leader + sigma (Theorem 3.1) for a resting leader."""
    n = 4
    fleet = FleetModel(tuple(get_vehicle("thesis-model-2") for _ in range(n)))
    sigma = thesis_formation(n).offsets
    ctrl = ConsensusDSC(
        fleet, DSCGains.uniform(1.8, 2.9, 10.0, n), ThesisUncertainty(), ring(n), ConsensusGains(2.0, 4.0, 0.5), sigma
    )
    ref = Reference.from_text("1", "2", "0")
    eta0 = np.zeros((n, 3))
    p = FleetProblem(FleetPlant(fleet, ThesisUncertainty()), ctrl, ref, eta0, np.zeros((n, 3)), 10.0, sigma)
    r = simulate(p, integrator=rk4(0.05), record_every=20)
    assert r.status == "ok"
    target = np.array([1.0, 2.0, 0.0]) + sigma
    assert np.max(np.abs(r.z1d[-1] - target)) < 1e-3
    assert np.max(np.abs(r.z1d[0] - target)) > 1.0
