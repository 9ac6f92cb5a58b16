"""simulate(): determinism, divergence detection, input validation, Result export."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import numpy as np
import pytest

from shoal.control.dsc import DSCGains
from shoal.errors import SimulationError
from shoal.sim.integrators import Adaptive, euler, heun, rk4
from shoal.sim.simulate import FleetProblem, simulate

ARRAYS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader", "sigma")


@pytest.mark.parametrize("scheme", ["semi_desired", "decentralized"])
@pytest.mark.parametrize(
    "integ", [rk4(0.02), heun(0.02), Adaptive(dt=0.05, rtol=1e-6, atol=1e-8)], ids=["rk4", "heun", "adaptive"]
)
def test_identical_runs_are_bit_identical(make_problem: Callable[..., FleetProblem], scheme: str, integ: object) -> None:
    a = simulate(make_problem(scheme, t_final=1.0), integrator=integ)  # type: ignore[arg-type]
    b = simulate(make_problem(scheme, t_final=1.0), integrator=integ)  # type: ignore[arg-type]
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes(), name
    assert a.status == b.status == "ok"


def test_different_inputs_give_different_runs(make_problem: Callable[..., FleetProblem]) -> None:
    a = simulate(make_problem("semi_desired", t_final=1.0), integrator=rk4(0.02))
    b = simulate(make_problem("semi_desired", t_final=1.0, lambda1=2.0), integrator=rk4(0.02))
    assert not np.array_equal(a.eta, b.eta)


def test_result_shapes_and_metadata(make_problem: Callable[..., FleetProblem]) -> None:
    r = simulate(make_problem("semi_desired", t_final=1.0), integrator=rk4(0.02), record_every=2)
    assert r.t.shape == (26,)
    for name in ("eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u"):
        assert getattr(r, name).shape == (26, 3, 3)
    assert r.leader.shape == (26, 3)
    assert r.n_agents == 3 and r.agent_ids == [1, 2, 3]
    assert r.scheme == "semi_desired"
    assert r.metadata["integrator"] == "rk4" and r.metadata["dt"] == 0.02
    np.testing.assert_array_equal(r.tau, r.tau_applied)  # no actuator stage
    # recorded leader follows the reference
    np.testing.assert_allclose(r.leader[:, 0], 9 * np.cos(r.t / 9), atol=1e-12)
    np.testing.assert_allclose(r.leader[:, 1], r.t / 3, atol=1e-12)
    # initial state recorded as given
    np.testing.assert_array_equal(r.eta[0], make_problem().eta0)


def test_result_to_xarray(make_problem: Callable[..., FleetProblem]) -> None:
    r = simulate(make_problem("decentralized", t_final=0.5), integrator=rk4(0.05))
    ds = r.to_xarray()
    assert ds["eta"].dims == ("time", "agent", "dof")
    assert ds["nu"].dims == ("time", "agent", "dof_body")
    assert ds["tau"].dims == ("time", "agent", "dof_force")
    assert list(ds["dof"].values) == ["x", "y", "psi"]
    assert list(ds["agent"].values) == [1, 2, 3]
    np.testing.assert_array_equal(ds["error_formation"].values, r.error("formation"))
    np.testing.assert_allclose(ds["tau_earth"].values[..., 2], r.tau[..., 2])
    assert ds.attrs["status"] == "ok"


class _Scaled:
    """A healthy-looking actuator stage that delivers a fraction of the command."""

    def __init__(self, gain: float, switch_at: float | None = None, after: float = 0.0) -> None:
        self.gain, self.switch_at, self.after = gain, switch_at, after

    def __call__(self, t: float, tau: np.ndarray, eta: np.ndarray) -> np.ndarray:
        return self.gain * tau

    def event_times(self) -> list[float]:
        return [] if self.switch_at is None else [self.switch_at]

    def at_event(self, t: float, tau_cmd: np.ndarray) -> _Scaled:
        return _Scaled(self.after)


def test_actuator_stage_is_applied(make_problem: Callable[..., FleetProblem]) -> None:
    p = make_problem("decentralized", t_final=0.5)
    healthy = simulate(p, integrator=rk4(0.05))
    r = simulate(dataclasses.replace(p, actuator=_Scaled(0.5)), integrator=rk4(0.05))
    np.testing.assert_allclose(r.tau_applied, 0.5 * r.tau)
    assert not np.allclose(r.eta[-1], healthy.eta[-1])


@pytest.mark.parametrize("integ", [rk4(0.02), Adaptive(dt=0.02, rtol=1e-8, atol=1e-10)], ids=["rk4", "adaptive"])
def test_actuator_event_switches_delivered_thrust(make_problem: Callable[..., FleetProblem], integ: object) -> None:
    p = dataclasses.replace(make_problem("decentralized", t_final=1.0), actuator=_Scaled(1.0, switch_at=0.5, after=0.0))
    assert p.event_times() == [0.5]
    r = simulate(p, integrator=integ)  # type: ignore[arg-type]
    before, after = r.t < 0.5 - 1e-9, r.t > 0.5 + 1e-9
    np.testing.assert_allclose(r.tau_applied[before], r.tau[before])
    np.testing.assert_array_equal(r.tau_applied[after], 0.0)
    assert np.max(np.abs(r.tau[after])) > 0


def _unstable(make_problem: Callable[..., FleetProblem]) -> FleetProblem:
    p = make_problem("decentralized", t_final=5.0)
    gains = DSCGains.uniform(-3.0, -3.0, 10.0, 3)  # destabilising: both surfaces grow
    return dataclasses.replace(p, controller=dataclasses.replace(p.controller, gains=gains))


@pytest.mark.parametrize(
    "integ",
    [
        euler(0.05),
        rk4(0.05),
        Adaptive(dt=0.05, rtol=1e-6, atol=1e-8),
    ],
    ids=["euler", "rk4", "adaptive"],
)
def test_divergence_is_reported_not_nan(make_problem: Callable[..., FleetProblem], integ: object) -> None:
    r = simulate(_unstable(make_problem), integrator=integ, divergence_threshold=1e3)  # type: ignore[arg-type]
    assert r.status == "diverged"
    assert r.t_diverged is not None and np.isfinite(r.t_diverged)
    assert 0.0 < r.t_diverged <= 5.0
    assert r.message
    assert "t =" in r.message
    assert r.t.size >= 2 and r.t[-1] <= r.t_diverged
    for name in ARRAYS:
        assert np.all(np.isfinite(getattr(r, name))), name
    assert np.all(np.abs(r.eta) < 1e3)


def test_adaptive_divergence_status(make_problem: Callable[..., FleetProblem]) -> None:
    """The part of the adaptive divergence path that works: status, time and no NaN."""
    r = simulate(_unstable(make_problem), integrator=Adaptive(dt=0.05, rtol=1e-6, atol=1e-8), divergence_threshold=1e3)
    assert r.status == "diverged"
    assert r.t_diverged is not None and 0.0 < r.t_diverged <= 5.0
    for name in ARRAYS:
        assert np.all(np.isfinite(getattr(r, name))), name


def test_huge_gains_with_large_step_diverge(make_problem: Callable[..., FleetProblem]) -> None:
    p = make_problem("decentralized", t_final=10.0, lambda1=400.0, lambda2=400.0)
    r = simulate(p, integrator=euler(0.05))
    assert r.status == "diverged"
    assert r.t_diverged is not None and r.t_diverged < 10.0
    assert np.all(np.isfinite(r.eta))
    # the same gains with a small enough step are fine over a short horizon
    ok = simulate(dataclasses.replace(p, t_final=0.2), integrator=rk4(0.001), record_every=50)
    assert ok.status == "ok"


def test_stable_run_not_flagged(make_problem: Callable[..., FleetProblem]) -> None:
    r = simulate(make_problem("decentralized", t_final=2.0), integrator=rk4(0.05))
    assert r.status == "ok" and r.t_diverged is None and r.message == ""


@pytest.mark.parametrize("field", ["eta0", "nu0", "sigma"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_problem_rejects_non_finite_initial_state(make_problem: Callable[..., FleetProblem], field: str, bad: float) -> None:
    p = make_problem()
    arr = np.array(getattr(p, field), dtype=float)
    arr[1, 2] = bad
    with pytest.raises(SimulationError, match=rf"{field} of agent 2 is not a finite number"):
        dataclasses.replace(p, **{field: arr})


def test_problem_rejects_wrong_shape_and_times(make_problem: Callable[..., FleetProblem]) -> None:
    p = make_problem()
    with pytest.raises(SimulationError, match=r"eta0 must have shape \(3, 3\)"):
        dataclasses.replace(p, eta0=np.zeros((2, 3)))
    with pytest.raises(SimulationError, match="t_final"):
        dataclasses.replace(p, t_final=0.0)
    with pytest.raises(SimulationError, match="t_final"):
        dataclasses.replace(p, t_final=float("nan"))


def test_simulate_rejects_bad_options(make_problem: Callable[..., FleetProblem]) -> None:
    p = make_problem(t_final=1.0)
    with pytest.raises(SimulationError, match="record_every"):
        simulate(p, record_every=0)
    with pytest.raises(SimulationError, match="dt must be positive"):
        simulate(p, integrator=rk4(-0.1))
    with pytest.raises(SimulationError, match="shorter than one step"):
        simulate(p, integrator=rk4(5.0))


def test_progress_callback(make_problem: Callable[..., FleetProblem]) -> None:
    seen: list[float] = []
    simulate(make_problem(t_final=1.0), integrator=rk4(0.01), progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0)
    assert all(b >= a for a, b in itertools.pairwise(seen))
