"""The compiled fast path (shoal.sim.engines.scalar) reproduces the numpy fixed-step path.

Both paths do the same arithmetic up to the order of a few operations, so
every recorded array must agree to ~1e-9 relative; status, divergence time,
message and metadata must be identical.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shoal.control import ConsensusDSC, ConsensusGains, DSCGains, ModelDependentTracking
from shoal.control.consensus import NormKind
from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.control.schemes import DecentralizedDSC, StateConsensusDSC
from shoal.errors import SimulationError
from shoal.faults import ActuatorFault, ActuatorLimits, FaultyActuators, FDIModel, FDIReport
from shoal.formation.offsets import thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs import complete, leader_only, ring
from shoal.graphs.thesis import fig_3_2
from shoal.math.expr import Expression
from shoal.sim import Adaptive, ExplicitRK, FleetPlant, FleetProblem, Result, euler, heun, rk4, simulate
from shoal.sim.engines import scalar, scalar_translate
from shoal.vehicles import ExpressionUncertainty, FleetModel, NoUncertainty, ThesisUncertainty, get_vehicle

pytest.importorskip("numba")

N = 6
FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader", "sigma")
RTOL = 1e-9
SIGMA = np.array(thesis_formation(N).offsets)
REF = Reference.from_text("15*sin(t/8)", "t/3", "pi/6")


def fleet_of(*names: str) -> FleetModel:
    return FleetModel(tuple(get_vehicle(names[k % len(names)]) for k in range(N)))


FLEET = fleet_of("thesis-model-1")
MIXED = fleet_of("thesis-model-1", "thesis-model-2", "cybership2")
GAINS = DSCGains.uniform(1.8, 2.9, 10.0, N)
CONS = ConsensusGains(2.0, 4.0, 0.1)


def initial(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    eta0 = SIGMA + rng.normal(scale=2.0, size=(N, 3))
    nu0 = rng.normal(scale=0.3, size=(N, 3))
    return eta0, nu0


def problem(
    ctrl: object,
    *,
    plant_fleet: FleetModel = FLEET,
    uncertainty: object | None = None,
    t_final: float = 3.0,
    t0: float = 0.0,
    seed: int = 0,
    reference: Reference = REF,
) -> FleetProblem:
    unc = ThesisUncertainty() if uncertainty is None else uncertainty
    eta0, nu0 = initial(seed)
    return FleetProblem(
        FleetPlant(plant_fleet, unc),  # type: ignore[arg-type]
        ctrl,  # type: ignore[arg-type]
        reference,
        eta0,
        nu0,
        t_final,
        SIGMA,
        t0=t0,
        metadata={"case": "fast-path-test"},
    )


def consensus(**kw: object) -> ConsensusDSC:
    args: dict[str, object] = {
        "fleet": FLEET,
        "gains": GAINS,
        "bound": ThesisUncertainty(),
        "graph": fig_3_2(),
        "consensus": CONS,
        "sigma": SIGMA,
    }
    args.update(kw)
    return ConsensusDSC(**args)  # type: ignore[arg-type]


def decentralized(**kw: object) -> DecentralizedDSC:
    beta, alpha = thesis_formation(N).polar(np.pi / 6)
    args: dict[str, object] = {
        "fleet": FLEET,
        "gains": GAINS,
        "bound": ThesisUncertainty(),
        "beta": beta,
        "alpha": alpha,
    }
    args.update(kw)
    return DecentralizedDSC(**args)  # type: ignore[arg-type]


def state_consensus(**kw: object) -> StateConsensusDSC:
    args: dict[str, object] = {
        "fleet": FLEET,
        "gains": DSCGains.uniform(6.0, 11.0, 10.0, N),
        "bound": ThesisUncertainty(),
        "graph": fig_3_2(),
        "alpha1": 7.0,
        "alpha2": 7.0,
        "sigma": SIGMA,
    }
    args.update(kw)
    return StateConsensusDSC(**args)  # type: ignore[arg-type]


def model_dependent(**kw: object) -> ModelDependentTracking:
    g = fig_3_2()
    args: dict[str, object] = {
        "fleet": FLEET,
        "graph_a": g.scaled(40.0, 40.0),
        "graph_b": g.scaled(2.0, 2.0),
        "graph_c": g.scaled(30.0, 30.0),
        "sigma": SIGMA,
    }
    args.update(kw)
    return ModelDependentTracking(**args)  # type: ignore[arg-type]


def assert_same(ref: Result, got: Result | None) -> None:
    assert got is not None, "fast path refused a supported problem"
    assert got.status == ref.status
    assert got.t_diverged == ref.t_diverged
    assert got.message == ref.message
    assert got.run_metadata == ref.run_metadata
    assert got.scheme == ref.scheme
    for name in FIELDS:
        a, b = getattr(ref, name), getattr(got, name)
        assert a.shape == b.shape, name
        assert np.all(np.isfinite(b)), name
        scale = max(1.0, float(np.max(np.abs(a)))) if a.size else 1.0
        np.testing.assert_allclose(b, a, rtol=RTOL, atol=RTOL * scale, err_msg=name)


def check(prob: FleetProblem, integrator: ExplicitRK | None = None, record_every: int = 1, threshold: float = 1e6) -> Result:
    integ = rk4(0.01) if integrator is None else integrator
    assert scalar.supports(prob, integ)
    ref = simulate(prob, integrator=integ, record_every=record_every, divergence_threshold=threshold)
    got = scalar.simulate_fast(prob, integ, record_every, threshold)
    assert_same(ref, got)
    assert got is not None
    return got


# ---------------------------------------------------------------- controllers
def test_decentralized() -> None:
    check(problem(decentralized()))


def test_decentralized_turning_leader() -> None:
    ref = Reference.from_text("10*cos(t/5)", "10*sin(t/5)", "t/5 + pi/2")
    check(problem(decentralized(), reference=ref))


@pytest.mark.parametrize("second", ["analytic", "filter", "zero"])
@pytest.mark.parametrize("norm", ["vector", "component"])
@pytest.mark.parametrize("init", ["formation", "state", "zero"])
def test_consensus_options(second: str, norm: NormKind, init: str) -> None:
    ctrl = consensus(second_derivative=second, consensus=dataclasses.replace(CONS, norm=norm), initial=init)
    check(problem(ctrl, t_final=2.0))


def test_consensus_filter_time_constant() -> None:
    check(problem(consensus(second_derivative="filter", filter_time_constant=0.2)))


def test_consensus_centralized_complete_graph() -> None:
    ctrl = consensus(graph=complete(N, pinned=(1, 4)), scheme="centralized")
    assert check(problem(ctrl)).scheme == "centralized"


def test_consensus_directed_weighted_graph() -> None:
    g = fig_3_2()
    A = np.array(g.adjacency) * np.linspace(0.5, 2.0, N)[:, None]
    A[0, 1] = 0.0  # make it directed
    from shoal.graphs import CommGraph

    check(problem(consensus(graph=CommGraph(A, np.array(g.pinning) * 1.5, "weighted"))))


def test_state_consensus() -> None:
    check(problem(state_consensus()))


@pytest.mark.parametrize("init", ["formation", "state", "zero"])
def test_state_consensus_initial(init: str) -> None:
    check(problem(state_consensus(initial=init), t_final=2.0))


@pytest.mark.parametrize("damping", [True, False])
@pytest.mark.parametrize("estimate", ["zero", "leader"])
def test_model_dependent(damping: bool, estimate: str) -> None:
    ctrl = model_dependent(damping_compensation=damping, initial_estimate=estimate)
    check(problem(ctrl))


def test_model_dependent_decentralized_graphs() -> None:
    g = leader_only(N)
    ctrl = model_dependent(graph_a=g.scaled(0, 40.0), graph_b=g, graph_c=g.scaled(0, 30.0), scheme="md_decentralized")
    check(problem(ctrl))


# ---------------------------------------------------------------- uncertainty and vehicles
@pytest.mark.parametrize("frame", ["earth_acceleration", "body_force"])
@pytest.mark.parametrize("kind", ["none", "thesis", "thesis-scaled"])
def test_uncertainty(frame: str, kind: str) -> None:
    unc: object
    if kind == "none":
        unc = NoUncertainty(frame=frame)  # type: ignore[arg-type]
    else:
        unc = ThesisUncertainty(frame=frame, scale=1.0 if kind == "thesis" else -2.5)  # type: ignore[arg-type]
    for ctrl in (consensus(bound=unc), decentralized(bound=NoUncertainty()), model_dependent()):
        check(problem(ctrl, uncertainty=unc, t_final=2.0))


def test_quadratic_damping_cybership2() -> None:
    cs2 = fleet_of("cybership2")
    assert cs2.has_quadratic
    ctrls = (consensus(fleet=cs2), decentralized(fleet=cs2), state_consensus(fleet=cs2), model_dependent(fleet=cs2))
    for ctrl in ctrls:
        check(problem(ctrl, plant_fleet=cs2))


def test_model_mismatch_and_mixed_fleet() -> None:
    # controller's nominal fleet differs from the true plant; heterogeneous vehicles
    check(problem(consensus(fleet=MIXED), plant_fleet=FLEET))
    check(problem(model_dependent(fleet=FLEET), plant_fleet=MIXED))
    check(problem(decentralized(fleet=MIXED), plant_fleet=MIXED))


def test_per_agent_gains() -> None:
    lam1 = np.linspace(1.0, 3.0, 3 * N).reshape(N, 3)
    gains = DSCGains(lam1, lam1[::-1] + 1.0, 4.0)
    check(problem(consensus(gains=gains)))


# ---------------------------------------------------------------- integrators and recording
RALSTON3 = ExplicitRK("ralston3", 3, ((), (0.5,), (0.0, 0.75)), (2 / 9, 1 / 3, 4 / 9), (0.0, 0.5, 0.75), 0.02)
RK38 = ExplicitRK(
    "rk38",
    4,
    ((), (1 / 3,), (-1 / 3, 1.0), (1.0, -1.0, 1.0)),
    (1 / 8, 3 / 8, 3 / 8, 1 / 8),
    (0.0, 1 / 3, 2 / 3, 1.0),
    0.01,
)


@pytest.mark.parametrize("integ", [rk4(0.02), heun(0.005), euler(0.002), RALSTON3, RK38], ids=lambda i: i.name)
def test_integrators(integ: ExplicitRK) -> None:
    check(problem(consensus(), t_final=2.0), integrator=integ)


@pytest.mark.parametrize("record_every", [1, 7, 10, 300, 1000])
def test_record_every(record_every: int) -> None:
    # 300 steps: 10 and 300 divide it (last sample at t_final), 7 does not, 1000 only records t0
    got = check(problem(consensus(), t_final=3.0), record_every=record_every)
    assert got.t[0] == 0.0


def test_nonzero_start_time() -> None:
    check(problem(consensus(), t0=5.0, t_final=7.5))


# ---------------------------------------------------------------- divergence
def test_divergence_same_step() -> None:
    # marginally unstable gains for rk4 at dt=0.05: grows for ~45 steps, then leaves |x| < 1e6
    ctrl = consensus(gains=DSCGains.uniform(30.0, 51.0, 10.0, N))
    got = check(problem(ctrl, t_final=5.0), integrator=rk4(0.05))
    assert got.status == "diverged"
    assert got.t_diverged is not None and 1.0 < got.t_diverged < 5.0


def test_divergence_huge_gains_first_step() -> None:
    got = check(problem(consensus(gains=DSCGains.uniform(500.0, 800.0, 10.0, N)), t_final=5.0), integrator=rk4(0.05))
    assert got.status == "diverged" and got.t.size == 1


def test_divergence_threshold() -> None:
    # a stable run stopped by a small threshold: agent 1 leaves |x| < 10 while following the leader
    got = check(problem(decentralized(), t_final=5.0), threshold=10.0)
    assert got.status == "diverged"
    assert got.t_diverged is not None and 1.0 < got.t_diverged < 5.0


def test_divergence_model_dependent() -> None:
    got = check(problem(model_dependent(graph_a=fig_3_2().scaled(600.0, 600.0)), t_final=3.0), integrator=euler(0.05))
    assert got.status == "diverged"
    assert got.t_diverged is not None and got.t_diverged > 1.0


# ---------------------------------------------------------------- what is not supported
def test_unsupported_expression_uncertainty() -> None:
    unc = ExpressionUncertainty.from_text(["0.1*sin(psi)", "0", "0"], ["0.1", "0", "0"])
    prob = problem(consensus(), uncertainty=unc)
    assert not scalar.supports(prob)
    assert scalar.simulate_fast(prob, rk4(0.01), 1, 1e6) is None
    assert not scalar.supports(problem(consensus(bound=unc)))
    reason = scalar.unsupported_reason(prob)
    assert reason is not None and "ExpressionUncertainty" in reason
    assert scalar.unsupported_reason(problem(consensus())) is None


def test_unsupported_controller_subclass() -> None:
    @dataclasses.dataclass(frozen=True)
    class Tweaked(DecentralizedDSC):
        pass

    beta, alpha = thesis_formation(N).polar()
    prob = problem(Tweaked(FLEET, GAINS, ThesisUncertainty(), beta, alpha))
    assert not scalar.supports(prob)
    assert scalar.simulate_fast(prob, rk4(0.01), 1, 1e6) is None
    assert "Tweaked" in str(scalar.unsupported_reason(prob))


def test_unsupported_integrator() -> None:
    prob = problem(consensus())
    assert scalar.supports(prob)
    assert not scalar.supports(prob, Adaptive())
    assert scalar.simulate_fast(prob, Adaptive(), 1, 1e6) is None  # type: ignore[arg-type]


class _HalfThrust:
    """A minimal actuator stage: every actuator delivers half the command."""

    def __call__(self, t: float, tau: np.ndarray, eta: np.ndarray | None = None) -> np.ndarray:
        return 0.5 * tau

    def event_times(self) -> list[float]:
        return []

    def at_event(self, t: float, tau_cmd: np.ndarray) -> _HalfThrust:
        return self


def test_unsupported_actuator() -> None:
    if "actuator" not in {f.name for f in dataclasses.fields(FleetProblem)}:
        pytest.skip("FleetProblem has no actuator field in this version")
    prob = dataclasses.replace(problem(consensus()), actuator=_HalfThrust())
    assert not scalar.supports(prob)
    assert "actuator" in str(scalar.unsupported_reason(prob))
    assert scalar.simulate_fast(prob, rk4(0.01), 1, 1e6) is None


def test_without_numba(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scalar_translate, "numba_available", lambda: False)  # where the support checks read it
    prob = problem(consensus())
    assert not scalar.supports(prob)
    assert scalar.simulate_fast(prob, rk4(0.01), 1, 1e6) is None
    assert "numba" in str(scalar.unsupported_reason(prob))


def test_same_errors() -> None:
    prob = problem(consensus(), t_final=0.001)
    with pytest.raises(SimulationError):
        scalar.simulate_fast(prob, rk4(0.01), 1, 1e6)
    with pytest.raises(SimulationError):
        scalar.simulate_fast(problem(consensus()), rk4(0.01), 0, 1e6)


def test_import_is_lazy() -> None:
    src = Path(scalar.__file__).resolve().parents[3]
    code = "import sys, shoal.sim.engines.scalar; assert 'numba' not in sys.modules, 'numba imported eagerly'"
    subprocess.run([sys.executable, "-c", code], check=True, env={"PYTHONPATH": str(src)})


def test_ring_sizes() -> None:
    # other fleet sizes go through the same kernel
    for n in (1, 3):
        fl = FleetModel(tuple(get_vehicle("thesis-model-2") for _ in range(n)))
        sig = np.array(thesis_formation(n).offsets) if n > 1 else np.zeros((1, 3))
        g = ring(n) if n > 1 else leader_only(1)
        ctrl = ConsensusDSC(fl, DSCGains.uniform(1.8, 2.9, 10.0, n), ThesisUncertainty(), g, CONS, sig)
        rng = np.random.default_rng(n)
        prob = FleetProblem(FleetPlant(fl, ThesisUncertainty()), ctrl, REF, rng.normal(size=(n, 3)), np.zeros((n, 3)), 2.0, sig)
        ref = simulate(prob, integrator=rk4(0.01), engine="numpy")
        assert_same(ref, scalar.simulate_fast(prob, rk4(0.01), 1, 1e6))


# ---------------------------------------------------------------- faults: actuator stage, FDI, fault-tolerant DSC

LIMITS = ActuatorLimits(np.tile([-60.0, -40.0, -15.0], (N, 1)), np.tile([60.0, 40.0, 15.0], (N, 1)))


def ftc(base: object, reports: tuple[FDIReport, ...], *, stacked: bool = False, **kw: float) -> FaultTolerantDSC:
    return FaultTolerantDSC(base, FDIModel(N, reports), stacked=stacked, **kw)  # type: ignore[arg-type]


def with_faults(
    prob: FleetProblem, *faults: ActuatorFault, frame: str = "body", limits: ActuatorLimits | None = None
) -> FleetProblem:
    return dataclasses.replace(prob, actuator=FaultyActuators(N, tuple(faults), frame, limits))  # type: ignore[arg-type]


def check_engines(prob: FleetProblem, integrator: ExplicitRK | None = None, record_every: int = 1) -> Result:
    """engine='numba' against engine='numpy' through simulate()."""
    integ = rk4(0.01) if integrator is None else integrator
    assert scalar.unsupported_reason(prob, integ) is None
    ref = simulate(prob, integrator=integ, record_every=record_every, engine="numpy")
    got = simulate(prob, integrator=integ, record_every=record_every, engine="numba")
    assert_same(ref, got)
    return got


def loe(agent: int, severity: float, onset: float = 1.0, acts: tuple[int, ...] = (0, 1, 2)) -> ActuatorFault:
    return ActuatorFault(agent, acts, "loe", onset, severity)


REPORTS = (FDIReport(1, 1.5, (0.6, 0.6, 0.6)), FDIReport(4, 1.5, (0.5, 0.65, 0.5)))
FAULTS = (loe(1, 0.6), loe(4, 0.65, acts=(1,)), loe(4, 0.5, acts=(0, 2)))


@pytest.mark.parametrize("frame", ["body", "earth"])
@pytest.mark.parametrize("kind", ["loe", "float", "lock", "hard_over"])
def test_fault_kinds(kind: str, frame: str) -> None:
    extra = ActuatorFault(2, (0, 2), kind, 1.2, 0.7 if kind == "loe" else 0.0, hard_over="min")  # type: ignore[arg-type]
    more = ActuatorFault(5, (1,), kind, 0.8, 0.3 if kind == "loe" else 0.0)  # type: ignore[arg-type]
    limits = LIMITS if kind == "hard_over" else None
    prob = with_faults(problem(ftc(consensus(), REPORTS), t_final=2.5), *FAULTS, extra, more, frame=frame, limits=limits)
    got = check_engines(prob)
    assert not np.array_equal(got.tau, got.tau_applied)
    i = np.searchsorted(got.t, 1.3)
    if kind == "float":
        assert np.all(got.tau_applied[i:, 1, [0, 2]] == 0.0)
    if kind == "hard_over":
        assert np.all(got.tau_applied[i:, 1, 0] == -60.0)
        assert np.all(got.tau_applied[i:, 4, 1] == 40.0)


@pytest.mark.parametrize("frame", ["body", "earth"])
def test_limits_saturation(frame: str) -> None:
    tight = ActuatorLimits(np.full((N, 3), -3.0), np.full((N, 3), 4.0))
    got = check_engines(with_faults(problem(consensus(), t_final=2.0), loe(3, 0.4), frame=frame, limits=tight))
    assert got.tau_applied.max() == 4.0 and got.tau_applied.min() == -3.0
    # limits alone: an actuator stage without faults and without events
    check_engines(with_faults(problem(decentralized(), t_final=2.0), frame=frame, limits=tight))


def test_lock_captures_command_at_onset() -> None:
    lock = ActuatorFault(3, (0, 1), "lock", 1.0)
    got = check_engines(with_faults(problem(ftc(consensus(), REPORTS), t_final=2.0), lock))
    i = int(np.searchsorted(got.t, 1.0))
    assert np.all(got.tau_applied[i + 1 :, 2, 0] == got.tau_applied[i + 1, 2, 0])
    # locked at the FDI detection instant: the captured command contains tau_C; a second lock on the same actuator later
    locks = (ActuatorFault(1, (2,), "lock", 1.5), ActuatorFault(1, (2,), "lock", 2.0))
    check_engines(with_faults(problem(ftc(consensus(), REPORTS), t_final=2.5), *locks, loe(1, 0.3)))
    # a stage that already holds values (at_event applied before the run)
    held = FaultyActuators(N, (ActuatorFault(2, (1,), "lock", 0.0),)).at_event(0.0, np.full((N, 3), 7.0))
    assert held.held is not None
    got = check_engines(dataclasses.replace(problem(consensus(), t_final=1.0), actuator=held))
    assert np.all(got.tau_applied[:, 1, 1] == 7.0)


@pytest.mark.parametrize("stacked", [False, True])
@pytest.mark.parametrize("base", ["consensus", "centralized", "decentralized", "state_consensus"])
def test_ftc_bases(base: str, stacked: bool) -> None:
    ctrl: object = {
        "consensus": consensus(),
        "centralized": consensus(graph=complete(N, pinned=(1, 2)), scheme="centralized"),
        "decentralized": decentralized(),
        "state_consensus": state_consensus(),
    }[base]
    prob = with_faults(problem(ftc(ctrl, REPORTS, stacked=stacked, delta1=3.0, delta2=0.7), t_final=2.5), *FAULTS)
    got = check_engines(prob)
    assert got.scheme == prob.controller.scheme


def test_ftc_consensus_options() -> None:
    for second in ("analytic", "filter", "zero"):
        for norm in ("vector", "component"):
            base = consensus(second_derivative=second, consensus=dataclasses.replace(CONS, norm=norm))
            for stacked in (False, True):
                check_engines(with_faults(problem(ftc(base, REPORTS, stacked=stacked), t_final=2.0), *FAULTS))


def test_ftc_without_actuator_stage() -> None:
    # FDI events only (a false alarm on a healthy fleet), per-agent and stacked; mixed fleet with quadratic damping
    for stacked in (False, True):
        check_engines(problem(ftc(consensus(fleet=MIXED), REPORTS, stacked=stacked), plant_fleet=MIXED, t_final=2.5))


def test_isolation_errors() -> None:
    # report on a healthy agent (2), the faulty agents 1 and 4 are missed / only 4 is reported
    wrong = (FDIReport(2, 1.5, (0.6, 0.6, 0.6)), FDIReport(4, 1.5, (0.5, 0.5, 0.5)))
    for stacked in (False, True):
        check_engines(with_faults(problem(ftc(consensus(), wrong, stacked=stacked), t_final=2.5), *FAULTS))
    # no report at all: tau_C stays zero, the run equals tau_H under faults
    got = check_engines(with_faults(problem(ftc(consensus(), ()), t_final=2.5), *FAULTS))
    plain = simulate(with_faults(problem(consensus(), t_final=2.5), *FAULTS), integrator=rk4(0.01), engine="numba")
    np.testing.assert_array_equal(got.eta, plain.eta)


@pytest.mark.parametrize("delay", [0.0, 0.37, 1.0])
def test_detection_delay(delay: float) -> None:
    reports = tuple(FDIReport(r.agent, 1.0 + delay, r.severity) for r in REPORTS)
    check_engines(with_faults(problem(ftc(consensus(), reports), t_final=2.5), *FAULTS))


def test_events_off_grid() -> None:
    # onsets and detections between grid points: moved to the nearest step, recorded in events_snapped
    faults = (loe(1, 0.6, onset=1.004), ActuatorFault(3, (0,), "lock", 1.24), ActuatorFault(5, (2,), "float", 0.9949))
    reports = (FDIReport(1, 1.4449, (0.6, 0.6, 0.6)), FDIReport(3, 1.5, (0.2, 0.0, 0.0)))
    for integ in (rk4(0.01), heun(0.02), RALSTON3):
        prob = with_faults(problem(ftc(consensus(), reports), t_final=2.0), *faults, limits=LIMITS)
        got = check_engines(prob, integ)
        assert "events_snapped" in got.metadata
    # a lock-in-place fault off the grid cannot capture its value: both engines refuse it
    off = with_faults(problem(ftc(consensus(), reports), t_final=2.0), ActuatorFault(3, (0,), "lock", 1.2371))
    for engine in ("numpy", "numba"):
        with pytest.raises(SimulationError, match="lock-in-place"):
            simulate(off, integrator=rk4(0.01), engine=engine)
    # events on the grid: no events_snapped
    got = check_engines(with_faults(problem(ftc(consensus(), REPORTS), t_final=2.0), *FAULTS))
    assert "events_snapped" not in got.metadata


def test_faults_record_every_and_divergence() -> None:
    prob = with_faults(problem(ftc(consensus(), REPORTS, stacked=True), t_final=3.0), *FAULTS, frame="earth")
    for every in (7, 50, 1000):
        check_engines(prob, record_every=every)
    # a fault that makes an already marginal loop diverge
    ctrl = consensus(gains=DSCGains.uniform(30.0, 51.0, 10.0, N))
    bad = with_faults(problem(ftc(ctrl, REPORTS), t_final=5.0), ActuatorFault(2, (0, 1), "lock", 0.5), *FAULTS)
    got = check_engines(bad, rk4(0.05))
    assert got.status == "diverged"


def test_scenario_toml_faults() -> None:
    from shoal.scenarios import build_runs, load_raw

    raw = {
        "scenario": {"name": "fast-faults", "title": "fast path faults", "description": "small FTC scenario"},
        "simulation": {"t_final": 2.5, "dt": 0.01},
        "metrics": {"steady_window": 0.5},
        "fleet": {"vehicles": ["thesis-model-1"] * 3 + ["thesis-model-2"] * 3, "initial_eta": "thesis-table-3.1"},
        "uncertainty": {"model": "thesis"},
        "graph": {"thesis": "fig3.2"},
        "formation": {"shape": "thesis"},
        "reference": {"x": "15*sin(t/8)", "y": "t/3", "psi": "0"},
        "faults": [
            {"agent": 1, "kind": "loe", "severity": 0.6, "onset": 1.0},
            {"agent": 4, "kind": "hard_over", "actuator": "yaw", "onset": 1.2, "hard_over": "min"},
            {"agent": 5, "kind": "lock", "actuator": ["surge", "sway"], "onset": 1.0},
        ],
        "fault_model": {"frame": "earth", "limits": [[-80, 80], [-60, 60], [-20, 20]]},
        "fdi": {
            "mode": "reports",
            "reports": [{"agent": 1, "detected_at": 1.3, "severity": 0.55}, {"agent": 2, "severity": 0.3}],
        },
        "ftc": {"enabled": True, "delta1": 4.0, "delta2": 1.5},
        "schemes": [{"id": "semi_desired"}, {"id": "centralized"}, {"id": "decentralized"}, {"id": "semi_states"}],
    }
    sc = load_raw(raw)
    for case in sc.cases:
        for run in build_runs(case.spec, sc.source, case.label):
            check_engines(run.problem, run.integrator)  # type: ignore[arg-type]


class _ScalarLoaded:
    """A kernel cache where the scalar kernel is loaded in this process and nothing else is compiled."""

    def is_loaded(self, variant: str) -> bool:
        return variant.startswith("scalar")

    def is_cached(self, variant: str) -> bool:
        return variant.startswith("scalar")


def test_auto_engine_runs_faults_compiled(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[object] = []
    real = scalar.simulate_fast

    def spy(*args: object) -> Result | None:
        res = real(*args)  # type: ignore[arg-type]
        calls.append(res)
        return res

    monkeypatch.setattr(scalar, "simulate_fast", spy)
    prob = with_faults(problem(ftc(consensus(), REPORTS), t_final=2.0), *FAULTS)
    got = simulate(prob, integrator=rk4(0.01), kernel_cache=_ScalarLoaded())  # a short run: the loaded kernel wins
    assert len(calls) == 1 and calls[0] is got
    assert_same(simulate(prob, integrator=rk4(0.01), engine="numpy"), got)


def test_unsupported_faults() -> None:
    base = problem(consensus(), t_final=1.0)
    varying = ActuatorFault(1, (0,), "loe", 0.5, effectiveness=Expression("1 - 0.1*t"))
    prob = with_faults(base, varying)
    reason = scalar.unsupported_reason(prob)
    assert reason is not None and "effectiveness" in reason
    assert scalar.simulate_fast(prob, rk4(0.01), 1, 1e6) is None
    with pytest.raises(SimulationError):
        simulate(prob, engine="numba")
    assert simulate(prob, integrator=rk4(0.01)).status == "ok"  # auto falls back to numpy

    md = dataclasses.replace(base, controller=ftc(model_dependent(), REPORTS))
    assert "ModelDependentTracking" in str(scalar.unsupported_reason(md))

    @dataclasses.dataclass(frozen=True)
    class MyFTC(FaultTolerantDSC):
        pass

    sub = dataclasses.replace(base, controller=MyFTC(consensus(), FDIModel(N, REPORTS)))
    assert "MyFTC" in str(scalar.unsupported_reason(sub))
    # the actuator stage alone is supported with every controller, the model-dependent one included
    assert scalar.unsupported_reason(with_faults(problem(model_dependent(), t_final=1.0), *FAULTS)) is None


def test_model_dependent_under_faults() -> None:
    check_engines(with_faults(problem(model_dependent(), t_final=2.0), *FAULTS, ActuatorFault(2, (1,), "lock", 1.0)))


def test_sumsq_matches_numpy_pairwise() -> None:
    kernel_sumsq = scalar._k_sumsq
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5, 6, 11, 42, 43, 44, 90, 200):
        a = rng.normal(size=(n, 3))
        assert kernel_sumsq(a, 0, 3 * n) == np.sum(a * a), n


def test_loading_and_building_a_scenario_leaves_scipy_stats_and_optimize_unimported() -> None:
    """scipy.stats and scipy.optimize cost every command ~0.7 s at import: they load where a quantile or a solver is
    asked for (the sensor FDI's thresholds, the NEES bands, thrust allocation), not with the scenario code."""
    src = Path(scalar.__file__).resolve().parents[3]
    code = (
        "import sys, shoal.cli.main, shoal.study.sweep\n"
        "from shoal.scenarios.loader import load_scenario\n"
        "from shoal.study.runner import all_runs\n"
        "all_runs(load_scenario('thesis/3.7.2')); all_runs(load_scenario('env/current'))\n"
        "eager = [m for m in ('scipy.stats', 'scipy.optimize') if m in sys.modules]\n"
        "assert not eager, f'imported eagerly: {eager}'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env={"PYTHONPATH": str(src)})
