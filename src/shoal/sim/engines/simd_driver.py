"""The SIMD engine: DSC fleets, healthy or with actuator faults and fault-tolerant control, with the batch
(or the agents) in vector lanes.

:func:`simulate_many` runs B problems of the same structure (agents, steps,
start time, scheme options, whether the controller's model is the plant's) in
*one* compiled time loop, the kernel of :mod:`shoal.sim.engines.simd`, whose
arrays are packed in rows of :data:`~shoal.sim.engines.simd.LW` (8) lanes; this
module checks support, lays the problems out and assembles the results.  Two
layouts (:class:`_Layout`): ``"lanes"`` puts one problem in each lane (groups
of at least :data:`MIN_BATCH` problems of at most :data:`LANES_MAX_AGENTS`
agents; row i is agent i; graph coupling between rows, one CSR pattern for the
group, so cost is linear in the edges), ``"slots"`` puts every agent of a
problem in a lane of its own (single runs, small groups, large fleets; coupling
by gathers between lanes, ELL slots per row).  Per row and RK stage the kernel
runs the disagreement start, one loop per graph neighbour, the consensus rate
(which also starts the derivative's disagreement), the neighbour loops again,
the rate's derivative, the sin/cos loop, and one fused loop for the DSC law,
the plant and the rk4 stage sums.  ``sin``/``cos`` are an inlined polynomial
(Cody-Waite reduction by pi/2, cephes minimax coefficients, ~1 ulp), because
calls into libm cannot be vectorised; the kernel is compiled with numba's
``noalias`` flag so that no runtime alias checks are needed; the driver's threads
(numba's thread count) take equal ranges of chunks (8 problems, or a few slots
problems) each.

Exact model cancellation.  When a problem's controller model (M, C, D) is the
plant's, the plant's ``M^-1 (tau - C(nu) nu - D(nu) nu)`` is the law's
body-frame command ``[ab0, ab1, u2]`` exactly, so the stage loop uses it and
evaluates tau, C and D only where tau is recorded.  The result differs from
evaluating tau and inverting it by rounding only (~1e-13); the model match is
part of the group key, so a problem's numbers do not depend on its batch mates.

Supported (:func:`supports_many`), by the feature each block declares (its
:class:`~shoal.blocks.contract.KernelRecord`; never by its class): ``"law.consensus_dsc"``
(``scheme`` ``"semi_desired"`` or ``"centralized"``, ``second_derivative``
``"analytic"`` or ``"zero"``, ``norm`` ``"vector"`` or ``"component"``, any
``initial``), ``"law.decentralized_dsc"``; ``"uncertainty.none"`` /
``"uncertainty.thesis"`` (both frames) as the plant uncertainty and as the controller's
bound; ``"vehicle.fossen3"`` models with linear and quadratic
damping; any graph and fleet size; the classical ``rk4`` tableau; ``"actuators.faulty"`` stages
(``"fault.loe"``, ``"fault.float"``, ``"fault.lock"``, ``"fault.hard_over"``, body or earth frame,
limits) and ``"ftc.dsc"`` wrappers of those laws with an ``"fdi.reports"`` FDI model (per agent or
stacked), at most one loss-of-effectiveness onset and one float / lock / hard-over fault per
actuator (:func:`_faults_reason`; a fault array per lane, :func:`_fault_params`, and masks in the
kernel; faulty problems are a group of their own and run in the ``"lanes"`` layout); the packet
mode of ``"network.acoustic"`` (:mod:`shoal.sim.engines.simd_network`: one problem per lane, the
group key holding what the lanes share; :func:`_network_reason` says what it refuses); the constant,
sheared and Gauss-Markov currents, known or not (:mod:`shoal.sim.engines.simd_current`: a field per
agent, a Gauss-Markov series one problem per lane).  Not here: a time-varying effectiveness, the
computed FDI, sensors, the network's continuous-delay mode, proximity graphs and schedules of graphs
(those run in :mod:`shoal.sim.engines.scalar`).
Every per-problem parameter may differ across the batch (gains, models,
graphs, offsets, uncertainty scales and frames).  Stepped runs (the step function's batches) use
the same layout and kernel through :mod:`shoal.sim.engines.simd_steps`.

Accuracy.  The kernel is compiled with the fast-math flags ``contract``
(FMA), ``arcp``, ``nsz`` and ``afn`` -- not ``fastmath=True``: ``nnan``/``ninf``
would let LLVM delete the NaN test of the divergence check, and ``reassoc``
would fold the three-part range reduction of the polynomial ``sin``/``cos``.
Results agree with ``simulate(p, engine="numpy")`` to about 1e-12 relative on
100 s runs (tested to rtol = atol = 1e-9 in ``tests/test_throughput.py``); they
are not bit-identical to it, but they are the same to the bit whatever the
layout, chunking or thread count.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, declared_record, kernel_record_of
from shoal.graphs.graph import CommGraph
from shoal.models.fossen3 import DOF
from shoal.sim.engines import scalar_network, scalar_prepare, scalar_translate, simd_current, simd_network
from shoal.sim.engines.kernel_tables import (
    _F_DELTA1,
    _F_DELTA2,
    _FF_EFF,
    _FF_ONSET,
    _FI_ACT,
    _FI_AGENT,
    _FI_KIND,
    _FI_MAX,
    _I_ACT,
    _I_FTC,
    ACT_EARTH,
    CTRL_CONSENSUS,
    CTRL_DECENTRALIZED,
    FAULT_FLOAT,
    FAULT_LOCK,
    FAULT_LOE,
    FTC_PER_AGENT,
    FTC_STACKED,
    SECOND_ANALYTIC,
    SECOND_ZERO,
)
from shoal.sim.engines.layout import COL_XC
from shoal.sim.engines.simd import (
    _ALPHA,
    _BETA,
    _BSC,
    _CUX,
    _CUY,
    _FAE,
    _FD1,
    _FD2,
    _FDET,
    _FE,
    _FH0,
    _FHI,
    _FHO,
    _FLK,
    _FLO,
    _FLON,
    _FOK,
    _FOON,
    _FPA,
    _FST,
    _FVS,
    _IE2,
    _LAM1,
    _LAM2,
    _LDIAG,
    _MC,
    _MP,
    _MPI,
    _PIN,
    _SIG,
    _SM,
    _USC,
    _XI1,
    _XI2,
    KIND_FLOAT,
    KIND_HARD_OVER,
    KIND_LOCK,
    LW,
    NF,
    NPAR,
)
from shoal.sim.engines.simd import build as _build
from shoal.sim.integrators import ExplicitRK, Integrator, rk4
from shoal.sim.problem import FleetProblem
from shoal.sim.result import Result, divergence_message

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class GroupKey(NamedTuple):
    """What the problems of one kernel call share (:func:`_group_key`): agents, steps, start time, controller,
    second derivative, vector norm, whether the models match, whether faulty, the network's structure (None:
    :func:`shoal.sim.engines.simd_network.structure_key`) and the current's (:func:`simd_current.current_key`)."""

    n: int
    n_steps: int
    t0: float
    ctrl: int
    second: int
    vec: int
    same: int
    faulty: int
    net: Any
    current: simd_current.CurrentKey


__all__ = [
    "LANES_MAX_AGENTS",
    "LW",
    "MIN_BATCH",
    "SIGNALS",
    "simulate_many",
    "supported_indices",
    "supports_many",
    "unsupported_reason_many",
]

#: Smallest group laid out one problem per lane (``"lanes"``); smaller groups, single runs
#: included, put every agent in a lane of its own (``"slots"``; a problem takes whole rows of LW).
MIN_BATCH = 8
#: Largest fleet laid out one problem per lane: a lanes chunk holds every agent of 8 problems
#: (about 7.5 kB per agent), and beyond ~500 agents it no longer fits the L2 cache, so larger
#: fleets run agents-in-lanes whatever the group size (measured: N = 300 lanes 77 vs slots 118 ns
#: per agent-step, N = 1000 lanes 190 vs slots 118).
LANES_MAX_AGENTS = 500
#: Rows (of LW agents) per ``"slots"`` chunk at most, so that a chunk's state stays in L2.
SLOT_ROWS = 256

_RK4 = rk4(0.01)

#: The recorded signals of a :class:`~shoal.sim.result.Result`, in the kernel's field order (3 fields each);
#: ``tau_applied`` is recorded by faulty groups only (a healthy group's is ``tau``: no actuator stage).
SIGNALS = ("eta", "nu", "tau", "z1d", "z1d_dot", "u", "tau_applied")
#: The index of ``tau_applied`` in :data:`SIGNALS`, and of ``tau`` (what a healthy group delivers).
_TAU_APPLIED, _TAU = SIGNALS.index("tau_applied"), SIGNALS.index("tau")


# ---------------------------------------------------------------- support checks
def _is_rk4(integ: object) -> bool:
    return isinstance(integ, ExplicitRK) and integ.a == _RK4.a and integ.b == _RK4.b and integ.c == _RK4.c


#: The laws this kernel implements, by the feature their block declares.
_CONSENSUS, _DECENTRALIZED = "law.consensus_dsc", "law.decentralized_dsc"
#: The uncertainty models it evaluates (as the plant's uncertainty and as the law's bound).
_UNCERTAINTIES = ("uncertainty.none", "uncertainty.thesis")


class _Records(NamedTuple):
    """What the kernel reads of one problem: the records of its law (the base law of a fault-tolerant
    wrapper), the law's vehicle model and bound, the plant's vehicle model and uncertainty, the
    fault-tolerant wrapper and the actuator stage (None: none) (:func:`shoal.blocks.contract.declared_record`)."""

    law: KernelRecord
    vehicle: KernelRecord
    bound: KernelRecord
    plant_vehicle: KernelRecord
    plant_uncertainty: KernelRecord
    ftc: KernelRecord | None
    actuators: KernelRecord | None


def _records(p: FleetProblem, memo: dict[Any, Any]) -> _Records | None:
    """The records of ``p`` (memoised by controller, plant and actuator object), or None if its law is not one
    of this kernel's."""
    act = getattr(p, "actuator", None)
    key = ("records", id(p.controller), id(p.plant), id(act))
    if key not in memo:
        law, ftc = scalar_translate.law_records(p.controller)
        if law.feature not in (_CONSENSUS, _DECENTRALIZED):
            memo[key] = None
        else:
            memo[key] = _Records(law, law.value("vehicle"), law.value("bound"), declared_record(p.plant.fleet),
                                 declared_record(p.plant.uncertainty), ftc,
                                 None if act is None else declared_record(act))  # fmt: skip
    rec: _Records | None = memo[key]
    return rec


def _unc_ok(rec: KernelRecord) -> bool:
    return rec.feature in _UNCERTAINTIES and rec.values.get("frame", "") in ("earth_acceleration", "body_force")


def _fleet_ok(fl: KernelRecord, n: int) -> bool:
    """A ``"vehicle.fossen3"`` record of n agents whose M and M^-1 have the xz-symmetry zeros the kernel skips."""
    if fl.feature != "vehicle.fossen3" or fl.value("n_agents") != n:
        return False
    rows, cols = (0, 0, 1, 2), (1, 2, 0, 0)  # the entries the kernel takes as zero
    return not (fl.value("M")[:, rows, cols].any() or fl.value("M_inv")[:, rows, cols].any())


def _fleet_ok_memo(fl: KernelRecord, n: int, memo: dict[Any, Any]) -> bool:
    """:func:`_fleet_ok`, once per vehicle model (by its mass matrices' object: the records are new each time)."""
    key = ("fleet_ok", id(fl.values.get("M")))
    if key not in memo:
        memo[key] = _fleet_ok(fl, n)
    return bool(memo[key])


def _fits(x: object, shape: tuple[int, ...]) -> bool:
    """True if ``x`` (a number or array of numbers) broadcasts to ``shape`` (a cheap test:
    ``np.broadcast_to`` costs ~8 µs a call, and a batch makes several per problem)."""
    try:
        s = np.shape(np.asarray(x, dtype=float))
    except (TypeError, ValueError):
        return False
    return len(s) <= len(shape) and all(a in (1, b) for a, b in zip(s[::-1], shape[::-1], strict=False))


def _problem_reason(p: FleetProblem, memo: dict[Any, Any] | None = None) -> str | None:
    """Why the kernel cannot run problem ``p`` (None: it can); ``memo`` caches the checks by object
    (controller and plant, and fleets), so problems that share them are checked once."""
    if p.has_onboard and (why := simd_current.onboard_reason(p)) is not None:
        return why
    memo = {} if memo is None else memo
    key = ("problem", id(p.controller), id(p.plant), id(getattr(p, "actuator", None)))
    if key not in memo:
        try:
            memo[key] = _controller_reason(p, memo) or _faults_reason(p, memo)
        except KeyError as exc:  # a record that lacks a value its feature needs (the message names the block)
            memo[key] = f"controller parameters could not be translated: {exc.args[0] if exc.args else exc}"
    if memo[key] is None and p.has_network:
        return _network_reason(p, memo)
    return memo[key]


def _network_reason(p: FleetProblem, memo: dict[Any, Any]) -> str | None:
    """Why the lanes cannot run the network of ``p`` (None: they can): what the scalar kernel refuses, and
    what :func:`shoal.sim.engines.simd_network.lane_reason` names; a fleet past :data:`LANES_MAX_AGENTS`."""
    key = ("network", id(p.network))
    if key not in memo:
        why = scalar_network.unsupported_reason(p.network)
        if why is None:
            v = kernel_record_of(p.network).values  # type: ignore[union-attr]
            why = (simd_network.CONTINUOUS_REASON if v["continuous"]
                   else simd_network.PROXIMITY_REASON if math.isfinite(v["proximity_range"])
                   else simd_network.SCHEDULE_REASON if len(v["topology"]) > 0
                   else None)  # fmt: skip
        memo[key] = why
    if memo[key] is None and p.plant.fleet.n_agents > LANES_MAX_AGENTS:
        return f"the SIMD lanes run networks of fleets of at most {LANES_MAX_AGENTS} agents (the scalar kernel runs larger)"
    return memo[key]


def _network_tables(p: FleetProblem, h: float, memo: dict[Any, Any]) -> scalar_network.NetworkTables | None:
    """The scalar kernel's network tables of ``p`` for the channels its consensus generator exchanges (None:
    no network, or a controller that exchanges nothing); memoised by network, graph and channels."""
    if not p.has_network:
        return None
    rec = _records(p, memo)
    assert rec is not None
    if rec.law.feature != _CONSENSUS:
        return None
    graph = rec.law.value("graph")
    graphs = [graph, graph] if rec.law.value("second_derivative") == "analytic" else [graph]
    key = ("net-tables", id(p.network), id(graph), len(graphs), h, float(p.t0))
    if key not in memo:
        # networks that differ in their seed only (a Monte-Carlo's draws) share the tables, but for the draws' prefixes
        values = kernel_record_of(p.network).values  # type: ignore[union-attr]
        content = ("net-content", repr({k: v for k, v in values.items() if k != "seed"}), id(graph), len(graphs), h,
                   float(p.t0))  # fmt: skip
        if content not in memo:
            memo[content] = scalar_network.network_tables(p.network, graphs, h, float(p.t0))
        memo[key] = simd_network.reseeded(memo[content], int(values["seed"]))
    return memo[key]


def _controller_reason(p: FleetProblem, memo: dict[Any, Any]) -> str | None:
    n = p.plant.fleet.n_agents
    rec = _records(p, memo)
    if rec is None:
        return scalar_translate.feature_reason(declared_record(p.controller), (_CONSENSUS, _DECENTRALIZED), "controller")
    law = rec.law
    if law.feature == _CONSENSUS:
        if law.value("second_derivative") not in ("analytic", "zero"):
            return f"second_derivative {law.value('second_derivative')!r} is not supported by the throughput kernel"
        if law.value("norm") not in ("vector", "component"):
            return "consensus norm not supported"
        graph = law.value("graph")
        if not isinstance(graph, CommGraph) or graph.n_agents != n:
            return "graph does not match the fleet"
        if not _fits(law.value("sigma"), (n, DOF)):
            return "sigma shape"
    elif not (_fits(law.value("beta"), (n,)) and _fits(law.value("alpha"), (n,))):
        return "beta/alpha shape"
    if not (_unc_ok(rec.plant_uncertainty) and _unc_ok(rec.bound)):
        return "only the uncertainty features uncertainty.none and uncertainty.thesis are supported by the throughput kernel"
    if not all(_fleet_ok_memo(fl, n, memo) for fl in (rec.vehicle, rec.plant_vehicle)):
        return "vehicle models do not have the xz-symmetric mass-matrix pattern"
    if not (_fits(law.value("lambda1"), (n, DOF)) and _fits(law.value("lambda2"), (n, DOF))):
        return "gain shapes"
    return None


def _faults_reason(p: FleetProblem, memo: dict[Any, Any]) -> str | None:
    """Why the kernel cannot run the fault-tolerant wrapper or the actuator stage of ``p`` (None: it can, or
    there are none): what the scalar kernel refuses, and more than one loss-of-effectiveness onset, or more
    than one float / lock-in-place / hard-over fault, on one actuator (the lanes hold one of each per DOF)."""
    rec = _records(p, memo)
    assert rec is not None
    if rec.ftc is None and rec.actuators is None:
        return None
    why = scalar_translate._fault_reason(p)
    if why is not None:
        return why
    prm = _translated_faults(p, memo)
    if prm is None:
        return "actuator stage options are not supported by the throughput kernel"
    loe: dict[tuple[int, int], float] = {}
    forced: set[tuple[int, int]] = set()
    for j in range(prm.fint.shape[0]):
        i, kind, onset = int(prm.fint[j, _FI_AGENT]), int(prm.fint[j, _FI_KIND]), float(prm.ffl[j, _FF_ONSET])
        for d in np.flatnonzero(prm.fint[j, _FI_ACT : _FI_ACT + DOF]):
            where = (i, int(d))
            if kind == FAULT_LOE and loe.setdefault(where, onset) != onset:
                return (f"agent {i + 1}: loss-of-effectiveness faults with different onsets on one actuator "
                        "(the throughput kernel holds one onset per actuator)")  # fmt: skip
            if kind != FAULT_LOE and where in forced:
                return (f"agent {i + 1}: two float / lock-in-place / hard-over faults on one actuator "
                        "(the throughput kernel holds one per actuator)")  # fmt: skip
            if kind != FAULT_LOE:
                forced.add(where)
    return None


def _translated_faults(p: FleetProblem, memo: dict[Any, Any]) -> Any:
    """The scalar kernel's translation of the fault-tolerant and actuator parts of ``p`` (its ``_Params``;
    memoised by controller and actuator object), or None if it does not translate."""
    key = ("faults", id(p.controller), id(getattr(p, "actuator", None)))
    if key not in memo:
        prm = scalar_translate._Params(p.plant.fleet.n_agents)
        memo[key] = prm if scalar_translate._translate_faults(p, prm) else None
    return memo[key]


def _fault_params(p: FleetProblem, n: int, memo: dict[Any, Any]) -> FloatArray:
    """One faulty problem's fault array as an ``(n, NF)`` matrix (agent, field; :data:`shoal.sim.engines.simd.NF`):
    the FDI's reports, the compensation's mode and gains, the actuator frame, limits, held values and faults."""
    prm = _translated_faults(p, memo)
    assert prm is not None
    out = np.zeros((n, NF))
    out[:, _FDET], out[:, _FVS] = prm.det_at, prm.vsig
    ftc = int(prm.ipar[_I_FTC])
    out[:, _FPA], out[:, _FST] = float(ftc == FTC_PER_AGENT), float(ftc == FTC_STACKED)
    out[:, _FD1], out[:, _FD2] = prm.fpar[_F_DELTA1], prm.fpar[_F_DELTA2]
    out[:, _FAE] = float(int(prm.ipar[_I_ACT]) == ACT_EARTH)
    out[:, _FLON : _FLON + DOF], out[:, _FOON : _FOON + DOF] = np.inf, np.inf
    out[:, _FLK : _FLK + DOF] = 1.0
    out[:, _FLO : _FLO + DOF], out[:, _FHI : _FHI + DOF] = prm.lim_lo, prm.lim_hi
    out[:, _FH0 : _FH0 + DOF] = prm.held
    kinds = {FAULT_FLOAT: KIND_FLOAT, FAULT_LOCK: KIND_LOCK}
    for j in range(prm.fint.shape[0]):
        i, kind, onset = int(prm.fint[j, _FI_AGENT]), int(prm.fint[j, _FI_KIND]), float(prm.ffl[j, _FF_ONSET])
        for d in np.flatnonzero(prm.fint[j, _FI_ACT : _FI_ACT + DOF]):
            if kind == FAULT_LOE:  # the product of the LOE faults of the DOF (one onset), in the order of the faults
                out[i, _FLON + d] = onset
                out[i, _FLK + d] *= prm.ffl[j, _FF_EFF]
                continue
            out[i, _FOON + d] = onset
            out[i, _FOK + d] = kinds.get(kind, KIND_HARD_OVER)
            out[i, _FHO + d] = prm.lim_hi[i, d] if prm.fint[j, _FI_MAX] != 0 else prm.lim_lo[i, d]
    return out


def unsupported_reason_many(problems: Sequence[FleetProblem], integrator: Integrator | None = None) -> str | None:
    """Why :func:`simulate_many` cannot run ``problems`` with ``integrator``, or None if it can."""
    if not scalar_translate.numba_available():
        return "numba is not installed"
    integ = integrator if integrator is not None else _RK4
    if not _is_rk4(integ):
        return "the throughput kernel runs the classical rk4 tableau only"
    memo: dict[Any, Any] = {}
    for k, p in enumerate(problems):
        why = _problem_reason(p, memo)
        if why is not None:
            return f"problem {k}: {why}"
    return None


def supported_indices(problems: Sequence[FleetProblem], integrator: Integrator | None = None) -> list[int]:
    """Indices of the problems :func:`simulate_many` can run (all with ``integrator``)."""
    if unsupported_reason_many([], integrator) is not None:
        return []
    memo: dict[Any, Any] = {}
    out = []
    for k, p in enumerate(problems):
        try:
            if _problem_reason(p, memo) is None:
                out.append(k)
        except (AttributeError, TypeError, ValueError):
            continue
    return out


def supports_many(problems: Sequence[FleetProblem], integrator: Integrator | None = None) -> bool:
    """True if :func:`simulate_many` can run every problem of ``problems`` with ``integrator``."""
    try:
        return unsupported_reason_many(problems, integrator) is None
    except (AttributeError, TypeError, ValueError):
        return False


# ---------------------------------------------------------------- driver
def _mass5(M: FloatArray) -> FloatArray:
    """(N, 5): M[0,0], M[1,1], M[1,2], M[2,1], M[2,2] of (N, 3, 3) xz-symmetric matrices."""
    return M[:, (0, 1, 1, 2, 2), (0, 1, 2, 1, 2)]


def _models_match(fc: KernelRecord, fp: KernelRecord) -> bool:
    """True if the controller's vehicle model ``fc`` is the plant's ``fp`` (M, D, quadratic damping)."""
    return fc.value("M") is fp.value("M") or bool(
        np.array_equal(fc.value("M"), fp.value("M"))
        and np.array_equal(fc.value("D"), fp.value("D"))
        and np.array_equal(fc.value("quadratic"), fp.value("quadratic"))
    )


def _group_key(p: FleetProblem, n_steps: int, memo: dict[Any, Any] | None = None, h: float = 0.01) -> GroupKey:
    """(agents, steps, t0, controller, second derivative, vector norm, models match, faulty, network): problems
    with the same key run in one kernel call.  The model match and whether the problem has a fault-tolerant
    wrapper or an actuator stage are part of it so that a problem's numbers never depend on which other
    problems share its batch (they select the exact cancellation, and the faulty path); so is the structure
    of the network its lanes share (``h``: the step, which sizes the network's buffers)."""
    memo = {} if memo is None else memo
    rec = _records(p, memo)
    assert rec is not None
    law = rec.law
    fkey = ("match", id(rec.vehicle.value("M")), id(rec.plant_vehicle.value("M")))
    if fkey not in memo:
        memo[fkey] = _models_match(rec.vehicle, rec.plant_vehicle)
    same = int(memo[fkey])
    faulty = int(rec.ftc is not None or rec.actuators is not None)
    cur = simd_current.current_key(p)
    if law.feature == _CONSENSUS:
        second = SECOND_ANALYTIC if law.value("second_derivative") == "analytic" else SECOND_ZERO
        tables = _network_tables(p, h, memo)
        net = None if tables is None else simd_network.structure_key(tables)
        return GroupKey(p.plant.fleet.n_agents, n_steps, float(p.t0), CTRL_CONSENSUS, second,
                        int(law.value("norm") == "vector"), same, faulty, net, cur)  # fmt: skip
    return GroupKey(p.plant.fleet.n_agents, n_steps, float(p.t0), CTRL_DECENTRALIZED, SECOND_ANALYTIC, 1, same, faulty,
                    None, cur)  # fmt: skip


def _unc(rec: KernelRecord) -> tuple[float, float]:
    """(bound scale |s|, value scale s) of an ``"uncertainty.thesis"`` record (0, 0: ``"uncertainty.none"``)."""
    if rec.feature == "uncertainty.thesis":
        return abs(float(rec.value("scale"))), float(rec.value("scale"))
    return 0.0, 0.0


#: One compiled kernel call at a time in this process: this engine's, and the scalar engine's
#: parallel batch kernel (:func:`shoal.sim.batch.simulate_batch` takes it too).  Each uses every
#: core, so a second thread (the sweep's next chunk) prepares its problems or builds its results
#: meanwhile and waits here only for its kernel call; two calls at once would only share the cores
#: (and numba's default threading layer runs one parallel region at a time).
KERNEL_LOCK = threading.Lock()


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def simulate_many(
    problems: Sequence[FleetProblem],
    integrator: Integrator | None = None,
    record_every: int = 1,
    divergence_threshold: float = 1e6,
    n_threads: int | None = None,
    *,
    chunk: int | None = None,
    stats: dict[str, float] | None = None,
    check: bool = True,
    signals: Sequence[str] | None = None,
) -> list[Result] | None:
    """Run ``problems`` in the SIMD kernel; ``None`` if any of them is not supported.

    Parameters are those of :func:`shoal.sim.batch.simulate_batch`.  Problems are
    grouped by (agents, steps, start time, scheme options, whether the controller's
    model is the plant's), one kernel call per group; results come back in input order.  A group of at least
    :data:`MIN_BATCH` problems of at most :data:`LANES_MAX_AGENTS` agents runs one
    problem per lane, any other group (a single run included) one agent per lane
    (:class:`_Layout`); the numbers are the same either way.  ``chunk`` is the
    number of lanes per thread task of the slots layout (default: a thread's share
    of the group, at most :data:`SLOT_ROWS` rows; the lanes layout always hands out
    :data:`LW` problems per task); ``stats`` gets wall times ``prepare``,
    ``kernel`` (including the first compilation or cache load) and ``results``.
    ``check=False`` skips the support check for callers that made it
    (:func:`supported_indices`).  ``signals`` (names of :data:`SIGNALS`, or
    ``"tau_applied"`` for ``tau``): record only these, for callers that need no
    more (the sweep's metrics); the other signals of the results are read-only
    NaN placeholders of the same shape (:func:`record_fields`) and ``tau_applied``
    a read-only view of ``tau``.  Default (None): every signal, every array
    writable and its own (``tau_applied`` a copy of ``tau``).
    """
    from shoal.errors import SimulationError

    integ = integrator if integrator is not None else _RK4
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if not problems or (check and not supports_many(problems, integ)):
        return None
    assert isinstance(integ, ExplicitRK)
    try:
        kernel = _build()
    except ImportError:
        return None
    rsig = record_fields(signals)
    timings = {"prepare": 0.0, "kernel": 0.0, "results": 0.0}
    groups: dict[GroupKey, list[int]] = {}
    memo: dict[Any, Any] = {}
    for k, p in enumerate(problems):
        _, n_steps = scalar_prepare._steps(p, integ, record_every)
        groups.setdefault(_group_key(p, n_steps, memo, float(integ.dt)), []).append(k)
    results: list[Result | None] = [None] * len(problems)
    prev = None
    if n_threads is not None:
        import numba

        prev = int(numba.get_num_threads())
        numba.set_num_threads(int(n_threads))
    try:
        for key, idx in groups.items():
            ok = _run_group(kernel, problems, key, idx, integ, record_every, divergence_threshold, chunk, results, timings,
                            rsig=rsig, lean=signals is not None, memo=memo)  # fmt: skip
            if not ok:
                return None
    finally:
        if prev is not None:
            import numba

            numba.set_num_threads(prev)
    if stats is not None:
        stats.update(timings)
    out = [r for r in results if r is not None]
    return out if len(out) == len(problems) else None


def record_fields(signals: Sequence[str] | None) -> IntArray:
    """The kernel's signal numbers (indices into :data:`SIGNALS`) to record for ``signals`` (None: all), ascending.

    Examples
    --------
    >>> record_fields(["u", "eta", "tau_applied"]).tolist()
    [0, 5, 6]
    """
    from shoal.errors import SimulationError

    if signals is None:
        return np.arange(len(SIGNALS), dtype=np.int64)
    names = list(signals)
    bad = [s for s in names if s not in SIGNALS]
    if bad:
        raise SimulationError(f"signals: unknown signal {bad[0]!r}; the recorded signals are {', '.join(SIGNALS)}")
    return np.array(sorted({SIGNALS.index(s) for s in names}), dtype=np.int64)


def _not_recorded(m: int, n: int) -> FloatArray:
    """The placeholder of a signal left out by ``signals``: ``(m, n, 3)`` NaN, read-only, no memory."""
    return np.broadcast_to(np.float64(np.nan), (m, n, DOF))


def _read_only(x: FloatArray) -> FloatArray:
    """A read-only view of ``x``: the ``tau_applied`` of a ``signals=`` recording shares ``tau``'s memory
    (this engine has no actuator stage); a full recording gives a writable copy, like the other engines."""
    v = x.view()
    v.flags.writeable = False
    return v


def _fleet_blocks(fc: KernelRecord, fp: KernelRecord, n: int) -> FloatArray:
    """(n, NPAR) matrix holding the model blocks of the controller's and the plant's vehicle records ``fc``, ``fp``."""
    out = np.zeros((n, NPAR))
    for off, fl in ((_MC, fc), (_MP, fp)):
        out[:, off : off + 5] = _mass5(fl.value("M"))
        out[:, off + 5 : off + 14] = fl.value("D").reshape(n, 9)
        out[:, off + 14 : off + 23] = fl.value("quadratic")
    out[:, _MPI : _MPI + 5] = _mass5(fp.value("M_inv"))
    return out


def _controller_params(p: FleetProblem, n: int, memo: dict[Any, Any]) -> tuple[FloatArray, sp.csr_matrix]:
    """One problem's kernel parameters as an ``(n, NPAR)`` matrix (agent, field) and the off-diagonal
    of its Laplacian (CSR, sorted columns: memory linear in agents plus edges).
    ``memo`` shares the work between problems that share their controller and plant objects (or
    their vehicle models)."""
    key = (id(p.controller), id(p.plant))
    if key in memo:
        return memo[key]
    rec = _records(p, memo)
    assert rec is not None
    law = rec.law
    fkey = ("fleet", id(rec.vehicle.value("M")), id(rec.plant_vehicle.value("M")))
    if fkey not in memo:
        memo[fkey] = _fleet_blocks(rec.vehicle, rec.plant_vehicle, n)
    out = memo[fkey].copy()
    out[:, _LAM1 : _LAM1 + DOF] = np.asarray(law.value("lambda1"), dtype=float)
    out[:, _LAM2 : _LAM2 + DOF] = np.asarray(law.value("lambda2"), dtype=float)
    out[:, _IE2] = 1.0 / (2.0 * float(law.value("epsilon")))
    if law.feature == _CONSENSUS:
        out[:, _XI1], out[:, _XI2] = float(law.value("xi1")), float(law.value("xi2"))
        out[:, _SM] = float(law.value("smoothing"))
        out[:, _SIG : _SIG + DOF] = np.asarray(law.value("sigma"), dtype=float)
        graph = law.value("graph")
        A = graph.sparse_adjacency
        gkey = ("laplacian", A.shape[0], A.indptr.tobytes(), A.indices.tobytes(), A.data.tobytes())
        if gkey not in memo:  # problems with equal graphs share one (read-only) matrix
            memo[gkey] = (-A).tocsr()  # the off-diagonal of L = D - A (-a_ij exactly)
        L = memo[gkey]
        out[:, _PIN] = np.asarray(graph.pinning, dtype=float)
        out[:, _LDIAG] = graph.degree  # the kernel adds the diagonal of L itself; the graph arrays hold the rest
    else:
        L = sp.csr_matrix((n, n))
        out[:, _BETA] = np.asarray(law.value("beta"), dtype=float)
        out[:, _ALPHA] = np.asarray(law.value("alpha"), dtype=float)
    out[:, _BSC] = _unc(rec.bound)[0]
    out[:, _USC] = _unc(rec.plant_uncertainty)[1]
    out[:, _FE] = 1.0 if rec.plant_uncertainty.value("frame") == "earth_acceleration" else 0.0
    memo[key] = (out, L)
    return out, L


def _ell_rows(L: sp.csr_matrix, n: int, rp: int, base: int) -> tuple[IntArray, IntArray, FloatArray, IntArray]:
    """One problem's ELL slots (see :meth:`_Layout._ell`): rows ``base .. base + rp - 1`` of its chunk,
    agent ``rr * LW + lane`` in row ``base + rr`` (shadow lanes repeat the last agent).  Returns the
    (row, lane, weight) of every slot, slot-major within each row and lane-minor, and each row's slot count."""
    agents = np.minimum(np.arange(rp * LW, dtype=np.int64), n - 1).reshape(rp, LW)
    deg = np.diff(L.indptr)[agents]  # (rp, LW)
    k = deg.max(axis=1)  # slots per row
    start = np.concatenate([[0], np.cumsum(k * LW)])
    total = int(start[-1])
    er = np.repeat(np.arange(rp, dtype=np.int64) + base, k * LW)
    el = np.tile(np.arange(LW, dtype=np.int64), int(k.sum()))
    ew = np.zeros(total)
    # the real slots: slot s of lane lb of row rr sits at start[rr] + s * LW + lb
    rr = np.repeat(np.arange(rp), LW)
    lb = np.tile(np.arange(LW), rp)
    d = deg.reshape(-1)
    cnt = int(d.sum())
    slot = np.arange(cnt, dtype=np.int64) - np.repeat(np.cumsum(d) - d, d)
    pos = np.repeat(start[rr], d) + slot * LW + np.repeat(lb, d)
    src = np.repeat(L.indptr[agents.reshape(-1)], d) + slot
    nb = np.asarray(L.indices, dtype=np.int64)[src]
    er[pos], el[pos], ew[pos] = base + nb // LW, nb % LW, L.data[src]
    return er, el, ew, k.astype(np.int64)


class _Layout:
    """Where each problem's agents sit in the kernel's packed ``[row, field, lane]`` chunks.

    Every chunk is ``R`` rows of :data:`LW` lanes.  ``"lanes"``: one problem per lane,
    row i = agent i (every formula is a loop over problems; graph coupling between rows,
    one CSR pattern for the group).  ``"slots"``: every agent of a problem in a lane of its
    own, a problem taking ``ceil(n / LW)`` whole rows, so that a single problem still
    runs vectorised; coupling by gathers between lanes.  Lanes left over are *shadows*
    (the last problem of a lanes chunk, the last agent of a slots problem: same parameters,
    state and neighbours, hence the same trajectory; their output is dropped).
    """

    def __init__(self, pars: list[FloatArray], x0s: list[FloatArray], laps: list[sp.csr_matrix], rix: IntArray, n: int,
                 nx: int, mode: str, threads: int, chunk: int | None) -> None:  # fmt: skip
        self.mode, self.n = mode, n
        B = len(pars)
        if mode == "lanes":
            groups = [list(range(c, min(B, c + LW))) for c in range(0, B, LW)]
            rows = [n] * len(groups)
        else:
            rp = -(-n // LW)  # rows per problem
            if chunk is not None:
                per = max(1, int(chunk) // (rp * LW))
            else:
                per = max(1, min(-(-B // max(1, threads)), SLOT_ROWS // rp))
            groups = [list(range(c, min(B, c + per))) for c in range(0, B, per)]
            rows = [rp * len(g) for g in groups]
        self.groups, self.rows, self.n_chunks = groups, rows, len(groups)
        R, nc = max(rows), len(groups)
        self.nrows = np.asarray(rows, dtype=np.int64)
        self.PAR = np.zeros((nc, R * NPAR * LW))
        self.X0 = np.zeros((nc, R * nx * LW))
        self.pid = np.zeros((nc, R * LW), dtype=np.int64)
        self.lrow = np.zeros((nc, R), dtype=np.int64)
        self.n_lr = np.ones(nc, dtype=np.int64)
        self.rix = np.zeros((nc, R * LW), dtype=np.int64)
        #: (chunk, row, lane) of every problem's first agent
        self.where: list[tuple[int, int, int]] = []
        for c, g in enumerate(groups):
            if mode == "lanes":
                lanes = [g[min(b, len(g) - 1)] for b in range(LW)]  # padded with shadows of the last problem
                self.PAR[c, : n * NPAR * LW] = np.stack([pars[b] for b in lanes], axis=-1).ravel()
                self.X0[c, : n * nx * LW] = np.stack([x0s[b] for b in lanes], axis=-1).ravel()
                self.pid[c, : n * LW] = np.tile(np.arange(LW), n)
                self.rix[c, :LW] = [int(rix[b]) for b in lanes]
                self.where += [(c, 0, b) for b in range(len(g))]
                continue
            rp = rows[c] // len(g)
            agent = np.minimum(np.arange(rp * LW), n - 1)  # lane -> agent (shadows: the last agent)
            self.PAR[c, : rows[c] * NPAR * LW] = np.concatenate(
                [pars[b][agent].reshape(rp, LW, NPAR).transpose(0, 2, 1).ravel() for b in g]
            )
            self.X0[c, : rows[c] * nx * LW] = np.concatenate(
                [x0s[b][agent].reshape(rp, LW, nx).transpose(0, 2, 1).ravel() for b in g]
            )
            self.pid[c, : rows[c] * LW] = np.repeat(np.arange(len(g)), rp * LW)
            self.lrow[c, : rows[c]] = np.arange(rows[c])
            self.n_lr[c] = rows[c]
            self.rix[c, : rows[c] * LW] = np.repeat([int(rix[b]) for b in g], rp * LW)
            self.where += [(c, j * rp, 0) for j in range(len(g))]
        self._graph(laps, n)
        #: the fault array of a faulty group (:meth:`set_faults`); a healthy group's is never read
        self.F = np.zeros((nc, 1))
        #: a current's Gauss-Markov series per chunk, the sample of every stage and the mode
        #: (:mod:`shoal.sim.engines.simd_current`); placeholders, never read, without one
        self.CUS = np.zeros((nc, 2 * LW))
        self.cix = np.zeros((1, 1), dtype=np.int64)
        self.has_cur = 0

    def set_faults(self, fps: list[FloatArray]) -> None:
        """Lay out each problem's ``(n, NF)`` fault array (:func:`_fault_params`) as its parameters are laid out."""
        nc, R, n = self.n_chunks, max(self.rows), self.n
        self.F = np.zeros((nc, R * NF * LW))
        for c, g in enumerate(self.groups):
            if self.mode == "lanes":
                lanes = [g[min(b, len(g) - 1)] for b in range(LW)]
                self.F[c, : n * NF * LW] = np.stack([fps[b] for b in lanes], axis=-1).ravel()
                continue
            rp = self.rows[c] // len(g)
            agent = np.minimum(np.arange(rp * LW), n - 1)
            self.F[c, : self.rows[c] * NF * LW] = np.concatenate(
                [fps[b][agent].reshape(rp, LW, NF).transpose(0, 2, 1).ravel() for b in g]
            )

    def _graph(self, laps: list[sp.csr_matrix], n: int) -> None:
        nc, R = self.n_chunks, max(self.rows)
        if self.mode == "lanes":
            unique = {id(L): L for L in laps}  # problems that share a graph share its matrix
            nz = sp.csr_matrix((n, n), dtype=bool)
            for L in unique.values():
                nz = nz + (L != 0.0)
            nz = sp.csr_matrix(nz)
            nz.sort_indices()
            rows_i = np.repeat(np.arange(n, dtype=np.int64), np.diff(nz.indptr))  # one off-diagonal pattern (the
            cols_j = np.asarray(nz.indices, dtype=np.int64)  # group's union, CSR) for every lane
            ptr = np.zeros(n + 1, dtype=np.int64)
            np.add.at(ptr, rows_i + 1, 1)
            self.ptr, self.nbr = np.cumsum(ptr), np.ascontiguousarray(cols_j, dtype=np.int64)
            self.lapv = np.zeros((nc, max(1, len(rows_i)) * LW))
            gathered = {
                k: np.asarray(L[rows_i, cols_j], dtype=float).reshape(-1) if rows_i.size else np.zeros(0)
                for k, L in unique.items()
            }
            vals = [gathered[id(L)] for L in laps]
            for c, g in enumerate(self.groups):
                lanes = [g[min(b, len(g) - 1)] for b in range(LW)]
                self.lapv[c, : len(rows_i) * LW] = np.stack([vals[b] for b in lanes], axis=-1).ravel()
            self.eptr = np.zeros((nc, R + 1), dtype=np.int64)
            self.erow = np.zeros((nc, 1), dtype=np.int64)
            self.elane = np.zeros((nc, 1), dtype=np.int64)
            self.ewt = np.zeros((nc, 1))
            return
        self.ptr, self.nbr = np.zeros(R + 1, dtype=np.int64), np.zeros(1, dtype=np.int64)
        self.lapv = np.zeros((nc, LW))
        self._ell(laps, n)

    def _ell(self, laps: list[sp.csr_matrix], n: int) -> None:
        """ELL per row: row r's slots eptr[r] .. eptr[r + 1] - 1 hold, for each of its lanes, the lane's
        neighbours (its off-diagonal Laplacian row, in column order) as (row, lane) in the chunk,
        padded with weight 0 on the lane itself; a row has as many slots as its largest degree, so
        the cost follows the edges even for skewed degree distributions."""
        nc, R = self.n_chunks, max(self.rows)
        self.eptr = np.zeros((nc, R + 1), dtype=np.int64)
        blocks: list[tuple[list[IntArray], list[IntArray], list[FloatArray]]] = []
        for c, g in enumerate(self.groups):
            rp = self.rows[c] // len(g)
            rows_r, rows_l, rows_w = [], [], []
            for j, b in enumerate(g):
                er, el, ew, k = _ell_rows(laps[b], n, rp, j * rp)
                self.eptr[c, j * rp + 1 : (j + 1) * rp + 1] = self.eptr[c, j * rp] + np.cumsum(k)
                rows_r.append(er)
                rows_l.append(el)
                rows_w.append(ew)
            blocks.append((rows_r, rows_l, rows_w))
        width = max(1, int(self.eptr[:, -1].max())) * LW
        self.erow = np.zeros((nc, width), dtype=np.int64)
        self.elane = np.zeros((nc, width), dtype=np.int64)
        self.ewt = np.zeros((nc, width))
        for c, (rows_r, rows_l, rows_w) in enumerate(blocks):
            m = int(self.eptr[c, self.rows[c]]) * LW
            self.erow[c, :m], self.elane[c, :m], self.ewt[c, :m] = (np.concatenate(x) for x in (rows_r, rows_l, rows_w))

    def record_bases(self, block: int) -> IntArray:
        """Where the kernel writes each lane's records: ``(chunk, R * LW)`` flat offsets into the group's
        record array, problem ``b`` (in group order) owning ``[b * block, (b + 1) * block)`` laid out
        ``(signal, record, agent, dof)``, a lane's offset that of its agent's ``(0, 0, agent, 0)``.
        Shadow lanes write to one spare block after the last problem (never read)."""
        nc, R, n, B = self.n_chunks, max(self.rows), self.n, len(self.where)
        out = np.full((nc, R * LW), B * block, dtype=np.int64)
        for c, g in enumerate(self.groups):
            if self.mode == "lanes":
                dst = np.array([g[b] if b < len(g) else B for b in range(LW)], dtype=np.int64)
                out[c, : n * LW] = (dst[None, :] * block + DOF * np.arange(n)[:, None]).ravel()
                continue
            rp = self.rows[c] // len(g)
            agent = np.arange(rp * LW)
            own = np.where(agent < n, agent, n - 1) * DOF
            for j, b in enumerate(g):
                base = np.where(agent < n, b * block, B * block)
                out[c, j * rp * LW : (j + 1) * rp * LW] = base + own
        return out


def _run_chunks(kernel: Any, n_chunks: int, args: tuple[Any, ...]) -> None:
    """Run the kernel on chunks ``0 .. n_chunks - 1`` in numba's thread count of threads (at most one per
    chunk; the kernel releases the GIL), this one included: each thread takes the next chunk not yet
    taken until none is left, so a thread slowed by other work (the sweep's metrics of the previous
    chunk, another process) takes fewer chunks instead of holding up the call.  A chunk's numbers do not
    depend on the thread that runs it."""
    nt = max(1, min(_threads(), n_chunks))
    if nt == 1:
        kernel(0, n_chunks, *args)
        return
    counter = itertools.count()  # next() of a count is atomic under the GIL

    def work() -> None:
        while (c := next(counter)) < n_chunks:
            kernel(c, c + 1, *args)

    with ThreadPoolExecutor(max_workers=nt - 1) as pool:
        others = [pool.submit(work) for _ in range(nt - 1)]
        work()
        for f in others:
            f.result()


def _run_group(
    kernel: Any,
    problems: Sequence[FleetProblem],
    key: GroupKey,
    idx: list[int],
    integ: ExplicitRK,
    record_every: int,
    threshold: float,
    chunk: int | None,
    results: list[Result | None],
    timings: dict[str, float],
    layout: str | None = None,
    rsig: IntArray | None = None,
    lean: bool = False,
    memo: dict[Any, Any] | None = None,
) -> bool:
    t_prep = time.perf_counter()
    n, n_steps, t0, ctrl, second, vec, same, faulty = key[:8]
    rsig = group_fields(record_fields(None) if rsig is None else rsig, faulty)
    memo = {} if memo is None else memo
    times, h, cmap, rix, (P, V, A, LP, LV, LA) = _group_leader(problems, idx, integ, t0, n_steps)
    B = len(idx)

    n_xc = DOF if ctrl == CTRL_CONSENSUS else 0  # the consensus states z1
    nx = COL_XC + n_xc
    tables = _group_tables(problems, idx, n, n_xc, LP, LV, rix, memo)
    if tables is None:
        return False
    lay, lanes_net = group_layout(problems, idx, key, tables, rix, nx, integ, times, memo, layout, chunk)
    qs, qc = (lanes_net.shared, lanes_net.per_chunk) if lanes_net is not None else no_network()
    nc, R = lay.n_chunks, max(lay.rows)
    n_rec = scalar_prepare._n_records(n_steps, record_every)
    block = len(rsig) * n_rec * n * DOF  # one problem's records: (signal, record, agent, dof)
    REC = np.empty((B + 1) * block)  # + the spare block the shadow lanes write to
    RT = np.empty((nc, n_rec))
    rbase = lay.record_bases(block)
    out_rec = np.zeros((nc, R * LW), dtype=np.int64)
    out_div = np.full((nc, R * LW), -1, dtype=np.int64)
    timings["prepare"] += time.perf_counter() - t_prep

    t_k = time.perf_counter()
    args = (
        lay.X0, lay.nrows, lay.pid, lay.lrow, lay.rix, lay.n_lr, lay.ptr, lay.nbr, lay.lapv, lay.eptr, lay.erow,
        lay.elane, lay.ewt, cmap, P, V, A, LP, LV, LA, times, h, int(record_every), float(threshold), int(ctrl),
        int(second), int(vec), same, lay.PAR, nx, REC, RT, rbase, rsig, n_rec * n * DOF, n * DOF, out_rec, out_div, LW,
        lay.F, int(faulty), qs, qc, int(lanes_net is not None), lay.CUS, lay.cix, lay.has_cur,
    )  # fmt: skip
    with KERNEL_LOCK:
        _run_chunks(kernel, nc, args)
    timings["kernel"] += time.perf_counter() - t_k

    t_r = time.perf_counter()
    # the leader at the recording instants is the reference sample the kernel copied there: LP[x, j * record_every]
    leaders = [np.ascontiguousarray(LP[x, ::record_every][:n_rec]) for x in range(LP.shape[0])]
    meta: dict[str, object] = {"integrator": integ.name, "dt": integ.dt, "record_every": record_every}
    slot = {int(f): j for j, f in enumerate(rsig)}
    missing: dict[int, FloatArray] = {}
    for b, k in enumerate(idx):
        p = problems[k]
        cc, r0, lane = lay.where[b]
        q = r0 * LW + lane
        m = int(out_rec[cc, q])
        own = REC[b * block : (b + 1) * block].reshape(len(rsig), n_rec, n, DOF)
        if m not in missing:
            missing[m] = _not_recorded(m, n)  # one read-only placeholder per length, shared
        sig = [own[slot[f], :m] if f in slot else missing[m] for f in range(len(SIGNALS))]
        if not faulty:
            sig[_TAU_APPLIED] = None  # type: ignore[call-overload]  # delivered = commanded
        t_rec, leader = RT[cc, :m].copy(), leaders[int(rix[b])][:m].copy()
        res = _group_result(p, sig, t_rec, leader, int(out_div[cc, q]), times, threshold, meta, lean)
        if lanes_net is not None:
            res.metadata.update(lanes_net.statistics(cc, lane))
        if lay.has_cur:
            res.metadata["current"] = "on"  # as the other engines report it (scalar_onboard.onboard_metadata)
        results[k] = res
    timings["results"] += time.perf_counter() - t_r
    return True


def no_network() -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """The network arguments of a group without a network (:func:`shoal.sim.engines.simd_network.empty`, split
    into the shared arrays and the per-chunk ones with a leading chunk axis of 1; never read)."""
    q = simd_network.empty()
    return q[: simd_network.N_SHARED], tuple(x[None] for x in q[simd_network.N_SHARED :])


def group_layout(
    problems: Sequence[FleetProblem],
    idx: list[int],
    key: GroupKey,
    tables: tuple[Any, Any, Any],
    rix: IntArray,
    nx: int,
    integ: ExplicitRK,
    times: FloatArray,
    memo: dict[Any, Any],
    layout: str | None = None,
    chunk: int | None = None,
) -> tuple[_Layout, simd_network.LaneNetwork | None]:
    """The layout of the group ``key`` of the problems ``idx`` (``tables`` from :func:`_group_tables`), with
    a faulty group's fault arrays, a current's series and samples (``times``: the group's step times), and a
    networked group's lane network (None without one): what a whole run (:func:`_run_group`) and a stepped
    one (:mod:`shoal.sim.engines.simd_steps`) start from."""
    n, faulty, net_key, (cur, series) = key.n, key.faulty, key.net, key.current
    h = float(integ.dt)
    pars, x0s, laps = tables
    currents = simd_current.lane_currents([problems[k] for k in idx], h, key.n_steps) if cur else []
    if cur:  # a field's current per agent into the parameters (copies: the tables are shared by problems)
        pars = [par.copy() for par in pars]
        for par, (field, _) in zip(pars, currents, strict=True):
            par[:, _CUX], par[:, _CUY] = field[:, 0], field[:, 1]
    mode = group_mode(len(idx), n, bool(faulty) or net_key is not None or bool(series), layout)
    lay = _Layout(pars, x0s, laps, rix, n, nx, mode, _threads(), chunk)
    if faulty:
        lay.set_faults([_fault_params(problems[k], n, memo) for k in idx])
    if cur:
        lay.CUS = simd_current.pack_series([gm for _, gm in currents], lay.groups)
        lay.cix = simd_current.sample_index(integ, times, lay.CUS.shape[1] // (2 * LW))
        lay.has_cur = int(cur)
    return lay, (_lane_network(problems, idx, lay, h, memo) if net_key is not None else None)


def _lane_network(
    problems: Sequence[FleetProblem], idx: list[int], lay: _Layout, h: float, memo: dict[Any, Any]
) -> simd_network.LaneNetwork | None:
    """The network arrays of a networked group laid out one problem per lane (None: none exchanges a channel)."""
    tables = [_network_tables(problems[k], h, memo) for k in idx]
    if any(t is None for t in tables):
        return None
    full = [t for t in tables if t is not None]
    why = simd_network.lane_reason(full[0])
    assert why is None, why  # the support check refused these (_network_reason)
    return simd_network.pack(full, lay.groups, lay.n, LW)


def group_mode(B: int, n: int, per_lane: bool, layout: str | None = None) -> str:
    """The layout of a group of ``B`` problems of ``n`` agents (``layout``: a caller's choice): ``"lanes"``
    for at least :data:`MIN_BATCH` problems of at most :data:`LANES_MAX_AGENTS` agents and for every group
    that needs one problem per lane (``per_lane``: a faulty group, whose stacked compensation sums over the
    rows of a lane, or a networked one, whose network state is per problem), else ``"slots"``."""
    if per_lane:
        return "lanes"
    if layout is not None:
        return layout
    return "lanes" if B >= MIN_BATCH and n <= LANES_MAX_AGENTS else "slots"


def group_fields(rsig: IntArray, faulty: int) -> IntArray:
    """The kernel's signals a group records for the asked ``rsig``: a healthy group records ``tau`` for
    ``tau_applied`` (it delivers what it commands), a faulty one records both as asked."""
    if faulty or _TAU_APPLIED not in rsig:
        return rsig
    return np.array(sorted({_TAU if int(f) == _TAU_APPLIED else int(f) for f in rsig}), dtype=np.int64)


def _group_leader(
    problems: Sequence[FleetProblem], idx: list[int], integ: ExplicitRK, t0: float, n_steps: int
) -> tuple[FloatArray, float, IntArray, IntArray, tuple[FloatArray, ...]]:
    """The step times, the step, the RK node of each stage (``cmap``), each problem's reference slot
    (``rix``) and the leader samples (P, V, A, LP, LV, LA) of a group, one slot per distinct reference."""
    h = float(integ.dt)
    _, _, c, _, _ = scalar_prepare._tableau(integ)
    times = np.asarray(t0 + h * np.arange(n_steps + 1), dtype=np.float64)
    samples, rix = scalar_prepare._per_distinct_reference(
        [problems[k] for k in idx], lambda ref: scalar_prepare._reference_nodes(ref, times, c, h)
    )
    cmap = np.concatenate([samples[0][3], samples[0][3][:1]])  # node of stages 0-3 (4: recording, unused)
    lead = tuple(
        np.ascontiguousarray(samples[0][j][None] if len(samples) == 1 else np.stack([s[j] for s in samples]))
        for j in (0, 1, 2, 4, 5, 6)
    )
    return times, h, cmap, rix, lead


def _group_tables(
    problems: Sequence[FleetProblem],
    idx: list[int],
    n: int,
    n_xc: int,
    LP: FloatArray,
    LV: FloatArray,
    rix: IntArray,
    memo: dict[Any, Any] | None = None,
) -> tuple[list[FloatArray], list[FloatArray], list[sp.csr_matrix]] | None:
    """Each problem's controller parameters, initial state and Laplacian (None if a controller's initial
    state has another shape than ``n_xc`` states per agent); ``memo``: the records and tables of the
    problems' blocks, shared with the grouping (:func:`_group_key`)."""
    memo = {} if memo is None else memo
    pars, x0s, laps = [], [], []
    for b, k in enumerate(idx):
        x0 = scalar_prepare._initial_state(problems[k], n_xc, LP[rix[b], 0], LV[rix[b], 0])
        if x0 is None:
            return None
        par, L = _controller_params(problems[k], n, memo)
        pars.append(par)
        laps.append(L)
        x0s.append(x0)
    return pars, x0s, laps


def _group_result(
    p: FleetProblem,
    sig: list[FloatArray],
    t: FloatArray,
    leader: FloatArray,
    k_div: int,
    times: FloatArray,
    threshold: float,
    meta: dict[str, object],
    lean: bool,
) -> Result:
    """The Result of one problem of a group: its records ``sig`` (eta, nu, tau, z1d, z1d_dot, u, tau_applied:
    None where it is tau), their times ``t`` and leader samples, diverged at step ``k_div`` (-1: not)."""
    status, t_div, message = "ok", None, ""
    if k_div >= 0:
        status = "diverged"
        t_div = float(times[k_div + 1])
        message = divergence_message(threshold, t_div)
    eta, nu, tau, z1d, z1d_dot, u, applied = sig
    if applied is None:
        applied = _read_only(tau) if lean else tau.copy()
    return Result(
        scheme=str(p.controller.scheme),
        t=t,
        eta=eta,
        nu=nu,
        tau=tau,
        tau_applied=applied,
        z1d=z1d,
        z1d_dot=z1d_dot,
        u=u,
        leader=leader,
        sigma=np.asarray(p.sigma, dtype=float),
        status=status,  # type: ignore[arg-type]
        t_diverged=t_div,
        message=message,
        metadata={**p.metadata, **meta},
    )
