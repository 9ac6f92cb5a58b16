"""What the scalar kernel supports, and a problem translated into its tables.

The controller dataclass, the fault-tolerant wrapper, the FDI reports, the actuator stage
and the uncertainty models of a :class:`~shoal.sim.problem.FleetProblem` become plain
arrays and scalars (:class:`_Params`: the mode flags and parameters of
:mod:`~shoal.sim.engines.kernel_tables`, per-agent gains, offsets, graphs, detection times,
actuator limits and fault tables) and the controller's and the plant's
:class:`~shoal.sim.engines.scalar_records.Model`; :func:`unsupported_reason` says why a
problem cannot run compiled (what is supported: :mod:`shoal.sim.engines.scalar`).
"""

from __future__ import annotations

import importlib.util

import numpy as np
from numpy.typing import NDArray

from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.control.model_dependent import ModelDependentTracking
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC, StateConsensusDSC
from shoal.faults.actuator import FaultyActuators
from shoal.faults.fdi import FDIModel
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
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import NoUncertainty, ThesisUncertainty

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["numba_available", "supports", "unsupported_reason"]


def numba_available() -> bool:
    """True if numba can be imported (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def _uncertainty_code(model: object) -> tuple[int, int, float] | None:
    """(kind, frame, scale) of a supported uncertainty model, else None."""
    frame = _FRAME.get(str(getattr(model, "frame", "")))
    if frame is None:
        return None
    if type(model) is NoUncertainty:
        return UNC_NONE, frame, 0.0
    if type(model) is ThesisUncertainty:
        return UNC_THESIS, frame, float(model.scale)
    return None


def _fleet_arrays(fleet: FleetModel, n: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, bool] | None:
    if fleet.n_agents != n:
        return None
    return (
        np.ascontiguousarray(fleet.M, dtype=np.float64),
        np.ascontiguousarray(fleet.M_inv, dtype=np.float64),
        np.ascontiguousarray(fleet.D, dtype=np.float64),
        np.ascontiguousarray(fleet.quadratic, dtype=np.float64),
        bool(fleet.has_quadratic),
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


def _translate(problem: FleetProblem) -> tuple[_Params, Model, Model] | None:
    """Controller/plant parameters and the controller's and the plant's models, or None if something is not supported."""
    plant, ctrl = problem.plant, _base_controller(problem.controller)
    n = plant.fleet.n_agents
    prm = _Params(n)
    if not _translate_faults(problem, prm):
        return None
    unc = _uncertainty_code(plant.uncertainty)
    if unc is None:
        return None
    prm.ipar[_I_UNC], prm.ipar[_I_FRAME], prm.fpar[_F_UNC_SCALE] = unc[0], unc[1], unc[2]
    pf = _fleet_arrays(plant.fleet, n)  # type: ignore[arg-type]  # a FleetModel here (vehicle.fossen3)
    if pf is None:
        return None
    prm.ipar[_I_HASQ_P] = int(pf[4])
    fleet = _translate_controller(ctrl, n, prm)
    if not isinstance(fleet, FleetModel):
        return None
    cf = _fleet_arrays(fleet, n)
    if cf is None:
        return None
    prm.ipar[_I_HASQ_C] = int(cf[4])
    for arr in (prm.lam1, prm.lam2, prm.sigma, prm.beta, prm.alpha, prm.fpar, prm.vsig, prm.ffl):
        if not np.all(np.isfinite(arr)):
            return None
    return prm, Model(*cf[:4]), Model(*pf[:4])


def _translate_controller(ctrl: object, n: int, prm: _Params) -> object:
    """Fill the controller's part of ``prm``; the controller's fleet model, or None if not supported."""
    kind = type(ctrl)
    if kind in (DecentralizedDSC, ConsensusDSC, StateConsensusDSC):
        return _translate_dsc(ctrl, n, prm)
    if kind is ModelDependentTracking:
        assert isinstance(ctrl, ModelDependentTracking)
        fleet = ctrl.fleet
        sigma = _per_agent(ctrl.sigma, n)
        graphs = (ctrl.graph_a, ctrl.graph_b, ctrl.graph_c)
        if sigma is None or not all(_graph_ok(g, n) for g in graphs):
            return None
        prm.ipar[_I_CTRL] = CTRL_MODEL_DEPENDENT
        prm.ipar[_I_DAMPCOMP] = int(bool(ctrl.damping_compensation))
        prm.sigma = sigma
        for slot, g in enumerate(graphs):
            prm.graphs[slot] = g
        prm.n_xc = DOF
        return fleet
    return None


def _translate_dsc(ctrl: object, n: int, prm: _Params) -> object:
    """The DSC schemes' part of ``prm`` (gains, bound, then the scheme's own); their fleet model, or None."""
    fleet = ctrl.fleet  # type: ignore[attr-defined]
    gains = ctrl.gains  # type: ignore[attr-defined]
    b = _uncertainty_code(ctrl.bound)  # type: ignore[attr-defined]
    lam1, lam2 = _per_agent(gains.lambda1, n), _per_agent(gains.lambda2, n)
    if b is None or lam1 is None or lam2 is None:
        return None
    prm.ipar[_I_BOUND], prm.fpar[_F_BOUND_SCALE] = b[0], b[2]
    prm.lam1, prm.lam2 = lam1, lam2
    prm.fpar[_F_EPS] = float(gains.epsilon)
    if isinstance(ctrl, DecentralizedDSC):
        ok = _translate_decentralized(ctrl, n, prm)
    elif isinstance(ctrl, ConsensusDSC):
        ok = _translate_consensus(ctrl, n, prm)
    else:
        assert isinstance(ctrl, StateConsensusDSC)
        ok = _translate_state_consensus(ctrl, n, prm)
    return fleet if ok else None


def _translate_decentralized(ctrl: DecentralizedDSC, n: int, prm: _Params) -> bool:
    """The decentralized scheme's polar offsets (beta, alpha) per agent; False if their shape is not supported."""
    prm.ipar[_I_CTRL] = CTRL_DECENTRALIZED
    try:
        prm.beta = np.array(np.broadcast_to(np.asarray(ctrl.beta, dtype=np.float64), (n,)), order="C")
        prm.alpha = np.array(np.broadcast_to(np.asarray(ctrl.alpha, dtype=np.float64), (n,)), order="C")
    except (ValueError, TypeError):
        return False
    prm.n_xc = 0
    return True


def _translate_consensus(ctrl: ConsensusDSC, n: int, prm: _Params) -> bool:
    """The consensus generator's flags, gains, offsets and graph; False if not supported."""
    second = _SECOND.get(str(ctrl.second_derivative))
    norm = _NORM.get(str(ctrl.consensus.norm))
    sigma = _per_agent(ctrl.sigma, n)
    if second is None or norm is None or sigma is None or not _graph_ok(ctrl.graph, n):
        return False
    prm.ipar[_I_CTRL] = CTRL_CONSENSUS
    prm.ipar[_I_SECOND], prm.ipar[_I_NORM] = second, norm
    prm.fpar[_F_XI1] = float(ctrl.consensus.xi1)
    prm.fpar[_F_XI2] = float(ctrl.consensus.xi2)
    prm.fpar[_F_SMOOTH] = float(ctrl.consensus.smoothing)
    prm.fpar[_F_GAMMA] = float(ctrl.filter_time_constant)
    prm.sigma = sigma
    prm.graphs[0] = ctrl.graph
    prm.n_xc = 2 * DOF if second == SECOND_FILTER else DOF  # z1d (and its filtered rate)
    return True


def _translate_state_consensus(ctrl: StateConsensusDSC, n: int, prm: _Params) -> bool:
    """The state-consensus scheme's gains, offsets and graph; False if not supported."""
    sigma = _per_agent(ctrl.sigma, n)
    if sigma is None or not _graph_ok(ctrl.graph, n):
        return False
    prm.ipar[_I_CTRL] = CTRL_STATE_CONSENSUS
    prm.fpar[_F_ALPHA1] = float(ctrl.alpha1)
    prm.fpar[_F_ALPHA2] = float(ctrl.alpha2)
    prm.sigma = sigma
    prm.graphs[0] = ctrl.graph
    prm.n_xc = DOF
    return True


def _base_controller(ctrl: object) -> object:
    """The healthy controller tau_H (the base of a fault-tolerant wrapper)."""
    return ctrl.base if type(ctrl) is FaultTolerantDSC else ctrl


def _fault_reason(problem: FleetProblem) -> str | None:
    """Why the fault-tolerant wrapper or the actuator stage of ``problem`` is not supported, or None."""
    n = problem.plant.fleet.n_agents
    ctrl = problem.controller
    if type(ctrl) is FaultTolerantDSC:
        base = ctrl.base
        if type(base) not in (DecentralizedDSC, ConsensusDSC, StateConsensusDSC):
            return f"FaultTolerantDSC around {type(base).__name__} has no compiled implementation"
        if type(ctrl.fdi) is not FDIModel or ctrl.fdi.n_agents != n:
            return f"FDI model {type(ctrl.fdi).__name__} is not supported by the compiled kernel"
    act = getattr(problem, "actuator", None)
    if act is not None:
        if type(act) is not FaultyActuators:
            return f"actuator stage {type(act).__name__} has no compiled implementation (only FaultyActuators)"
        if act.n_agents != n or act.frame not in _ACT_FRAME:
            return "actuator stage options are not supported by the compiled kernel"
        for f in act.faults:
            if f.kind not in _FAULT_KIND:
                return f"actuator fault kind {f.kind!r} has no compiled implementation"
            if f.kind == "loe" and f.effectiveness is not None:
                return "time-varying LOE effectiveness expressions (actuator stage) have no compiled implementation"
    return None


def _translate_faults(problem: FleetProblem, prm: _Params) -> bool:
    """Fill the fault-tolerant and actuator-stage parts of ``prm``; False if not supported."""
    if _fault_reason(problem) is not None:
        return False
    n = problem.plant.fleet.n_agents
    ctrl = problem.controller
    if isinstance(ctrl, FaultTolerantDSC):
        prm.ipar[_I_FTC] = FTC_STACKED if ctrl.stacked else FTC_PER_AGENT
        prm.fpar[_F_DELTA1] = float(ctrl.delta1)
        prm.fpar[_F_DELTA2] = float(ctrl.delta2)
        for r in ctrl.fdi.reports:
            f_hat = np.asarray(r.severity, dtype=np.float64)
            prm.det_at[r.agent - 1] = float(r.detected_at)
            prm.vsig[r.agent - 1] = 1.0 - f_hat.max()  # FaultTolerantDSC.compensation: 1 - f_hat.max(axis=1)
    act = problem.actuator
    if isinstance(act, FaultyActuators):
        prm.ipar[_I_ACT] = _ACT_FRAME[act.frame]
        if act.limits is not None:
            prm.ipar[_I_LIMITS] = 1
            prm.lim_lo = np.ascontiguousarray(act.limits.lower, dtype=np.float64)
            prm.lim_hi = np.ascontiguousarray(act.limits.upper, dtype=np.float64)
            if prm.lim_lo.shape != (n, DOF) or prm.lim_hi.shape != (n, DOF):
                return False
        if act.held is not None:
            held = np.asarray(act.held, dtype=np.float64)
            if held.shape != (n, DOF):
                return False
            prm.held = np.ascontiguousarray(held)
        nf = len(act.faults)
        prm.fint = np.zeros((nf, _N_FINT), dtype=np.int64)
        prm.ffl = np.zeros((nf, _N_FFL))
        for j, f in enumerate(act.faults):
            prm.fint[j, _FI_AGENT] = f.agent - 1
            prm.fint[j, _FI_KIND] = _FAULT_KIND[f.kind]
            prm.fint[j, _FI_MAX] = int(f.hard_over == "max")
            for a in f.actuators:
                prm.fint[j, _FI_ACT + a] = 1
            prm.ffl[j, _FF_ONSET] = float(f.onset)
            prm.ffl[j, _FF_EFF] = 1.0 - f.severity if f.kind == "loe" else 1.0
    return True


def _integrator_ok(integrator: object) -> bool:
    if not isinstance(integrator, ExplicitRK):
        return False
    s = len(integrator.c)
    if s < 1 or len(integrator.b) != s or len(integrator.a) != s:
        return False
    return all(len(row) <= i for i, row in enumerate(integrator.a))


def _static_reason(problem: FleetProblem, integrator: object | None = None) -> str | None:
    """The checks of :func:`unsupported_reason` before the parameter translation."""
    if not numba_available():
        return "numba is not installed (pip install 'shoal[fast]')"
    if integrator is not None and not _integrator_ok(integrator):
        return f"integrator {getattr(integrator, 'name', integrator)!r} is not a fixed-step explicit Runge-Kutta method"
    why = _fault_reason(problem)
    if why is not None:
        return why
    ctrl = _base_controller(problem.controller)
    if type(ctrl) not in (DecentralizedDSC, ConsensusDSC, StateConsensusDSC, ModelDependentTracking):
        return f"controller {type(ctrl).__name__} has no compiled implementation"
    own_events = getattr(ctrl, "event_times", None)
    if callable(own_events) and own_events():  # pragma: no cover - none of the supported base controllers switches
        return "switching events of the base controller have no compiled implementation"
    models = (("plant uncertainty", problem.plant.uncertainty), ("controller bound", getattr(ctrl, "bound", None)))
    for what, model in models:
        if model is not None and _uncertainty_code(model) is None:
            name = type(model).__name__
            return f"{what} {name} has no compiled implementation (only NoUncertainty and ThesisUncertainty)"
    return None


def unsupported_reason(problem: FleetProblem, integrator: object | None = None) -> str | None:
    """Why :func:`~shoal.sim.engines.scalar.simulate_fast` cannot run ``problem`` (and ``integrator``), or None if it can.

    Fault-tolerant wrappers and actuator stages other than
    :class:`FaultTolerantDSC` (around a DSC scheme) and :class:`FaultyActuators`
    (without time-varying effectiveness) are not supported.
    """
    why = _static_reason(problem, integrator)
    if why is not None:
        return why
    why = scalar_onboard.unsupported_reason(problem.onboard)
    if why is not None:
        return why
    try:
        ok = _translate(problem) is not None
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
