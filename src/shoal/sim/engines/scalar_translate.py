"""What the scalar kernel supports, and a problem translated into its tables.

The engine reads every built-in block through the
:class:`~shoal.blocks.contract.KernelRecord` it declares (``kernel_record()``: a feature
string and plain values), never through its class: the controller's law
(``"law.decentralized_dsc"``, ``"law.consensus_dsc"``, ``"law.state_consensus_dsc"``,
``"law.model_dependent"``), the fault-tolerant wrapper (``"ftc.dsc"``) and its FDI reports
(``"fdi.reports"``), the actuator stage (``"actuators.faulty"``) and its faults
(``"fault.loe"``, ``"fault.float"``, ``"fault.lock"``, ``"fault.hard_over"``), the vehicle
models (``"vehicle.fossen3"``) and the uncertainty models (``"uncertainty.none"``,
``"uncertainty.thesis"``).  A block that declares no feature, or one this engine does not
implement, is refused by name.  The features become plain
arrays and scalars (:class:`_Params`: the mode flags and parameters of
:mod:`~shoal.sim.engines.kernel_tables`, per-agent gains, offsets, graphs, detection times,
actuator limits and fault tables) and the controller's and the plant's
:class:`~shoal.sim.engines.scalar_records.Model`; :func:`unsupported_reason` says why a
problem cannot run compiled (what is supported: :mod:`shoal.sim.engines.scalar`).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Collection
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, declared_record
from shoal.graphs.graph import CommGraph
from shoal.sim.engines import scalar_onboard
from shoal.sim.engines.kernel_tables import (
    _ACT_FRAME,
    _F_ALPHA1,
    _F_ALPHA2,
    _F_BOUND_SCALE,
    _F_DELTA1,
    _F_DELTA2,
    _F_EPS,
    _F_GAMMA,
    _F_SMOOTH,
    _F_UNC_SCALE,
    _F_XI1,
    _F_XI2,
    _FAULT_KIND,
    _FF_EFF,
    _FF_ONSET,
    _FI_ACT,
    _FI_AGENT,
    _FI_KIND,
    _FI_MAX,
    _FRAME,
    _I_ACT,
    _I_BOUND,
    _I_CTRL,
    _I_DAMPCOMP,
    _I_FRAME,
    _I_FTC,
    _I_HASQ_C,
    _I_HASQ_P,
    _I_LIMITS,
    _I_NORM,
    _I_SECOND,
    _I_UNC,
    _N_FFL,
    _N_FINT,
    _N_FPAR,
    _N_GRAPH_SLOTS,
    _N_IPAR,
    _NORM,
    _SECOND,
    CTRL_CONSENSUS,
    CTRL_DECENTRALIZED,
    CTRL_MODEL_DEPENDENT,
    CTRL_STATE_CONSENSUS,
    FAULT_LOE,
    FTC_PER_AGENT,
    FTC_STACKED,
    SECOND_FILTER,
    UNC_NONE,
    UNC_THESIS,
)
from shoal.sim.engines.layout import DOF
from shoal.sim.engines.scalar_records import (
    Model,
)
from shoal.sim.integrators import ExplicitRK
from shoal.sim.problem import FleetProblem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["numba_available", "supports", "unsupported_reason"]


#: The laws the kernel implements, by feature: the kernel's controller code (``_I_CTRL``).
_LAW_CODE = {
    "law.decentralized_dsc": CTRL_DECENTRALIZED,
    "law.consensus_dsc": CTRL_CONSENSUS,
    "law.state_consensus_dsc": CTRL_STATE_CONSENSUS,
    "law.model_dependent": CTRL_MODEL_DEPENDENT,
}
#: The laws the fault-tolerant compensation wraps (the DSC laws: they give S2).
_FTC_BASE = ("law.decentralized_dsc", "law.consensus_dsc", "law.state_consensus_dsc")
_FTC, _FDI, _ACTUATORS, _VEHICLE = "ftc.dsc", "fdi.reports", "actuators.faulty", "vehicle.fossen3"
#: The uncertainty models by feature: the kernel's uncertainty code.
_UNC_CODE = {"uncertainty.none": UNC_NONE, "uncertainty.thesis": UNC_THESIS}
#: The actuator faults by feature: the kernel's fault kind.
_FAULT_CODE = {f"fault.{kind}": code for kind, code in _FAULT_KIND.items()}


def numba_available() -> bool:
    """True if numba can be imported (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def feature_reason(rec: KernelRecord, features: Collection[str], role: str) -> str | None:
    """Why the compiled kernel cannot run the block of ``rec`` as ``role``: None if it implements its feature.

    Examples
    --------
    >>> feature_reason(KernelRecord("Mine", "law.mine"), _LAW_CODE, "controller")
    'controller: block Mine declares feature law.mine, which the compiled kernel does not implement'
    """
    if not rec.feature:
        return f"{role}: block {rec.block} declares no compiled feature"
    if rec.feature not in features:
        return f"{role}: block {rec.block} declares feature {rec.feature}, which the compiled kernel does not implement"
    return None


def law_records(controller: object) -> tuple[KernelRecord, KernelRecord | None]:
    """(the healthy law's record, the fault-tolerant wrapper's record or None) of ``controller``."""
    rec = declared_record(controller)
    if rec.feature == _FTC:
        return rec.value("base"), rec
    return rec, None


class ProblemRecords(NamedTuple):
    """The records of a problem's blocks, read once per support check or translation."""

    law: KernelRecord  # the healthy law (the base of a fault-tolerant wrapper)
    ftc: KernelRecord | None  # the fault-tolerant wrapper, if any
    actuators: KernelRecord | None  # the actuator stage, if any
    vehicle: KernelRecord  # the plant's vehicle models
    uncertainty: KernelRecord  # the plant's uncertainty


def problem_records(problem: FleetProblem) -> ProblemRecords:
    """The records of the blocks of ``problem`` (:func:`~shoal.blocks.contract.declared_record`)."""
    law, ftc = law_records(problem.controller)
    act = getattr(problem, "actuator", None)
    plant = problem.plant
    return ProblemRecords(law, ftc, None if act is None else declared_record(act), declared_record(plant.fleet),
                          declared_record(plant.uncertainty))  # fmt: skip


def _uncertainty_code(rec: KernelRecord) -> tuple[int, int, float] | None:
    """(kind, frame, scale) of a supported uncertainty model's record, else None."""
    frame = _FRAME.get(str(rec.values.get("frame", "")))
    kind = _UNC_CODE.get(rec.feature)
    if frame is None or kind is None:
        return None
    return kind, frame, float(rec.value("scale"))


def _fleet_arrays(rec: KernelRecord, n: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, bool] | None:
    """(M, M^-1, D, quadratic, has quadratic damping) of a vehicle record of ``n`` agents, else None."""
    if rec.feature != _VEHICLE or rec.value("n_agents") != n:
        return None
    return (
        np.ascontiguousarray(rec.value("M"), dtype=np.float64),
        np.ascontiguousarray(rec.value("M_inv"), dtype=np.float64),
        np.ascontiguousarray(rec.value("D"), dtype=np.float64),
        np.ascontiguousarray(rec.value("quadratic"), dtype=np.float64),
        bool(rec.value("has_quadratic")),
    )


def _per_agent(x: object, n: int) -> FloatArray | None:
    try:
        # a writable copy: a read-only array would be another kernel signature (another compilation)
        return np.array(np.broadcast_to(np.asarray(x, dtype=np.float64), (n, DOF)), order="C")
    except (ValueError, TypeError):
        return None


def _graph_ok(g: object, n: int) -> bool:
    return isinstance(g, CommGraph) and g.n_agents == n


class _Params:
    """The controller and plant translated into arrays for the kernel."""

    def __init__(self, n: int) -> None:
        self.ipar: IntArray = np.zeros(_N_IPAR, dtype=np.int64)
        self.fpar: FloatArray = np.zeros(_N_FPAR)
        self.lam1: FloatArray = np.zeros((n, DOF))
        self.lam2: FloatArray = np.zeros((n, DOF))
        self.sigma: FloatArray = np.zeros((n, DOF))
        self.beta: FloatArray = np.zeros(n)
        self.alpha: FloatArray = np.zeros(n)
        # graph slots: 0 = consensus graph / graph_a, 1 = graph_b, 2 = graph_c (see _graph_arrays)
        self.graphs: list[CommGraph | None] = [None] * _N_GRAPH_SLOTS
        self.n_xc = 0
        # fault-tolerant compensation: FDI detection time (inf: never reported) and varsigma_i
        self.det_at: FloatArray = np.full(n, np.inf)
        self.vsig: FloatArray = np.ones(n)
        # actuator stage: limits, held (lock-in-place) values, fault tables
        self.lim_lo: FloatArray = np.full((n, DOF), -np.inf)
        self.lim_hi: FloatArray = np.full((n, DOF), np.inf)
        self.held: FloatArray = np.full((n, DOF), np.nan)
        self.fint: IntArray = np.zeros((0, _N_FINT), dtype=np.int64)
        self.ffl: FloatArray = np.zeros((0, _N_FFL))


def _translate(problem: FleetProblem, recs: ProblemRecords | None = None) -> tuple[_Params, Model, Model] | None:
    """Controller/plant parameters and the controller's and the plant's models, or None if something is not supported.

    ``recs``: the problem's records, if read already.  A record that lacks a value its feature
    needs raises :class:`ValueError` naming the block.
    """
    try:
        return _translate_records(problem, problem_records(problem) if recs is None else recs)
    except KeyError as exc:
        raise ValueError(exc.args[0] if exc.args else str(exc)) from None


def _translate_records(problem: FleetProblem, recs: ProblemRecords) -> tuple[_Params, Model, Model] | None:
    """:func:`_translate` (a missing value raises :class:`KeyError`)."""
    law, n = recs.law, problem.plant.fleet.n_agents
    prm = _Params(n)
    if not _translate_faults(problem, prm, recs):
        return None
    unc = _uncertainty_code(recs.uncertainty)
    if unc is None:
        return None
    prm.ipar[_I_UNC], prm.ipar[_I_FRAME], prm.fpar[_F_UNC_SCALE] = unc[0], unc[1], unc[2]
    pf = _fleet_arrays(recs.vehicle, n)
    if pf is None:
        return None
    prm.ipar[_I_HASQ_P] = int(pf[4])
    fill = _LAWS.get(law.feature)
    if fill is None or not fill(law, n, prm):
        return None
    cf = _fleet_arrays(law.value("vehicle"), n)
    if cf is None:
        return None
    prm.ipar[_I_HASQ_C] = int(cf[4])
    for arr in (prm.lam1, prm.lam2, prm.sigma, prm.beta, prm.alpha, prm.fpar, prm.vsig, prm.ffl):
        if not np.all(np.isfinite(arr)):
            return None
    return prm, Model(*cf[:4]), Model(*pf[:4])


def _translate_model_dependent(law: KernelRecord, n: int, prm: _Params) -> bool:
    """The model-dependent law's part of ``prm`` (offsets, three graphs); False if not supported."""
    sigma = _per_agent(law.value("sigma"), n)
    graphs = (law.value("graph_a"), law.value("graph_b"), law.value("graph_c"))
    if sigma is None or not all(_graph_ok(g, n) for g in graphs):
        return False
    prm.ipar[_I_CTRL] = CTRL_MODEL_DEPENDENT
    prm.ipar[_I_DAMPCOMP] = int(bool(law.value("damping_compensation")))
    prm.sigma = sigma
    for slot, g in enumerate(graphs):
        prm.graphs[slot] = g
    prm.n_xc = DOF
    return True


def _translate_dsc(law: KernelRecord, n: int, prm: _Params) -> bool:
    """The DSC laws' common part of ``prm`` (gains, bound); False if not supported."""
    b = _uncertainty_code(law.value("bound"))
    lam1, lam2 = _per_agent(law.value("lambda1"), n), _per_agent(law.value("lambda2"), n)
    if b is None or lam1 is None or lam2 is None:
        return False
    prm.ipar[_I_BOUND], prm.fpar[_F_BOUND_SCALE] = b[0], b[2]
    prm.lam1, prm.lam2 = lam1, lam2
    prm.fpar[_F_EPS] = float(law.value("epsilon"))
    return True


def _translate_decentralized(law: KernelRecord, n: int, prm: _Params) -> bool:
    """The decentralized scheme's polar offsets (beta, alpha) per agent; False if their shape is not supported."""
    if not _translate_dsc(law, n, prm):
        return False
    prm.ipar[_I_CTRL] = CTRL_DECENTRALIZED
    try:
        prm.beta = np.array(np.broadcast_to(np.asarray(law.value("beta"), dtype=np.float64), (n,)), order="C")
        prm.alpha = np.array(np.broadcast_to(np.asarray(law.value("alpha"), dtype=np.float64), (n,)), order="C")
    except (ValueError, TypeError):
        return False
    prm.n_xc = 0
    return True


def _translate_consensus(law: KernelRecord, n: int, prm: _Params) -> bool:
    """The consensus generator's flags, gains, offsets and graph; False if not supported."""
    if not _translate_dsc(law, n, prm):
        return False
    second = _SECOND.get(str(law.value("second_derivative")))
    norm = _NORM.get(str(law.value("norm")))
    sigma = _per_agent(law.value("sigma"), n)
    graph = law.value("graph")
    if second is None or norm is None or sigma is None or not _graph_ok(graph, n):
        return False
    prm.ipar[_I_CTRL] = CTRL_CONSENSUS
    prm.ipar[_I_SECOND], prm.ipar[_I_NORM] = second, norm
    prm.fpar[_F_XI1] = float(law.value("xi1"))
    prm.fpar[_F_XI2] = float(law.value("xi2"))
    prm.fpar[_F_SMOOTH] = float(law.value("smoothing"))
    prm.fpar[_F_GAMMA] = float(law.value("filter_time_constant"))
    prm.sigma = sigma
    prm.graphs[0] = graph
    prm.n_xc = 2 * DOF if second == SECOND_FILTER else DOF  # z1d (and its filtered rate)
    return True


def _translate_state_consensus(law: KernelRecord, n: int, prm: _Params) -> bool:
    """The state-consensus scheme's gains, offsets and graph; False if not supported."""
    if not _translate_dsc(law, n, prm):
        return False
    sigma = _per_agent(law.value("sigma"), n)
    graph = law.value("graph")
    if sigma is None or not _graph_ok(graph, n):
        return False
    prm.ipar[_I_CTRL] = CTRL_STATE_CONSENSUS
    prm.fpar[_F_ALPHA1] = float(law.value("alpha1"))
    prm.fpar[_F_ALPHA2] = float(law.value("alpha2"))
    prm.sigma = sigma
    prm.graphs[0] = graph
    prm.n_xc = DOF
    return True


#: How each law's record fills the kernel's parameters (False: options or shapes not supported).
_LAWS: dict[str, Callable[[KernelRecord, int, _Params], bool]] = {
    "law.decentralized_dsc": _translate_decentralized,
    "law.consensus_dsc": _translate_consensus,
    "law.state_consensus_dsc": _translate_state_consensus,
    "law.model_dependent": _translate_model_dependent,
}
assert set(_LAWS) == set(_LAW_CODE)


def _ftc_reason(ftc: KernelRecord, n: int) -> str | None:
    """Why the fault-tolerant wrapper of record ``ftc`` is not supported (its base law, its FDI), or None."""
    why = feature_reason(ftc.value("base"), _FTC_BASE, f"the base law of {ftc.block}")
    if why is not None:
        return why
    fdi = ftc.value("fdi")
    why = feature_reason(fdi, (_FDI,), f"the FDI of {ftc.block}")
    if why is not None:
        return why
    if fdi.value("n_agents") != n:
        return f"the FDI of {ftc.block}: block {fdi.block} reports on {fdi.value('n_agents')} agents, the fleet has {n}"
    return None


def _actuator_reason(act: KernelRecord, n: int) -> str | None:
    """Why the actuator stage of record ``act`` is not supported (its options, its faults), or None."""
    why = feature_reason(act, (_ACTUATORS,), "actuator stage")
    if why is not None:
        return why
    if act.value("n_agents") != n or act.value("frame") not in _ACT_FRAME:
        return "actuator stage options are not supported by the compiled kernel"
    for f in act.value("faults"):
        why = feature_reason(f, _FAULT_CODE, "actuator fault")
        if why is not None:
            return why
    return None


def _fault_reason(problem: FleetProblem, recs: ProblemRecords | None = None) -> str | None:
    """Why the fault-tolerant wrapper or the actuator stage of ``problem`` is not supported, or None."""
    n = problem.plant.fleet.n_agents
    recs = problem_records(problem) if recs is None else recs
    if recs.ftc is not None:
        why = _ftc_reason(recs.ftc, n)
        if why is not None:
            return why
    return None if recs.actuators is None else _actuator_reason(recs.actuators, n)


def _translate_faults(problem: FleetProblem, prm: _Params, recs: ProblemRecords | None = None) -> bool:
    """Fill the fault-tolerant and actuator-stage parts of ``prm``; False if not supported."""
    recs = problem_records(problem) if recs is None else recs
    if _fault_reason(problem, recs) is not None:
        return False
    ftc = recs.ftc
    if ftc is not None:
        prm.ipar[_I_FTC] = FTC_STACKED if ftc.value("stacked") else FTC_PER_AGENT
        prm.fpar[_F_DELTA1] = float(ftc.value("delta1"))
        prm.fpar[_F_DELTA2] = float(ftc.value("delta2"))
        for agent, detected_at, severity in ftc.value("fdi").value("reports"):
            f_hat = np.asarray(severity, dtype=np.float64)
            prm.det_at[agent - 1] = float(detected_at)
            prm.vsig[agent - 1] = 1.0 - f_hat.max()  # FaultTolerantDSC.compensation: 1 - f_hat.max(axis=1)
    if recs.actuators is not None:
        return _translate_actuators(recs.actuators, problem.plant.fleet.n_agents, prm)
    return True


def _translate_actuators(act: KernelRecord, n: int, prm: _Params) -> bool:
    """The actuator stage's frame, limits, held values and fault tables; False if their shapes are not supported."""
    prm.ipar[_I_ACT] = _ACT_FRAME[act.value("frame")]
    lower, upper = act.value("lower"), act.value("upper")
    if lower is not None:
        prm.ipar[_I_LIMITS] = 1
        prm.lim_lo = np.ascontiguousarray(lower, dtype=np.float64)
        prm.lim_hi = np.ascontiguousarray(upper, dtype=np.float64)
        if prm.lim_lo.shape != (n, DOF) or prm.lim_hi.shape != (n, DOF):
            return False
    if act.value("held") is not None:
        held = np.asarray(act.value("held"), dtype=np.float64)
        if held.shape != (n, DOF):
            return False
        prm.held = np.ascontiguousarray(held)
    faults = act.value("faults")
    prm.fint = np.zeros((len(faults), _N_FINT), dtype=np.int64)
    prm.ffl = np.zeros((len(faults), _N_FFL))
    for j, f in enumerate(faults):
        kind = _FAULT_CODE[f.feature]
        prm.fint[j, _FI_AGENT] = f.value("agent") - 1
        prm.fint[j, _FI_KIND] = kind
        prm.fint[j, _FI_MAX] = int(f.value("hard_over") == "max")
        for a in f.value("actuators"):
            prm.fint[j, _FI_ACT + a] = 1
        prm.ffl[j, _FF_ONSET] = float(f.value("onset"))
        prm.ffl[j, _FF_EFF] = 1.0 - f.value("severity") if kind == FAULT_LOE else 1.0
    return True


def _integrator_ok(integrator: object) -> bool:
    if not isinstance(integrator, ExplicitRK):
        return False
    s = len(integrator.c)
    if s < 1 or len(integrator.b) != s or len(integrator.a) != s:
        return False
    return all(len(row) <= i for i, row in enumerate(integrator.a))


def uncertainty_reason(rec: KernelRecord, role: str) -> str | None:
    """Why the kernel cannot evaluate the uncertainty model of record ``rec`` (as ``role``), or None."""
    why = feature_reason(rec, _UNC_CODE, role)
    if why is None and _uncertainty_code(rec) is None:
        return f"{role}: block {rec.block} has frame {rec.values.get('frame')!r}, which the compiled kernel does not implement"
    return why


def _law_reason(recs: ProblemRecords) -> str | None:
    """Why the healthy law of a problem (its feature, switching events, vehicle and bound models) is not supported."""
    law = recs.law
    why = feature_reason(law, _LAW_CODE, "controller")
    if why is not None:
        return why
    if law.values.get("events"):
        return f"controller: block {law.block} declares switching events, which the compiled kernel does not implement"
    vehicles = (("plant vehicle", recs.vehicle), ("controller vehicle", law.value("vehicle")))
    for role, rec in vehicles:
        why = feature_reason(rec, (_VEHICLE,), role)
        if why is not None:
            return why
    models = [("plant uncertainty", recs.uncertainty)]
    if "bound" in law.values:
        models.append(("controller bound", law.value("bound")))
    for role, rec in models:
        why = uncertainty_reason(rec, role)
        if why is not None:
            return why
    return None


def _static_reason(problem: FleetProblem, integrator: object | None = None) -> str | None:
    """The checks of :func:`unsupported_reason` before the parameter translation."""
    return _static_reason_records(problem, integrator)[0]


def _static_reason_records(problem: FleetProblem, integrator: object | None) -> tuple[str | None, ProblemRecords | None]:
    """(:func:`_static_reason`, the problem's records where they were read)."""
    if not numba_available():
        return "numba is not installed (pip install 'shoal[fast]')", None
    if integrator is not None and not _integrator_ok(integrator):
        name = getattr(integrator, "name", integrator)
        return f"integrator {name!r} is not a fixed-step explicit Runge-Kutta method", None
    try:
        recs = problem_records(problem)
        why = _fault_reason(problem, recs)
        return (why if why is not None else _law_reason(recs)), recs
    except KeyError as exc:
        return f"controller parameters could not be translated: {exc.args[0] if exc.args else exc}", None


def unsupported_reason(problem: FleetProblem, integrator: object | None = None) -> str | None:
    """Why :func:`~shoal.sim.engines.scalar.simulate_fast` cannot run ``problem`` (and ``integrator``), or None if it can.

    Every block is read through its declared :class:`~shoal.blocks.contract.KernelRecord`: a
    block that declares no feature, or a feature this kernel does not implement, is refused
    by name (a fault-tolerant wrapper around a law other than a DSC scheme, an actuator fault
    whose effectiveness is an expression of time, ...).
    """
    why, recs = _static_reason_records(problem, integrator)
    if why is not None:
        return why
    why = scalar_onboard.unsupported_reason(problem.onboard)
    if why is not None:
        return why
    try:
        ok = _translate(problem, recs) is not None
    except (AttributeError, TypeError, ValueError) as exc:
        return f"controller parameters could not be translated: {exc}"
    if not ok:
        return "controller options or parameter shapes are not supported by the compiled kernel"
    return None


def supports(problem: FleetProblem, integrator: object | None = None) -> bool:
    """True if :func:`~shoal.sim.engines.scalar.simulate_fast` can run ``problem`` (and ``integrator``, if given).

    False whenever numba is not installed; see :func:`unsupported_reason`.
    """
    return unsupported_reason(problem, integrator) is None
