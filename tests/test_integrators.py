"""Integrators: measured convergence order, agreement with scipy, the adaptive path."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shoal.sim.integrators import Adaptive, ExplicitRK, euler, heun, make_integrator, rk4
from shoal.sim.simulate import FleetProblem, simulate

SMOOTH = ("thesis-model-1", "thesis-model-2", "thesis-model-2")  # no |.| damping terms: a smooth right-hand side


def _final_state(problem: FleetProblem, integ: ExplicitRK | Adaptive) -> np.ndarray:
    r = simulate(problem, integrator=integ, record_every=1)
    assert r.status == "ok", r.message
    assert r.t[-1] == pytest.approx(problem.t_final)
    return np.concatenate([r.eta[-1].ravel(), r.nu[-1].ravel(), r.z1d[-1].ravel()])


def _rhs(problem: FleetProblem) -> tuple[Callable[[float, np.ndarray], np.ndarray], np.ndarray]:
    """An independent closed-loop right-hand side (controller + plant), for scipy."""
    ctrl, plant, ref = problem.controller, problem.plant, problem.reference
    s0 = ref.sample([problem.t0])
    xc0 = ctrl.initial_state(problem.eta0, problem.nu0, s0.p[0], s0.v[0])
    X0 = np.concatenate([problem.eta0, problem.nu0, xc0], axis=1)
    shape = X0.shape

    def f(t: float, y: np.ndarray) -> np.ndarray:
        X = y.reshape(shape)
        s = ref.sample([t])
        out = ctrl.control(X[:, :3], X[:, 3:6], X[:, 6:], s.p[0], s.v[0], s.a[0])
        eta_dot, nu_dot = plant.derivatives(X[:, :3], X[:, 3:6], out.tau)
        return np.concatenate([eta_dot, nu_dot, out.xc_dot], axis=1).ravel()

    return f, X0


@pytest.mark.parametrize(
    ("method", "dts"),
    [
        (euler, (0.02, 0.01, 0.005, 0.0025)),
        (heun, (0.04, 0.02, 0.01, 0.005)),
        (rk4, (0.1, 0.05, 0.025, 0.0125)),
    ],
)
@pytest.mark.parametrize("scheme", ["semi_desired", "decentralized"])
def test_measured_convergence_order_matches_declared(
    make_problem: Callable[..., FleetProblem], method: Callable[[float], ExplicitRK], dts: tuple[float, ...], scheme: str
) -> None:
    problem = make_problem(scheme, t_final=1.0, vehicles=SMOOTH, reference=("9*cos(t/9)", "t/3", "0.3*sin(t)"))
    ref = _final_state(problem, rk4(0.001))
    errs = [float(np.max(np.abs(_final_state(problem, method(dt)) - ref))) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    declared = method(0.1).order
    assert slope == pytest.approx(declared, abs=0.3), f"errors {errs}"
    assert errs[-1] < errs[0]


def test_declared_orders() -> None:
    assert (euler().order, heun().order, rk4().order) == (1, 2, 4)
    for m in (euler(), heun(), rk4()):
        assert sum(m.b) == pytest.approx(1.0)  # consistency
        assert len(m.a) == len(m.b) == len(m.c)
        for ai, ci in zip(m.a, m.c, strict=True):
            assert sum(ai) == pytest.approx(ci)  # row-sum condition


def test_rk4_agrees_with_scipy_dop853(make_problem: Callable[..., FleetProblem]) -> None:
    problem = make_problem("semi_desired", t_final=1.5)
    f, X0 = _rhs(problem)
    sol = solve_ivp(f, (0.0, 1.5), X0.ravel(), method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    Xs = sol.y[:, -1].reshape(X0.shape)
    r = simulate(problem, integrator=rk4(0.005))
    np.testing.assert_allclose(r.eta[-1], Xs[:, 0:3], atol=1e-6)
    np.testing.assert_allclose(r.nu[-1], Xs[:, 3:6], atol=1e-6)
    np.testing.assert_allclose(r.z1d[-1], Xs[:, 6:9], atol=1e-6)
    # the run actually moved (the comparison is not of two resting states)
    assert np.max(np.abs(r.eta[-1] - r.eta[0])) > 0.05


@pytest.mark.parametrize("scheme", ["semi_desired", "decentralized"])
def test_adaptive_path_agrees_with_rk4(make_problem: Callable[..., FleetProblem], scheme: str) -> None:
    problem = make_problem(scheme, t_final=1.0)
    ra = simulate(problem, integrator=Adaptive(method="DOP853", rtol=1e-10, atol=1e-12, dt=0.02))
    rf = simulate(problem, integrator=rk4(0.005), record_every=4)
    assert ra.status == "ok"
    assert ra.metadata["integrator"] == "adaptive-DOP853"
    np.testing.assert_allclose(ra.t, rf.t, atol=1e-12)
    assert ra.t[0] == 0.0 and ra.t[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(ra.eta, rf.eta, atol=1e-6)
    np.testing.assert_allclose(ra.nu, rf.nu, atol=1e-6)
    np.testing.assert_allclose(ra.tau, rf.tau, atol=1e-6 * float(np.max(np.abs(rf.tau))))


def test_adaptive_rk45_runs(make_problem: Callable[..., FleetProblem]) -> None:
    problem = make_problem("semi_desired", t_final=0.5)
    r = simulate(problem, integrator=make_integrator("RK45", 0.05, rtol=1e-9, atol=1e-11))
    ref = simulate(problem, integrator=rk4(0.005), record_every=10)
    assert r.status == "ok"
    np.testing.assert_allclose(r.eta, ref.eta, atol=1e-6)


def test_make_integrator() -> None:
    assert make_integrator("rk4", 0.02) == rk4(0.02)
    assert make_integrator("heun", 0.02).order == 2
    assert make_integrator("euler", 0.03).dt == 0.03
    a = make_integrator("DOP853", 0.1, rtol=1e-5, atol=1e-6)
    assert isinstance(a, Adaptive) and a.rtol == 1e-5 and a.dt == 0.1
    assert rk4(0.1).with_dt(0.2) == rk4(0.2)
    with pytest.raises(ValueError, match="unknown integrator 'midpoint'"):
        make_integrator("midpoint", 0.1)


def test_record_every_subsamples_exactly(make_problem: Callable[..., FleetProblem]) -> None:
    problem = make_problem("semi_desired", t_final=1.0)
    full = simulate(problem, integrator=rk4(0.02), record_every=1)
    sub = simulate(problem, integrator=rk4(0.02), record_every=5)
    assert full.t.shape == (51,)
    np.testing.assert_allclose(sub.t, full.t[::5], atol=1e-12)
    np.testing.assert_array_equal(sub.eta, full.eta[::5])
    np.testing.assert_array_equal(sub.tau, full.tau[::5])
