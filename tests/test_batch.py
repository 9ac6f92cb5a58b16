"""The batched compiled engine (shoal.sim.batch) reproduces the numpy reference, problem by problem."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shoal.control import ConsensusDSC, ConsensusGains, DSCGains
from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.control.schemes import DecentralizedDSC, StateConsensusDSC
from shoal.faults import ActuatorFault, ActuatorLimits, FaultyActuators, FDIModel, FDIReport
from shoal.formation.offsets import thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs import from_edges, ring
from shoal.graphs.thesis import fig_3_2
from shoal.sim import FleetPlant, FleetProblem, Result, rk4, simulate
from shoal.sim.engines import scalar
from shoal.vehicles import ExpressionUncertainty, FleetModel, ThesisUncertainty, get_vehicle

pytest.importorskip("numba")

from shoal.sim.batch import plan_batch, simulate_batch

FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader", "sigma")
RTOL = 1e-9
REF = Reference.from_text("15*sin(t/8)", "t/3", "pi/6")
CONS = ConsensusGains(2.0, 4.0, 0.1)


def fleet(n: int, *names: str) -> FleetModel:
    names = names or ("thesis-model-1",)
    return FleetModel(tuple(get_vehicle(names[k % len(names)]) for k in range(n)))


def sigma_of(n: int) -> np.ndarray:
    return np.array(thesis_formation(n).offsets)


def make(
    n: int = 6,
    *,
    seed: int = 0,
    t_final: float = 2.0,
    kind: str = "consensus",
    scale: float = 1.0,
    gains: tuple[float, float] = (1.8, 2.9),
    graph: object | None = None,
    names: tuple[str, ...] = ("thesis-model-1", "thesis-model-2"),
    uncertainty: object | None = None,
) -> FleetProblem:
    fl = fleet(n, *names)
    sig = sigma_of(n)
    g = (fig_3_2() if n == 6 else ring(n)) if graph is None else graph
    bound = ThesisUncertainty(scale=scale)
    dg = DSCGains.uniform(gains[0], gains[1], 10.0, n)
    if kind == "consensus":
        ctrl: object = ConsensusDSC(fl, dg, bound, g, CONS, sig, scheme="semi_desired")  # type: ignore[arg-type]
    elif kind == "state":
        ctrl = StateConsensusDSC(fl, DSCGains.uniform(6.0, 11.0, 10.0, n), bound, g, 7.0, 7.0, sig)  # type: ignore[arg-type]
    else:
        beta, alpha = thesis_formation(n).polar(np.pi / 6)
        ctrl = DecentralizedDSC(fl, dg, bound, beta, alpha)
    rng = np.random.default_rng(seed)
    unc = ThesisUncertainty(scale=scale) if uncertainty is None else uncertainty
    return FleetProblem(
        FleetPlant(fl, unc),  # type: ignore[arg-type]
        ctrl,  # type: ignore[arg-type]
        REF,
        sig + rng.normal(scale=2.0, size=(n, 3)),
        rng.normal(scale=0.3, size=(n, 3)),
        t_final,
        sig,
        metadata={"seed": seed},
    )


def with_faults(prob: FleetProblem, onset: float = 1.0) -> FleetProblem:
    n = prob.plant.fleet.n_agents
    reports = (FDIReport(1, onset + 0.5, (0.6, 0.6, 0.6)),)
    ctrl = FaultTolerantDSC(prob.controller, FDIModel(n, reports))  # type: ignore[arg-type]
    limits = ActuatorLimits(np.tile([-60.0, -40.0, -15.0], (n, 1)), np.tile([60.0, 40.0, 15.0], (n, 1)))
    faults = (ActuatorFault(1, (0, 1, 2), "loe", onset, 0.6), ActuatorFault(3, (1,), "lock", onset, 0.0))
    return dataclasses.replace(prob, controller=ctrl, actuator=FaultyActuators(n, faults, "body", limits))


def assert_same(ref: Result, got: Result) -> None:
    assert got.status == ref.status
    assert got.t_diverged == ref.t_diverged
    assert got.message == ref.message
    assert got.run_metadata == ref.run_metadata
    assert got.scheme == ref.scheme
    for name in FIELDS:
        a, b = getattr(ref, name), getattr(got, name)
        assert a.shape == b.shape, name
        scale = max(1.0, float(np.max(np.abs(a)))) if a.size else 1.0
        np.testing.assert_allclose(b, a, rtol=RTOL, atol=RTOL * scale, err_msg=name)


def assert_equal(a: Result, b: Result) -> None:
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_batch_matches_numpy_mixed_parameters() -> None:
    probs = [
        make(seed=0),
        make(seed=1, scale=0.5, gains=(2.5, 3.5)),
        make(seed=2, graph=fig_3_2().scaled(2.0, 0.5), names=("cybership2", "thesis-model-1")),
        with_faults(make(seed=3)),
        make(seed=4, kind="state"),  # other controller modes, same shapes: same group
    ]
    assert len(plan_batch(probs, rk4(0.01)).groups) == 1
    got = simulate_batch(probs, rk4(0.01), record_every=3)
    for p, r in zip(probs, got, strict=True):
        assert_same(simulate(p, integrator=rk4(0.01), record_every=3, engine="numpy"), r)


def test_grouping_of_incompatible_problems() -> None:
    unsupported = make(seed=5, uncertainty=ExpressionUncertainty.from_text(["0.1*sin(psi)", "0", "0"], ["0.1", "0", "0"]))
    probs = [
        make(seed=0),
        make(4, seed=1),  # other N
        make(seed=2, kind="decentralized"),  # no controller states
        unsupported,  # falls back to simulate()
        make(seed=3, t_final=1.0),  # other number of steps
        make(seed=4),
    ]
    plan = plan_batch(probs, rk4(0.01))
    assert sorted(plan.groups.values()) == [[0, 5], [1], [2], [4]]
    assert list(plan.fallback) == [3]
    got = simulate_batch(probs, rk4(0.01), record_every=5)
    for p, r in zip(probs, got, strict=True):
        assert_same(simulate(p, integrator=rk4(0.01), record_every=5, engine="numpy"), r)


def test_divergence_reported_per_problem() -> None:
    probs = [make(seed=0), make(seed=1, gains=(200.0, 200.0))]
    for integ in (rk4(0.02),):
        got = simulate_batch(probs, integ, divergence_threshold=1e3)
        for p, r in zip(probs, got, strict=True):
            assert_same(simulate(p, integrator=integ, divergence_threshold=1e3, engine="numpy"), r)
    assert got[1].status == "diverged"


def test_csr_equals_dense() -> None:
    n = 24
    g = ring(n, pinned=(1, 7, 13))
    probs = [make(n, seed=s, graph=g) for s in range(3)] + [with_faults(make(n, seed=9, graph=g), onset=0.5)]
    assert all(key[4] for key in plan_batch(probs, rk4(0.01)).groups)  # auto: CSR (degree 2 < N/4)
    # graph storage of the per-problem kernel (the SIMD kernel, the default, always uses CSR patterns)
    dense = simulate_batch(probs, rk4(0.01), record_every=4, storage="dense", throughput=False)
    csr = simulate_batch(probs, rk4(0.01), record_every=4, storage="csr", throughput=False)
    for a, b in zip(dense, csr, strict=True):
        assert_equal(a, b)
    assert_same(simulate(probs[0], integrator=rk4(0.01), record_every=4, engine="numpy"), csr[0])
    assert_equal(csr[0], scalar.simulate_fast(probs[0], rk4(0.01), 4, 1e6, storage="csr"))  # type: ignore[arg-type]


def test_sparse_smoke_n200() -> None:
    n = 200
    rng = np.random.default_rng(3)
    edges = [(i, i % n + 1, 1.0) for i in range(1, n + 1)] + [
        (int(a), int(b), 0.5) for a, b in rng.integers(1, n + 1, size=(n, 2)) if a != b
    ]
    g = from_edges(n, edges, pinned=(1, 50, 100, 150))  # ring plus random chords, ~4 neighbours each
    prob = make(n, seed=1, graph=g, t_final=0.5)
    assert all(key[4] for key in plan_batch([prob], rk4(0.01)).groups)
    (res,) = simulate_batch([prob], rk4(0.01), record_every=10, throughput=False)  # the per-problem CSR kernel
    assert res.status == "ok"
    assert res.eta.shape == (6, n, 3)
    assert np.all(np.isfinite(res.tau))
    assert_equal(res, scalar.simulate_fast(prob, rk4(0.01), 10, 1e6, storage="dense"))  # type: ignore[arg-type]
    (simd,) = simulate_batch([prob], rk4(0.01), record_every=10)  # default: the SIMD kernel, agents in lanes
    assert_same(res, simd)


def test_deterministic_across_threads_and_repeats() -> None:
    import numba

    probs = [make(seed=s, scale=1.0 + 0.1 * s) for s in range(7)]
    threads = [1, min(2, int(numba.config.NUMBA_NUM_THREADS))]
    runs = [simulate_batch(probs, rk4(0.01), record_every=10, n_threads=k) for k in threads + threads]
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert_equal(a, b)


def test_recording_preallocates_only_recorded_samples() -> None:
    prob = make(seed=0, t_final=2.0)
    (res,) = simulate_batch([prob], rk4(0.01), record_every=50, throughput=False)
    assert res.t.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    assert scalar._n_records(200, 50) == 6
    single = scalar.simulate_fast(prob, rk4(0.01), 50, 1e6)
    assert single is not None
    assert_equal(res, single)


def test_arguments_checked() -> None:
    from shoal.errors import SimulationError

    with pytest.raises(SimulationError):
        simulate_batch([make()], rk4(0.01), record_every=0)
    with pytest.raises(SimulationError):
        simulate_batch([make()], rk4(0.01), n_threads=10_000)
    with pytest.raises(SimulationError):
        simulate_batch([make()], rk4(0.01), storage="sparse")  # type: ignore[arg-type]
    assert simulate_batch([], rk4(0.01)) == []
