"""Physical invariants of the vehicle model, graphs and the formation equilibrium (thesis 2.2-2.4, 3.2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shoal.control.base import SCHEME_IDS
from shoal.control.consensus import ConsensusGains, desired_consensus, desired_consensus_rate
from shoal.errors import ModelError
from shoal.formation.offsets import thesis_formation
from shoal.graphs.graph import CommGraph, from_edges
from shoal.graphs.thesis import thesis_graph, thesis_graph_names
from shoal.math.rotation import body_to_earth, earth_to_body, rotation, rotation_dot, wrap_angle
from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import load_raw
from shoal.sim.integrators import rk4
from shoal.sim.plant import FleetPlant
from shoal.sim.simulate import simulate
from shoal.vehicles.catalog import get_vehicle, list_vehicles
from shoal.vehicles.model import FleetModel, VehicleModel, from_hydrodynamic_derivatives
from shoal.vehicles.uncertainty import NoUncertainty

VEHICLES = sorted(list_vehicles())
finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


def test_catalog_is_not_empty() -> None:
    assert {"thesis-model-1", "thesis-model-2", "cybership2"} <= set(VEHICLES)


# ----------------------------------------------------------------------------- rotation


@given(st.floats(-100, 100, allow_nan=False))
def test_rotation_orthogonal_det_one(psi: float) -> None:
    R = rotation(psi)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-13)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
    # the yaw row/column is untouched
    np.testing.assert_array_equal(R[2], [0.0, 0.0, 1.0])


def test_rotation_broadcasts_and_matches_body_to_earth() -> None:
    rng = np.random.default_rng(0)
    psi = rng.uniform(-4, 4, size=(5, 2))
    vec = rng.normal(size=(5, 2, 3))
    R = rotation(psi)
    assert R.shape == (5, 2, 3, 3)
    np.testing.assert_allclose(body_to_earth(psi, vec), np.einsum("...ij,...j->...i", R, vec), atol=1e-13)
    np.testing.assert_allclose(earth_to_body(psi, body_to_earth(psi, vec)), vec, atol=1e-13)


def test_rotation_quarter_turn() -> None:
    np.testing.assert_allclose(rotation(np.pi / 2) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


@given(st.floats(-10, 10, allow_nan=False), st.floats(-3, 3, allow_nan=False))
def test_rotation_dot_is_time_derivative(psi: float, r: float) -> None:
    h = 1e-6
    fd = (rotation(psi + r * h) - rotation(psi - r * h)) / (2 * h)
    np.testing.assert_allclose(rotation_dot(psi, r), fd, atol=1e-8)


@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = float(wrap_angle(a))
    assert -np.pi <= w < np.pi
    assert np.cos(w) == pytest.approx(np.cos(a), abs=1e-9)
    assert np.sin(w) == pytest.approx(np.sin(a), abs=1e-9)


# ----------------------------------------------------------------------------- vehicle model


@pytest.mark.parametrize("name", VEHICLES)
@settings(max_examples=50, deadline=None)
@given(nu=hnp.arrays(np.float64, (3,), elements=finite))
def test_coriolis_does_no_work(name: str, nu: np.ndarray) -> None:
    v = get_vehicle(name)
    C = v.coriolis(nu)
    scale = 1.0 + float(np.max(np.abs(v.mass_matrix))) * float(nu @ nu)
    assert abs(float(nu @ C @ nu)) <= 1e-12 * scale
    # and the fleet's vectorised C(nu) nu agrees with the matrix form
    fleet = FleetModel((v,))
    np.testing.assert_allclose(fleet.coriolis_times_nu(nu[None])[0], C @ nu, rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.parametrize("name", VEHICLES)
def test_mass_matrix_spd_and_earth_fixed_mass_spd(name: str) -> None:
    v = get_vehicle(name)
    M = v.mass_matrix
    np.testing.assert_array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    rng = np.random.default_rng(1)
    eta = rng.normal(size=(40, 3)) * [10, 10, 3]
    eta_dot = rng.normal(size=(40, 3))
    M_eta, _, _ = v.earth_fixed(eta, eta_dot)
    assert M_eta.shape == (40, 3, 3)
    np.testing.assert_allclose(M_eta, np.swapaxes(M_eta, 1, 2), atol=1e-12)
    eig = np.linalg.eigvalsh(M_eta)
    assert np.all(eig > 0)
    # a similarity transform by an orthogonal matrix keeps the spectrum
    np.testing.assert_allclose(np.sort(eig, axis=1), np.tile(np.sort(np.linalg.eigvalsh(M)), (40, 1)), rtol=1e-10)


@pytest.mark.parametrize("name", VEHICLES)
def test_earth_fixed_form_matches_body_dynamics(name: str) -> None:
    """eta_ddot = R_dot nu + R nu_dot == M_eta^-1 (R tau - C_eta eta_dot - D_eta eta_dot) (eq. 2.2.14)."""
    v = get_vehicle(name)
    rng = np.random.default_rng(2)
    for _ in range(30):
        eta = rng.normal(size=3) * [5, 5, 3]
        nu = rng.normal(size=3)
        tau = rng.normal(size=3) * 20
        nu_dot = np.linalg.solve(v.mass_matrix, tau - v.coriolis(nu) @ nu - v.damping_matrix(nu) @ nu)
        np.testing.assert_allclose(nu_dot, v.body_acceleration(nu, tau), rtol=1e-12, atol=1e-12)
        R = rotation(eta[2])
        eta_dot = R @ nu
        eta_ddot = rotation_dot(eta[2], nu[2]) @ nu + R @ nu_dot
        M_eta, C_eta, D_eta = v.earth_fixed(eta, eta_dot)
        rhs = R @ tau - C_eta @ eta_dot - D_eta @ eta_dot
        np.testing.assert_allclose(np.linalg.solve(M_eta, rhs), eta_ddot, rtol=1e-9, atol=1e-10)


def test_hydrodynamic_derivatives_reproduce_thesis_model_2_inertia() -> None:
    v = from_hydrodynamic_derivatives(
        "cs2",
        m=23.8,
        Iz=1.76,
        xg=0.0425,
        Xudot=-2.0,
        Yvdot=-10.0,
        Yrdot=0.0,
        Nvdot=0.0,
        Nrdot=-1.0,
        Xu=-0.72,
        Yv=-0.8896,
        Yr=-7.25,
        Nv=0.0313,
        Nr=-1.9,
    )
    np.testing.assert_allclose(v.mass_matrix, get_vehicle("thesis-model-2").mass_matrix, rtol=1e-12, atol=1e-12)
    # the damping is D = -[[Xu,0,0],[0,Yv,Yr],[0,Nv,Nr]]
    np.testing.assert_allclose(v.damping, [[0.72, 0, 0], [0, 0.8896, 7.25], [0, -0.0313, 1.9]])
    assert "symmetrised" not in v.provenance


def test_hydrodynamic_derivatives_symmetrise_cross_added_mass() -> None:
    v = from_hydrodynamic_derivatives(
        "x",
        m=10.0,
        Iz=2.0,
        xg=0.0,
        Xudot=0.0,
        Yvdot=0.0,
        Yrdot=-1.0,
        Nvdot=-3.0,
        Nrdot=0.0,
        Xu=-1.0,
        Yv=-1.0,
        Yr=0.0,
        Nv=0.0,
        Nr=-1.0,
    )
    assert v.mass_matrix[1, 2] == v.mass_matrix[2, 1] == pytest.approx(2.0)
    assert "symmetrised" in v.provenance


@pytest.mark.parametrize(
    ("M", "D", "fragment"),
    [
        (np.eye(2), np.eye(3), "3x3"),
        (np.eye(3), np.eye(2), "3x3"),
        ([[1, 0.1, 0], [0.1, 1, 0], [0, 0, 1]], np.eye(3), "decoupled"),
        ([[1, 0, 0], [0, 1, 0.2], [0, 0.1, 1]], np.eye(3), "symmetric"),
        ([[1, 0, 0], [0, 1, 2], [0, 2, 1]], np.eye(3), "positive definite"),
        (np.eye(3), -np.eye(3), "damping"),
        ([[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]], np.eye(3), "finite"),
    ],
)
def test_vehicle_model_rejects_unphysical_parameters(M: object, D: object, fragment: str) -> None:
    with pytest.raises(ModelError, match=fragment):
        VehicleModel("bad", np.array(M, dtype=float), np.array(D, dtype=float))


def test_dissipativity_flags() -> None:
    assert get_vehicle("thesis-model-2").is_dissipative
    assert not get_vehicle("thesis-model-1").is_dissipative


def test_unforced_dissipative_vehicle_loses_energy_monotonically() -> None:
    v = get_vehicle("thesis-model-2")
    plant = FleetPlant(FleetModel((v, v)), NoUncertainty())
    eta = np.array([[0.0, 0.0, 0.3], [1.0, -2.0, -1.0]])
    nu = np.array([[1.0, -0.5, 0.8], [-0.3, 0.7, -1.2]])
    tau = np.zeros((2, 3))
    h = 0.01
    energies = [plant.kinetic_energy(nu)]
    for _ in range(500):
        # energy rate = nu^T M nu_dot = -nu^T D nu  (C does no work)
        _, nu_dot = plant.derivatives(eta, nu, tau)
        rate = np.einsum("ni,ni->n", nu, plant.fleet.mass_times(nu_dot))
        np.testing.assert_allclose(rate, -np.einsum("ni,ij,nj->n", nu, v.damping, nu), rtol=1e-10, atol=1e-14)

        def f(e: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return plant.derivatives(e, n, tau)

        k1 = f(eta, nu)
        k2 = f(eta + h / 2 * k1[0], nu + h / 2 * k1[1])
        k3 = f(eta + h / 2 * k2[0], nu + h / 2 * k2[1])
        k4 = f(eta + h * k3[0], nu + h * k3[1])
        eta = eta + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        nu = nu + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        energies.append(plant.kinetic_energy(nu))
    E = np.array(energies)
    assert np.all(np.diff(E, axis=0) < 0)
    assert np.all(E[-1] < 0.5 * E[0])


def test_kinetic_energy_value() -> None:
    v = get_vehicle("thesis-model-1")
    plant = FleetPlant(FleetModel((v,)), NoUncertainty())
    nu = np.array([[1.0, 2.0, 3.0]])
    assert plant.kinetic_energy(nu)[0] == pytest.approx(0.5 * nu[0] @ v.mass_matrix @ nu[0])


def test_fleet_model_matches_per_vehicle_model() -> None:
    vs = tuple(get_vehicle(n) for n in VEHICLES)
    fleet = FleetModel(vs)
    rng = np.random.default_rng(3)
    nu = rng.normal(size=(len(vs), 3))
    w = rng.normal(size=(len(vs), 3))
    for k, v in enumerate(vs):
        np.testing.assert_allclose(fleet.damping_times(nu, w)[k], v.damping_matrix(nu[k]) @ w[k], rtol=1e-12)
        np.testing.assert_allclose(fleet.coriolis_times(nu, w)[k], v.coriolis(nu[k]) @ w[k], rtol=1e-12)
        np.testing.assert_allclose(fleet.mass_inv_times(fleet.mass_times(w))[k], w[k], rtol=1e-10)


# ----------------------------------------------------------------------------- graphs


@st.composite
def connected_undirected(draw: st.DrawFn) -> CommGraph:
    n = draw(st.integers(1, 8))
    parents = [draw(st.integers(1, k - 1)) for k in range(2, n + 1)]  # spanning tree
    edges = {(p, k) for p, k in zip(parents, range(2, n + 1), strict=True)}
    extra = draw(st.lists(st.tuples(st.integers(1, n), st.integers(1, n)), max_size=10))
    edges |= {(a, b) for a, b in extra if a != b and (b, a) not in edges}
    weights = draw(st.lists(st.floats(0.1, 10), min_size=len(edges), max_size=len(edges)))
    pinned = draw(st.sets(st.integers(1, n), min_size=1))
    w0 = draw(st.floats(0.1, 10))
    e3 = [(a, b, w) for (a, b), w in zip(sorted(edges), weights, strict=True)]
    return from_edges(n, e3, pinned, pinning_weight=w0)


@settings(max_examples=60, deadline=None)
@given(connected_undirected())
def test_laplacian_rows_sum_to_zero_and_H_spd(g: CommGraph) -> None:
    np.testing.assert_allclose(g.laplacian.sum(axis=1), 0.0, atol=1e-12)
    assert g.is_undirected
    np.testing.assert_allclose(g.H, g.H.T)
    assert np.all(np.linalg.eigvalsh(g.H) > 1e-9)
    # H = L + diag(a0), L = D - A
    np.testing.assert_allclose(g.H - g.laplacian, np.diag(g.pinning))
    np.testing.assert_allclose(np.diag(g.laplacian), g.adjacency.sum(axis=1))


@pytest.mark.parametrize("name", thesis_graph_names())
def test_thesis_graph_laplacian_rows_sum_to_zero(name: str) -> None:
    g = thesis_graph(name)
    np.testing.assert_allclose(g.laplacian.sum(axis=1), 0.0, atol=1e-12)
    if g.is_undirected:
        assert np.all(np.linalg.eigvalsh(g.H) > 0)
    else:  # directed with a spanning tree from the leader: H is nonsingular with eigenvalues in the right half plane
        assert np.all(np.linalg.eigvals(g.H).real > 0)


# ----------------------------------------------------------------------------- formation equilibrium


@pytest.mark.parametrize("graph", ["fig3.2", "3.2-case2", "G6"])
def test_disagreement_is_zero_at_formation(graph: str) -> None:
    g = thesis_graph(graph)
    sigma = thesis_formation(6).offsets
    leader = np.array([3.0, -2.0, 0.4])
    z = leader[None] + sigma
    np.testing.assert_allclose(g.disagreement(z - sigma, leader), 0.0, atol=1e-12)
    # off the formation it is not zero
    moved = z.copy()
    moved[2, 0] += 1.0
    assert np.max(np.abs(g.disagreement(moved - sigma, leader))) > 0.5


@pytest.mark.parametrize("norm", ["vector", "component"])
def test_consensus_desired_velocity_zero_at_formation_with_resting_leader(norm: str) -> None:
    g = thesis_graph("fig3.2")
    gains = ConsensusGains(2.0, 4.0, 0.5, norm)  # type: ignore[arg-type]
    sigma = thesis_formation(6).offsets
    leader = np.array([1.0, 2.0, 0.0])
    zd, e = desired_consensus(g, gains, leader[None] + sigma, sigma, leader)
    np.testing.assert_array_equal(zd, 0.0)
    np.testing.assert_array_equal(e, 0.0)
    zdd = desired_consensus_rate(g, gains, e, zd, np.zeros(3))
    assert np.all(np.isfinite(zdd))
    np.testing.assert_array_equal(zdd, 0.0)
    # a displaced generator moves back toward the formation
    z = leader[None] + sigma
    z[0, 0] += 1.0
    zd, _ = desired_consensus(g, gains, z, sigma, leader)
    assert zd[0, 0] < 0


EQUILIBRIUM_BASE = {
    "scenario": {"name": "test/equilibrium"},
    "simulation": {"t_final": 3.0, "dt": 0.05, "record_every": 10},
    "metrics": {"steady_window": 1.0},
    "fleet": {"vehicles": ["thesis-model-1"] * 3 + ["thesis-model-2"] * 3},
    "uncertainty": {"model": "none"},
    "reference": {"x": "0", "y": "0", "psi": "0"},
    "controller": {"initial_desired": "formation"},
}


@pytest.mark.parametrize("scheme", SCHEME_IDS)
def test_formation_is_equilibrium_of_every_scheme(scheme: str) -> None:
    offsets = thesis_formation(6).offsets
    raw = {k: dict(v) for k, v in EQUILIBRIUM_BASE.items()}
    raw["fleet"]["initial_eta"] = offsets.tolist()
    raw["schemes"] = [{"id": scheme}]
    loaded = load_raw(raw, "test/equilibrium")
    (run,) = build_runs(loaded.cases[0].spec, "test/equilibrium")
    r = simulate(run.problem, integrator=rk4(0.05), record_every=10)
    assert r.status == "ok"
    assert np.max(np.abs(r.eta - offsets[None])) < 1e-9
    assert np.max(np.abs(r.nu)) < 1e-9
    assert np.max(np.abs(r.tau)) < 1e-8


@pytest.mark.parametrize("scheme", ["semi_desired", "decentralized", "semi_states", "md_semi"])
def test_displaced_start_is_not_equilibrium(scheme: str) -> None:
    """Guards the equilibrium test against a controller that never moves."""
    offsets = thesis_formation(6).offsets
    raw = {k: dict(v) for k, v in EQUILIBRIUM_BASE.items()}
    eta0 = offsets.copy()
    eta0[0, 0] += 1.0
    raw["fleet"]["initial_eta"] = eta0.tolist()
    raw["schemes"] = [{"id": scheme}]
    loaded = load_raw(raw, "test/equilibrium")
    (run,) = build_runs(loaded.cases[0].spec, "test/equilibrium")
    r = simulate(run.problem, integrator=rk4(0.05), record_every=10)
    assert r.status == "ok"
    assert np.max(np.abs(r.eta[-1] - eta0)) > 1e-3
