"""Thruster vehicles: configuration matrix, allocation with saturation, actuator blocks, faults, reallocation, file checks."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources
from typing import Any

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from shoal.errors import ModelError, ScenarioError
from shoal.faults.thrusters import Isolation, ThrusterBank, ThrusterFault, allocation_knowledge
from shoal.models.allocation import allocate, configuration_matrix, saturation_fraction
from shoal.vehicles.thrusters import (
    ThrusterVehicle,
    example_thruster_vehicle,
    thruster_vehicle_from_mapping,
    thruster_vehicles_from_file,
)


@pytest.fixture(scope="module")
def vehicle() -> ThrusterVehicle:
    return example_thruster_vehicle()


def _entry() -> dict[str, Any]:
    text = resources.files("shoal.vehicles").joinpath("thrusters_example.toml").read_text(encoding="utf-8")
    return copy.deepcopy(dict(tomllib.loads(text)["vehicle"]["vectored8"]))


def _bank(v: ThrusterVehicle, faults: tuple[ThrusterFault, ...] = ()) -> ThrusterBank:
    return ThrusterBank(v.lower, v.upper, v.time_constants, v.rate_limits, faults)


# ---------------------------------------------------------------- configuration matrix
def test_configuration_matrix_columns_are_force_and_moment() -> None:
    r = np.array([[1.0, 2.0, 3.0], [-0.5, 0.0, 0.2]])
    d = np.array([[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])  # the first is normalised
    b = configuration_matrix(r, d)
    assert b.shape == (6, 2)
    np.testing.assert_allclose(b[:, 0], [0, 1, 0, *np.cross(r[0], [0, 1, 0])])
    np.testing.assert_allclose(b[:, 1], [1, 0, 0, 0.0, 0.2, 0.0])


def test_example_vehicle_is_fully_actuated(vehicle: ThrusterVehicle) -> None:
    assert vehicle.n_thrusters == 8
    assert np.linalg.matrix_rank(vehicle.b) == 6
    assert "not a real craft" in vehicle.description and "not measured" in vehicle.provenance
    eta = np.zeros((1, 6))
    eta_dot, nu_dot = vehicle.derivatives(eta, np.zeros((1, 6)), np.zeros((1, 6)))
    np.testing.assert_array_equal(nu_dot, 0.0)  # neutral and level: at rest it stays
    np.testing.assert_array_equal(eta_dot, 0.0)


# ---------------------------------------------------------------- allocation
def test_unconstrained_allocation_is_the_pseudo_inverse(vehicle: ThrusterVehicle) -> None:
    tau = np.array([20.0, -10.0, 15.0, 0.5, -0.8, 1.2])
    a = allocate(vehicle.b, tau, vehicle.lower, vehicle.upper)
    assert a.method == "pseudo-inverse"
    np.testing.assert_allclose(a.u, np.linalg.pinv(vehicle.b) @ tau, atol=1e-12)
    np.testing.assert_allclose(a.residual, 0.0, atol=1e-10)
    assert not a.saturated.any()


def test_saturated_allocation_is_optimal(vehicle: ThrusterVehicle) -> None:
    rng = np.random.default_rng(4)
    b, lo, hi = vehicle.b, vehicle.lower, vehicle.upper
    for _ in range(20):
        tau = rng.normal(0.0, 1.0, 6) * np.array([200.0, 200.0, 200.0, 20.0, 20.0, 40.0])
        a = allocate(b, tau, lo, hi)
        assert np.all(a.u >= lo) and np.all(a.u <= hi)
        ref = lsq_linear(b, tau, bounds=(lo, hi), method="trf", tol=1e-14, lsmr_tol="auto", max_iter=5000)
        ref_norm = float(np.linalg.norm(b @ np.clip(ref.x, lo, hi) - tau))
        assert a.residual_norm <= ref_norm + 1e-6 * max(1.0, ref_norm)
        np.testing.assert_allclose(a.residual, tau - b @ a.u, atol=1e-12)
        # optimality (KKT): the gradient B^T r points out of the box at every active bound, vanishes inside
        g = b.T @ a.residual
        inside = (a.u > lo + 1e-7) & (a.u < hi - 1e-7)
        assert np.all(np.abs(g[inside]) < 1e-6 * max(1.0, a.residual_norm))
        assert np.all(g[a.u >= hi - 1e-7] >= -1e-6) and np.all(g[a.u <= lo + 1e-7] <= 1e-6)
    big = allocate(b, np.array([300.0, 0, 0, 0, 0, 0]), lo, hi)
    assert big.method == "bvls" and big.saturated[:4].all() and big.residual_norm > 100.0


def test_feasible_demand_near_the_limits_has_zero_residual(vehicle: ThrusterVehicle) -> None:
    b, lo, hi = vehicle.b, vehicle.lower, vehicle.upper
    u_true = np.array([49.0, -39.0, 45.0, 10.0, -35.0, 48.0, 0.0, 30.0])
    tau = b @ u_true
    a = allocate(b, tau, lo, hi)
    np.testing.assert_allclose(a.residual, 0.0, atol=1e-7)
    assert np.all(a.u >= lo) and np.all(a.u <= hi)


def test_dof_weights_favour_a_component(vehicle: ThrusterVehicle) -> None:
    b, lo, hi = vehicle.b, vehicle.lower, vehicle.upper
    tau = np.array([300.0, 0, 0, 0, 0, 30.0])
    plain = allocate(b, tau, lo, hi)
    yaw_first = allocate(b, tau, lo, hi, dof_weights=np.array([1.0, 1, 1, 1, 1, 1e4]))
    assert abs(yaw_first.residual[5]) < abs(plain.residual[5])


# ---------------------------------------------------------------- actuator blocks
def test_magnitude_rate_and_first_order_response(vehicle: ThrusterVehicle) -> None:
    bank = _bank(vehicle)
    st = bank.initial_state()
    dt = 0.01
    st, out = bank.step(st, 0.0, dt, np.full(8, 100.0))  # over the limit, rate limited: 400 N/s * 0.01 s
    np.testing.assert_allclose(st.command, 4.0)
    np.testing.assert_allclose(out, 4.0 * (1.0 - np.exp(-0.1)))
    for k in range(1, 400):
        st, out = bank.step(st, k * dt, dt, np.full(8, 100.0))
    np.testing.assert_allclose(st.command, 50.0)  # magnitude saturation
    np.testing.assert_allclose(out, 50.0, atol=1e-6)  # first order settled at the limit


def test_faults_of_table_2_2(vehicle: ThrusterVehicle) -> None:
    faults = (
        ThrusterFault(0, "loe", 1.0, severity=0.4),
        ThrusterFault(1, "float", 1.0),
        ThrusterFault(2, "lock", 1.0),
        ThrusterFault(3, "hard_over", 1.0, hard_over="min"),
    )
    bank = _bank(vehicle, faults)
    st = bank.initial_state(np.full(8, 10.0))
    dt = 0.01
    for k in range(300):
        st, out = bank.step(st, k * dt, dt, np.full(8, 10.0 + 10.0 * (k * dt >= 1.0)))
    assert out[0] == pytest.approx(0.6 * 20.0, abs=1e-6)
    assert out[1] == 0.0
    assert out[2] == pytest.approx(10.0, abs=1e-9)  # locked at its value at the onset
    assert out[3] == vehicle.lower[3]
    np.testing.assert_allclose(out[4:], 20.0, atol=1e-6)
    with pytest.raises(ScenarioError, match="severity"):
        ThrusterFault(0, "loe", 1.0, severity=1.0)
    with pytest.raises(ScenarioError, match=r"thrusters are 0\.\.7"):
        _bank(vehicle, (ThrusterFault(8, "float", 0.0),))


def test_reallocation_after_a_dead_thruster(vehicle: ThrusterVehicle) -> None:
    b, lo, hi = vehicle.b, vehicle.lower, vehicle.upper
    tau = np.array([25.0, 10.0, -12.0, 0.3, 0.5, -1.0])
    dead = 1
    k_true = np.ones(8)
    k_true[dead] = 0.0
    naive = allocate(b, tau, lo, hi)
    assert np.linalg.norm(tau - b @ (k_true * naive.u)) > 1.0  # the dead thruster's share is lost
    k, fixed = allocation_knowledge(8, [Isolation(dead, effectiveness=0.0)])
    re = allocate(b, tau, lo, hi, effectiveness=k, fixed=fixed)
    np.testing.assert_allclose(b @ (k_true * re.u), tau, atol=1e-9)
    np.testing.assert_allclose(re.residual, 0.0, atol=1e-9)


def test_reallocation_derates_and_takes_stuck_thrust_into_account(vehicle: ThrusterVehicle) -> None:
    b, lo, hi = vehicle.b, vehicle.lower, vehicle.upper
    tau = np.array([15.0, -5.0, 8.0, 0.2, -0.1, 0.6])
    k_true = np.ones(8)
    k_true[0] = 0.5
    k, fixed = allocation_knowledge(8, [Isolation(0, effectiveness=0.5)])
    re = allocate(b, tau, lo, hi, effectiveness=k, fixed=fixed)
    np.testing.assert_allclose(b @ (k_true * re.u), tau, atol=1e-9)
    k, fixed = allocation_knowledge(8, [Isolation(5, stuck_at=40.0)])  # hard-over-ish: stuck at 40 N
    re = allocate(b, tau, lo, hi, effectiveness=k, fixed=fixed)
    assert re.u[5] == 40.0
    np.testing.assert_allclose(b @ re.u, tau, atol=1e-9)


def test_saturation_fraction() -> None:
    c = np.array([[1.0, 0.0], [1.0, 0.5], [0.2, -1.0], [0.0, 0.3]])
    np.testing.assert_allclose(saturation_fraction(c, np.array([-1.0, -1.0]), np.array([1.0, 1.0])), [0.5, 0.25])


# ---------------------------------------------------------------- vehicle-file checks
def test_rank_deficient_configuration_is_refused() -> None:
    e = _entry()
    for t in e["thruster"][4:]:
        t["direction"] = [1.0, 0.0, 0.0]  # no vertical thruster left: no heave
    with pytest.raises(ModelError, match=r"'vectored8': thruster poses give a configuration matrix of rank") as exc:
        thruster_vehicle_from_mapping("vectored8", e)
    assert "\n" not in str(exc.value) and "heave" in str(exc.value)
    e["controlled_dof"] = ["surge", "sway", "yaw"]  # a planar controller needs only these
    assert thruster_vehicle_from_mapping("vectored8", e).controlled_dof == (0, 1, 5)


def test_one_way_thrusters_that_cannot_reverse_a_direction_are_refused(vehicle: ThrusterVehicle) -> None:
    from shoal.vehicles.thrusters import pure_capacity

    cap = pure_capacity(vehicle.b, vehicle.lower, vehicle.upper, vehicle.controlled_dof)
    np.testing.assert_allclose(cap[:, 2], [200.0, 160.0], rtol=1e-9)  # heave: 4 x 50 N down, 4 x 40 N up
    assert cap.min() > 10.0
    e = _entry()
    for t in e["thruster"][4:]:
        t["min_thrust"] = 0.0  # one-way vertical thrusters: rank 6 but no upward force
    with pytest.raises(ModelError, match=r"thruster limits and directions cannot produce [+-](surge|heave) alone") as exc:
        thruster_vehicle_from_mapping("vectored8", e)
    assert "\n" not in str(exc.value)
    for j in (4, 7):  # two diagonal ones turned up: the four positively span heave, roll and pitch again
        e["thruster"][j]["direction"] = [0.0, 0.0, -1.0]
    thruster_vehicle_from_mapping("vectored8", e)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("max_thrust", -5.0, r"thruster\[2\]\.max_thrust must be positive"),
        ("min_thrust", 5.0, r"thruster\[2\]\.min_thrust must be zero or negative"),
        ("time_constant", -0.1, r"thruster\[2\]\.time_constant must be zero or positive"),
        ("rate_limit", 0.0, r"thruster\[2\]\.rate_limit must be positive"),
        ("direction", [0.0, 0.0, 0.0], r"thruster\[2\]\.direction must be a nonzero vector"),
    ],
)
def test_bad_thruster_keys_are_refused(key: str, value: Any, match: str) -> None:
    e = _entry()
    e["thruster"][2][key] = value
    with pytest.raises(ModelError, match=match):
        thruster_vehicle_from_mapping("vectored8", e)


def test_bad_hull_keys_are_refused(tmp_path: Any) -> None:
    e = _entry()
    e["added_mass"] = [6.0, -40.0, 14.0, 0.1, 0.15, 0.15]
    with pytest.raises(ModelError, match="added_mass makes M_RB"):
        thruster_vehicle_from_mapping("vectored8", e)
    e = _entry()
    e["cg"] = [0.0, 0.0, -0.02]
    with pytest.raises(ModelError, match="cg is not below"):
        thruster_vehicle_from_mapping("vectored8", e)
    e["unstable_at_rest"] = True
    thruster_vehicle_from_mapping("vectored8", e)
    e = _entry()
    e["controlled_dof"] = ["surge", "swim"]
    with pytest.raises(ModelError, match="controlled_dof must be"):
        thruster_vehicle_from_mapping("vectored8", e)
    path = tmp_path / "bad.toml"
    path.write_text('[vehicle.x]\nkind = "thrusters"\n', encoding="utf-8")
    with pytest.raises(ModelError, match="'x': mass is missing"):
        thruster_vehicles_from_file(path)


# ---------------------------------------------------------------- shoal vehicles --file
def test_cli_lists_a_thruster_file_and_refuses_a_bad_one_in_one_line(tmp_path: Any) -> None:
    import tomli_w
    from typer.testing import CliRunner

    from shoal.cli.main import app

    runner = CliRunner()
    good = tmp_path / "good.toml"
    good.write_text(tomli_w.dumps({"vehicle": {"vectored8": _entry()}}), encoding="utf-8")
    res = runner.invoke(app, ["vehicles", "--file", str(good), "--plain"])
    assert res.exit_code == 0 and "vectored8" in res.output and "8 thrusters" in res.output
    for key, change in (("rank", ("direction", [1.0, 0.0, 0.0])), ("max_thrust", ("max_thrust", -1.0))):
        e = _entry()
        for t in e["thruster"][4:]:
            t[change[0]] = change[1]
        bad = tmp_path / f"bad_{key}.toml"
        bad.write_text(tomli_w.dumps({"vehicle": {"bad": e}}), encoding="utf-8")
        res = runner.invoke(app, ["vehicles", "--file", str(bad)])
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1 and key in lines[0] and "Traceback" not in res.output, res.output


# ---------------------------------------------------------------- block declarations
def test_allocation_and_bank_declare_themselves(vehicle: ThrusterVehicle) -> None:
    from shoal.blocks.contract import kernel_record_of
    from shoal.blocks.ports import Signals
    from shoal.models.allocation import ThrusterAllocation

    sig = Signals.generic(6)
    alloc = ThrusterAllocation(vehicle.b, vehicle.lower, vehicle.upper)
    info = alloc.block_info(sig)
    assert info.output("u_cmd").shape == (8,) and info.output("residual").shape == (6,)
    rec = kernel_record_of(alloc)
    assert rec is not None and rec.feature == "allocation.bvls"
    tau = np.array([20.0, -10.0, 15.0, 0.5, -0.8, 1.2])
    np.testing.assert_array_equal(alloc(tau).u, allocate(vehicle.b, tau, vehicle.lower, vehicle.upper).u)
    bank = _bank(vehicle, (ThrusterFault(3, "lock", 2.0),))
    binfo = bank.block_info(sig)
    assert {"actuators.thrusters", "fault.lock", "events", "rate_limit"} <= binfo.features
    assert binfo.input("u_cmd").shape == (8,)
    brec = kernel_record_of(bank)
    assert brec is not None and brec.values["faults"] == ((3, "lock", 2.0, 0.0, "max"),)


def test_a_kept_pseudo_inverse_allocates_the_same_thrusts_to_the_bit() -> None:
    from shoal.models.allocation import allocate, free_pseudo_inverse
    from shoal.vehicles.thrusters import get_thruster_vehicle

    v = get_thruster_vehicle("bluerov2_heavy")
    rng = np.random.default_rng(0)
    for keff, fixed in ((np.ones(8), {}), (np.array([0.0, 1, 1, 1, 0.5, 1, 1, 1]), {3: 12.0})):
        pinv = free_pseudo_inverse(v.b, keff, fixed)
        for _ in range(20):  # feasible and saturating demands (pseudo-inverse, then BVLS)
            tau = rng.normal(0.0, 60.0, 6)
            a = allocate(v.b, tau, v.lower, v.upper, effectiveness=keff, fixed=fixed)
            b = allocate(v.b, tau, v.lower, v.upper, effectiveness=keff, fixed=fixed, pinv=pinv)
            assert np.array_equal(a.u, b.u) and a.method == b.method
