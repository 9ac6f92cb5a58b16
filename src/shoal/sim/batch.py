"""Compiled batched engine: many problems of one structure in one parallel numba call.

:func:`simulate_batch` translates every problem with the same code as the
single-problem fast path (:mod:`shoal.sim.engines.scalar`), stacks the per-problem
arrays (initial states, controller and plant parameters, gains, graph
weights, pinning, FDI reports, actuator faults, uncertainty scales) along a
leading batch axis, and runs the sequential kernel ``scalar._k_run`` on every
slice inside one ``numba.njit(parallel=True)`` loop (``prange`` over the
batch).  Each problem therefore gives exactly the result
:func:`shoal.sim.engines.scalar.simulate_fast` gives for it, which equals the numpy
reference path to round-off.

Problems are *grouped by structure*: the stacked arrays need the same number
of agents, controller-state width, number of steps, start time and graph
storage (dense or CSR).  Controller classes and mode flags may differ inside
a group (they are per-problem integer flags of the kernel).  Each group is
one kernel call; problems the compiled kernel does not support fall back to
:func:`shoal.sim.simulate.simulate`, one by one.  A problem with a packet network runs in
the SIMD lanes with the others of its structure (:mod:`shoal.sim.engines.simd_network`,
tried first); one with a network the lanes do not run, or with on-board blocks (current,
sensors, computed FDI), runs on the compiled scalar kernel (``engine="numba"``) by itself,
where it supports the problem (its network and on-board state are per run), else on the
numpy engine; such problems run on a pool of
threads (``n_threads``, default numba's thread count: the kernel releases the GIL).
Results come back in input order.

Reference trajectories are sampled once per distinct :class:`Reference`
object of a group (share one object among the problems of a Monte-Carlo
study); memory for the recorded samples is preallocated for
``n_steps // record_every + 2`` samples per problem only.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from shoal.blocks.contract import plant_spec_of
from shoal.errors import SimulationError
from shoal.sim.engines import blocks, scalar, simd_driver
from shoal.sim.integrators import ExplicitRK, Integrator, rk4
from shoal.sim.onboard import ONBOARD_SCALAR_ONLY
from shoal.sim.problem import FleetProblem, check_lock_onsets
from shoal.sim.result import Result
from shoal.sim.simulate import Engine, simulate

__all__ = ["BatchPlan", "plan_batch", "simulate_batch"]

FloatArray = scalar.FloatArray
IntArray = scalar.IntArray

GroupKey = tuple[int, int, int, float, bool]

#: Why a problem with a communication network is not stacked into the batch kernel.
NETWORK_PER_RUN = "a communication network the SIMD lanes do not run runs per problem on the scalar compiled kernel"


@dataclass
class _Item:
    """One translated problem, ready to be stacked."""

    index: int
    prm: Any
    cf: scalar.Model
    pf: scalar.Model
    graph: scalar.Graphs
    n_steps: int


@dataclass
class BatchPlan:
    """How :func:`simulate_batch` splits a list of problems.

    ``groups``: the indices of the problems run together in one kernel call,
    per structure key ``(n_agents, controller states per agent, n_steps, t0,
    csr)``; ``fallback``: indices run by :func:`simulate` one by one, with
    the reason.
    """

    groups: dict[GroupKey, list[int]] = field(default_factory=dict)
    fallback: dict[int, str] = field(default_factory=dict)
    items: dict[int, _Item] = field(default_factory=dict, repr=False)


def plan_batch(
    problems: Sequence[FleetProblem],
    integrator: Integrator | None = None,
    record_every: int = 1,
    *,
    storage: scalar.Storage = "auto",
) -> BatchPlan:
    """Translate ``problems`` and group them by structure (see :class:`BatchPlan`)."""
    integ = integrator if integrator is not None else rk4(0.01)
    plan = BatchPlan()
    for k, p in enumerate(problems):
        if plant_spec_of(p.plant) is not None:
            why: str | None = "a vehicle model of its own DOF runs in its generated loop, one problem at a time"
        else:
            why = ONBOARD_SCALAR_ONLY if p.has_onboard else scalar._static_reason(p, integ)
        if why is None and p.has_network:
            why = NETWORK_PER_RUN
        tr = None
        if why is None:
            try:
                tr = scalar._translate(p)
            except (AttributeError, TypeError, ValueError) as exc:
                why = f"controller parameters could not be translated: {exc}"
            if tr is None and why is None:
                why = "controller options or parameter shapes are not supported by the compiled kernel"
        if tr is None:
            plan.fallback[k] = why or "not supported"
            continue
        assert isinstance(integ, ExplicitRK)
        prm, cf, pf = tr
        _, n_steps = scalar._steps(p, integ, record_every)
        n = p.plant.fleet.n_agents
        graph = scalar._graph_arrays(prm.graphs, n, storage)
        key: GroupKey = (n, int(prm.n_xc), n_steps, float(p.t0), bool(graph.rp.shape[1] > 0))
        plan.groups.setdefault(key, []).append(k)
        plan.items[k] = _Item(k, prm, cf, pf, graph, n_steps)
    return plan


def _set_threads(n_threads: int | None) -> int | None:
    """Set numba's thread count for this call; returns the previous count (None: unchanged)."""
    if n_threads is None:
        return None
    import numba

    top = int(getattr(numba.config, "NUMBA_NUM_THREADS"))  # noqa: B009
    if not 1 <= n_threads <= top:
        raise SimulationError(f"n_threads must be between 1 and {top} (NUMBA_NUM_THREADS), got {n_threads}")
    prev = int(numba.get_num_threads())
    numba.set_num_threads(int(n_threads))
    return prev


def _workers(n_threads: int | None) -> int:
    """Threads for the problems run one by one: ``n_threads``, else numba's thread count (1 without numba)."""
    if n_threads is not None:
        return int(n_threads)
    if not scalar.numba_available():
        return 1
    import numba

    return int(numba.get_num_threads())


def _run_per_problem(
    problems: Sequence[FleetProblem],
    order: Sequence[int],
    integ: Integrator,
    record_every: int,
    divergence_threshold: float,
    n_threads: int | None,
    out: list[Result | None],
) -> None:
    """Run ``problems[k]`` for k in ``order`` one by one with :func:`simulate` into ``out[k]``.

    Those the compiled scalar engine runs (a network, on-board blocks, a compiled block: its
    kernel releases the GIL) run on a pool of :func:`_workers` threads, one problem per task;
    the others (the numpy engine) in this thread meanwhile.  Each run is independent and
    seeded by its own problem, so the results do not depend on the threads.  An error or
    Ctrl-C cancels the problems not yet started (the running ones finish their run).
    """

    def run(k: int, engine: Engine) -> Result:
        return simulate(problems[k], integrator=integ, record_every=record_every,
                        divergence_threshold=divergence_threshold, engine=engine)  # fmt: skip

    compiled = {k for k in order if blocks.unsupported_reason(problems[k], integ) is None}
    workers = min(_workers(n_threads), len(compiled))
    if workers < 2:
        for k in order:
            out[k] = run(k, "numba" if k in compiled else "auto")
        return
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="shoal-batch")
    try:
        futures = {k: pool.submit(run, k, "numba") for k in order if k in compiled}
        for k in order:
            if k not in futures:
                out[k] = run(k, "auto")
        for k, fut in futures.items():
            out[k] = fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def simulate_batch(
    problems: Sequence[FleetProblem],
    integrator: Integrator | None = None,
    record_every: int = 1,
    divergence_threshold: float = 1e6,
    n_threads: int | None = None,
    *,
    storage: scalar.Storage = "auto",
    stats: dict[str, float] | None = None,
    throughput: bool = True,
    signals: Sequence[str] | None = None,
) -> list[Result]:
    """Simulate many problems; one parallel compiled call per group of equal structure.

    Parameters
    ----------
    problems
        The runs; their order is kept in the returned list.
    integrator, record_every, divergence_threshold
        As in :func:`~shoal.sim.simulate.simulate`, the same for every problem
        (``integrator=None`` means ``rk4(0.01)``).
    n_threads
        numba threads for the parallel loop over the batch (default: numba's
        current setting, normally every core).
    storage
        Graph storage of the per-problem scalar kernel: ``"auto"`` (CSR when the
        average degree is below N/4), ``"dense"`` or ``"csr"`` (which also keeps
        every problem in that kernel). The SIMD kernel always uses CSR patterns.
    stats
        If given, filled with wall times in seconds: ``prepare`` (translation,
        reference sampling, stacking), ``kernel`` (compiled calls, including
        the first call's compilation or cache load), ``results`` (building the
        Result objects), ``fallback`` (problems run by ``simulate``) and
        ``throughput`` (the *number* of problems run by the SIMD kernel of
        :mod:`shoal.sim.engines.simd_driver`, which is tried first for every group
        unless ``storage="csr"`` asks for the per-problem kernel's CSR storage).
    throughput
        ``False`` skips the SIMD kernel (every group runs the sequential
        per-problem kernel ``scalar._k_run``, bit-identical to ``simulate``).
    signals
        For callers that need only some signals (the sweep's metrics): the
        names of the :class:`~shoal.sim.result.Result` arrays to record
        (``"eta"``, ``"nu"``, ``"tau"``, ``"tau_applied"``, ``"z1d"``,
        ``"z1d_dot"``, ``"u"``).  The SIMD kernel then records only these and
        gives the others as read-only NaN placeholders of the same shape (and
        ``tau_applied`` as a read-only view of ``tau``); the other engines
        record everything.  Default (None): every signal, in writable arrays
        of each result's own.

    Returns
    -------
    list of Result
        ``simulate_batch(ps)[k]`` equals ``simulate(ps[k], engine="numpy")`` to
        ~1e-9 relative (the numba fast path's result, to the bit).
    """
    integ = integrator if integrator is not None else rk4(0.01)
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if storage not in ("auto", "dense", "csr"):
        raise SimulationError(f"graph storage must be 'auto', 'dense' or 'csr', got {storage!r}")
    if n_threads is not None and problems and scalar.numba_available():
        import numba

        top = int(getattr(numba.config, "NUMBA_NUM_THREADS"))  # noqa: B009
        if not 1 <= n_threads <= top:
            raise SimulationError(f"n_threads must be between 1 and {top} (NUMBA_NUM_THREADS), got {n_threads}")
    timings = {"prepare": 0.0, "kernel": 0.0, "results": 0.0, "fallback": 0.0}
    t_start = time.perf_counter()
    if isinstance(integ, ExplicitRK) and integ.dt > 0:
        for p in problems:
            check_lock_onsets(p, integ.dt)
    results: list[Result | None] = [None] * len(problems)
    timings["throughput"] = 0.0
    if throughput and storage != "csr" and problems:
        # the SIMD kernel of shoal.sim.engines.simd_driver first, for every problem it supports
        timings["prepare"] += time.perf_counter() - t_start
        _run_throughput(problems, integ, record_every, divergence_threshold, n_threads, results, timings, signals)
        t_start = time.perf_counter()
    rest = [k for k, r in enumerate(results) if r is None]
    sub = [problems[k] for k in rest]
    plan = plan_batch(sub, integ, record_every, storage=storage)
    sub_results: list[Result | None] = [None] * len(sub)
    kernel = None
    if plan.groups:
        try:
            kernel = scalar._build_batch_kernel()
        except ImportError:  # numba present but not importable
            for idx in plan.groups.values():
                for k in idx:
                    plan.fallback[k] = "numba could not be imported"
            plan.groups = {}
    timings["prepare"] += time.perf_counter() - t_start
    if plan.groups:
        assert isinstance(integ, ExplicitRK) and kernel is not None
        prev = _set_threads(n_threads)
        try:
            for key, idx in plan.groups.items():
                _run_group(kernel, sub, plan, key, idx, integ, record_every, divergence_threshold, sub_results, timings)
        finally:
            if prev is not None:
                import numba

                numba.set_num_threads(prev)
    t0 = time.perf_counter()
    _run_per_problem(sub, sorted(plan.fallback), integ, record_every, divergence_threshold, n_threads, sub_results)
    for k, why in plan.fallback.items():
        r = sub_results[k]
        if r is not None:
            r.metadata["engine_reason"] = f"batch: {why}; {r.metadata.get('engine_reason', '')}".rstrip("; ")
    timings["fallback"] += time.perf_counter() - t0
    for k, r in zip(rest, sub_results, strict=True):
        results[k] = r
    if stats is not None:
        stats.update(timings)
    out = [r for r in results if r is not None]
    assert len(out) == len(problems)
    return out


def _run_throughput(
    problems: Sequence[FleetProblem],
    integ: Integrator,
    record_every: int,
    divergence_threshold: float,
    n_threads: int | None,
    results: list[Result | None],
    timings: dict[str, float],
    signals: Sequence[str] | None = None,
) -> None:
    """Run the problems :mod:`shoal.sim.engines.simd_driver` supports there (one call; it groups them itself)."""
    rsig = simd_driver.record_fields(signals)  # a bad name is an error whichever engine runs
    idx = simd_driver.supported_indices(problems, integ)
    if not idx:
        return
    st: dict[str, float] = {}
    out = simd_driver.simulate_many([problems[k] for k in idx], integ, record_every, divergence_threshold, n_threads,
                                   stats=st, check=False,
                                   signals=None if signals is None else [simd_driver.SIGNALS[f] for f in rsig])  # fmt: skip
    if out is None:
        return
    for k, r in zip(idx, out, strict=True):
        r.metadata["engine"] = "simd"
        r.metadata["engine_reason"] = "batch: the SIMD kernel runs every block of the problem"
        results[k] = r
    for name in ("prepare", "kernel", "results"):
        timings[name] += st.get(name, 0.0)
    timings["throughput"] += len(out)


class StackedGroup(NamedTuple):
    """The kernel records of the problems of one structure, stacked along a leading batch axis.

    ``idx``: the problems (indices into the caller's list) in batch order; ``X0`` (B, N, nx);
    ``stepper`` shared (its ``is_event`` and ``cmd`` per problem); ``ref_idx`` (B,): each
    problem's slot in ``lead`` (one per distinct reference); ``law``, ``mc``, ``mp``, ``fdi``,
    ``act``: the records of :mod:`~shoal.sim.engines.scalar` with a batch axis on every array;
    ``times`` the step grid; ``snapped`` each problem's events moved onto it.
    """

    idx: list[int]
    X0: Any
    stepper: scalar.Stepper
    ref_idx: Any
    lead: scalar.LeaderSamples
    law: scalar.Laws
    mc: scalar.Model
    mp: scalar.Model
    fdi: scalar.Reports
    act: scalar.Actuators
    times: Any
    snapped: list[list[str]]


def stack_group(
    problems: Sequence[FleetProblem],
    plan: BatchPlan,
    key: GroupKey,
    idx: list[int],
    integ: ExplicitRK,
    record_every: int,
    divergence_threshold: float,
) -> StackedGroup | None:
    """Stack the problems ``idx`` of one structure (None if none is left: see ``plan.fallback``)."""
    n, n_xc, n_steps, t0, _ = key
    h = float(integ.dt)
    a_tab, b_tab, c, c_sw, left = scalar._tableau(integ)
    times = np.asarray(t0 + h * np.arange(n_steps + 1), dtype=np.float64)
    items = [plan.items[k] for k in idx]

    # reference samples once per distinct reference object
    samples, ref_idx = scalar._per_distinct_reference(
        [problems[k] for k in idx], lambda ref: scalar._reference_samples(ref, times, c, h)
    )
    lead = scalar.LeaderSamples(*(np.stack([s[j] for s in samples]) for j in range(6)))

    X0s, events, snapped_all, keep = [], [], [], []
    for b, k in enumerate(idx):
        X0 = scalar._initial_state(problems[k], n_xc, lead.LP[ref_idx[b], 0], lead.LV[ref_idx[b], 0])
        if X0 is None:
            plan.fallback[k] = "controller initial state has an unexpected shape"
            continue
        ev, snapped = scalar._events(problems[k], h, n_steps)
        X0s.append(X0)
        events.append(ev)
        snapped_all.append(snapped)
        keep.append(b)
    if not keep:
        return None
    items = [items[b] for b in keep]
    idx = [idx[b] for b in keep]
    ref_idx = np.ascontiguousarray(ref_idx[keep])
    B = len(idx)
    has_act = any(it.prm.ipar[scalar._I_ACT] != scalar.ACT_NONE for it in items)
    is_event = np.stack(events) if has_act else np.zeros((B, 1), dtype=np.int64)

    def stack(get: Any) -> Any:
        return np.ascontiguousarray(np.stack([get(it) for it in items]))

    def stack_fields(cls: Any, get: Any) -> Any:
        """The record ``cls`` whose every field stacks that field of ``get(item)`` over the items."""
        return cls(*(stack(lambda it, f=f: getattr(get(it), f)) for f in cls._fields))

    fdi = stack_fields(scalar.Reports, lambda it: scalar._reports(it.prm))
    # fault tables padded with rows that never match an agent (agent -1, LOE, never starting)
    pad_int = np.zeros(scalar._N_FINT, dtype=np.int64)
    pad_int[scalar._FI_AGENT] = -1
    nf = max(1, max(it.prm.fint.shape[0] for it in items))
    fint = np.tile(pad_int, (B, nf, 1))
    ffl = np.zeros((B, nf, scalar._N_FFL))
    ffl[:, :, scalar._FF_ONSET] = np.inf
    for b, it in enumerate(items):
        m = it.prm.fint.shape[0]
        fint[b, :m] = it.prm.fint
        ffl[b, :m] = it.prm.ffl
    act = scalar.Actuators(stack(lambda it: it.prm.lim_lo), stack(lambda it: it.prm.lim_hi),
                           stack(lambda it: it.prm.held.copy()), fint, ffl)  # fmt: skip
    mc = stack_fields(scalar.Model, lambda it: it.cf)
    mp = stack_fields(scalar.Model, lambda it: it.pf)
    nnz = max(it.graph.ci.shape[1] for it in items)
    ci = np.zeros((B, scalar._N_GRAPH_SLOTS, nnz), dtype=np.int64)
    cv = np.zeros((B, scalar._N_GRAPH_SLOTS, nnz))
    for b, it in enumerate(items):
        m = it.graph.ci.shape[1]
        ci[b, :, :m] = it.graph.ci
        cv[b, :, :m] = it.graph.cv
    graphs = scalar.Graphs(stack(lambda it: it.graph.lap), stack(lambda it: it.graph.pin), stack(lambda it: it.graph.rp), ci, cv)
    law = scalar.Laws._make([*(stack(lambda it, f=f: getattr(it.prm, f)) for f in scalar.Laws._fields[:-1]), graphs])
    X0 = np.ascontiguousarray(np.stack(X0s))
    stepper = scalar.Stepper(times, h, a_tab, b_tab, c_sw, float(left), is_event, int(record_every), float(divergence_threshold),
                             scalar.Window(-1, n_steps, np.zeros((n, scalar.DOF)), 0))  # fmt: skip
    return StackedGroup(idx, X0, stepper, ref_idx, lead, law, mc, mp, fdi, act, times, snapped_all)


def _run_group(
    kernel: Any,
    problems: Sequence[FleetProblem],
    plan: BatchPlan,
    key: GroupKey,
    idx: list[int],
    integ: ExplicitRK,
    record_every: int,
    divergence_threshold: float,
    results: list[Result | None],
    timings: dict[str, float],
) -> None:
    """Stack the problems ``idx`` of one structure, run the batch kernel, fill ``results``."""
    t_prep = time.perf_counter()
    g = stack_group(problems, plan, key, idx, integ, record_every, divergence_threshold)
    if g is None:
        timings["prepare"] += time.perf_counter() - t_prep
        return
    idx, X0, stepper, ref_idx, lead, law, mc, mp, fdi, act, times, snapped_all = g
    B = len(idx)
    rec = scalar._records(key[2], record_every, key[0], (B,))
    outcome = np.zeros((B, 2), dtype=np.int64)  # (records written, diverged step or -1) per problem
    timings["prepare"] += time.perf_counter() - t_prep

    import numba

    n_chunks = min(B, 4 * int(numba.get_num_threads()))
    t_k = time.perf_counter()
    with simd_driver.KERNEL_LOCK:  # one parallel kernel call at a time (a sweep prepares its next chunk meanwhile)
        kernel(X0, stepper, ref_idx, lead, law, mc, mp, fdi, act, rec, outcome, int(n_chunks))
    timings["kernel"] += time.perf_counter() - t_k

    t_r = time.perf_counter()
    for b, k in enumerate(idx):
        results[k] = scalar._make_result(
            problems[k],
            integ,
            record_every,
            divergence_threshold,
            times,
            snapped_all[b],
            int(outcome[b, 0]),
            int(outcome[b, 1]),
            tuple(r[b] for r in rec),
        )
        results[k].metadata["engine"] = "numba"  # type: ignore[union-attr]
        results[k].metadata["engine_reason"] = "batch: the parallel scalar kernel, problems of one structure"  # type: ignore[union-attr]
    timings["results"] += time.perf_counter() - t_r
