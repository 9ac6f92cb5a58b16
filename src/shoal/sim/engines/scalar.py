"""Compiled (numba) fast path of the fixed-step simulation.

:func:`simulate_fast` runs exactly the closed loop of
:func:`shoal.sim.simulate._simulate_fixed` -- same Butcher-tableau stages,
same controller and plant arithmetic up to the order of a few floating-point
operations -- but with the whole time loop inside one ``numba.njit`` kernel
written with scalar loops, so the per-step numpy overhead on (N, 3) arrays
disappears.

The controller dataclass is translated once into plain arrays and scalars
(gains, adjacency/Laplacian, pinning, offsets, mass matrices, damping,
quadratic coefficients) plus integer mode flags; the kernel is one generic
function switching on those flags.  The reference trajectory is sampled
beforehand, vectorised, exactly as the numpy path does.

numba is optional: without it :func:`supports` is ``False`` and
:func:`simulate_fast` returns ``None``, and the caller uses the numpy path.

Supported: :class:`~shoal.control.schemes.DecentralizedDSC`,
:class:`~shoal.control.schemes.ConsensusDSC` (every ``second_derivative``,
``norm``, ``initial`` and scheme name), :class:`~shoal.control.schemes.StateConsensusDSC`,
:class:`~shoal.control.model_dependent.ModelDependentTracking` (both
``damping_compensation`` values, every ``initial_estimate``);
:class:`~shoal.vehicles.uncertainty.NoUncertainty` and
:class:`~shoal.vehicles.uncertainty.ThesisUncertainty` (either frame) as the
plant uncertainty and as the controller's bound; linear and quadratic
damping; any explicit Runge-Kutta tableau.

Faults: :class:`~shoal.control.fault_tolerant.FaultTolerantDSC` wrapping any
of the DSC schemes above (per-agent and stacked compensation; the
:class:`~shoal.faults.fdi.FDIModel` reports become per-agent arrays of
detection time and varsigma), and :class:`~shoal.faults.actuator.FaultyActuators`
as the actuator stage (any controller) with constant-severity LOE, float,
lock-in-place and hard-over faults, actuator limits, body or earth frame.
Switching events are handled exactly as in ``_simulate_fixed``: on the step
grid (``events_snapped`` in the metadata when moved), lock-in-place values
captured at the start of the event step, switching signals evaluated at the
stage times ``t_k + c_i h (1 - 1e-9)``.

Communication network: with a non-ideal ``problem.network`` the controllers' disagreements
come through :mod:`shoal.sim.engines.scalar_network` (every key of ``[network]``; the numpy engine's
run to round-off, the same counter-based draws); without one the kernel is compiled
without any network code (its arguments are ``None``).

Not supported (``None``): LOE faults with a time-varying ``effectiveness``
expression, any other actuator stage or fault-tolerant wrapper (including
subclasses), :class:`FaultTolerantDSC` around
:class:`~shoal.control.model_dependent.ModelDependentTracking`,
:class:`~shoal.vehicles.uncertainty.ExpressionUncertainty`, adaptive
integrators, and any other controller class (including subclasses).
"""

from __future__ import annotations

import importlib.util
import inspect
from collections.abc import Callable, Sequence
from types import CodeType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.control.model_dependent import ModelDependentTracking
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC, StateConsensusDSC
from shoal.errors import SimulationError
from shoal.faults.actuator import FaultyActuators
from shoal.faults.fdi import FDIModel
from shoal.graphs.graph import CommGraph
from shoal.models import consensus, dsc, faults, fossen3, tracking, uncertainty
from shoal.models.compiled import register_models
from shoal.sim.engines import scalar_network, scalar_onboard
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed
from shoal.sim.engines.kernel_tables import (  # the mode flags and table indices (importable from here too)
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
    ACT_BODY,  # noqa: F401 (not read here: importable from here as before)
    ACT_EARTH,
    ACT_NONE,
    CTRL_CONSENSUS,
    CTRL_DECENTRALIZED,
    CTRL_MODEL_DEPENDENT,
    CTRL_STATE_CONSENSUS,
    FAULT_FLOAT,
    FAULT_HARD_OVER,  # noqa: F401 (not read here: importable from here as before)
    FAULT_LOCK,
    FAULT_LOE,
    FRAME_BODY_FORCE,  # noqa: F401 (not read here: importable from here as before)
    FRAME_EARTH_ACCELERATION,
    FTC_NONE,
    FTC_PER_AGENT,
    FTC_STACKED,
    NORM_COMPONENT,  # noqa: F401 (not read here: importable from here as before)
    NORM_VECTOR,
    SECOND_ANALYTIC,
    SECOND_FILTER,
    SECOND_ZERO,  # noqa: F401 (not read here: importable from here as before)
    UNC_NONE,
    UNC_THESIS,
)
from shoal.sim.engines.layout import COL_ETA, COL_NU, COL_PSI, COL_XC, DOF
from shoal.sim.integrators import ExplicitRK
from shoal.sim.problem import FleetProblem
from shoal.sim.result import Result, divergence_message
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import NoUncertainty, ThesisUncertainty

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["numba_available", "simulate_fast", "supports", "unsupported_reason"]


# ---------------------------------------------------------------- the kernel's records
class Stepper(NamedTuple):
    """How the kernel steps: step times, Runge-Kutta tableau, events, recording and divergence."""

    times: FloatArray  # (n_steps + 1,) the step times t_k
    h: float  # the step
    a: FloatArray  # (s, s) the tableau's matrix, rows padded with zeros
    b: FloatArray  # (s,) its weights
    c_sw: FloatArray  # (s,) stage times of the switching signals, from the left at stage ends (_tableau)
    left: float  # 1 - 1e-9: a record's switching signals are evaluated at t_k + h * left
    is_event: IntArray  # (n_steps,) 1 where a switching event starts the step (lock-in-place capture)
    record_every: int  # a record every record_every steps
    threshold: float  # divergence: a state component with |x| >= threshold stops the run
    k_first: int  # the first step this call takes (-1: from the start, with the initial record)
    k_last: int  # the step this call stops before (n_steps: to the end)
    cmd: FloatArray  # (N, DOF) a thrust command from outside, in place of the controllers' (when has_cmd)
    has_cmd: int  # 1: ``cmd`` replaces the controllers' command (the known current's feed-forward too)


class LeaderSamples(NamedTuple):
    """The virtual leader sampled before the loop: p, v, a at every stage (n_steps, s, DOF), and at the
    recording instants (n_steps + 1, DOF) (:func:`_reference_samples`)."""

    P: FloatArray
    V: FloatArray
    A: FloatArray
    LP: FloatArray
    LV: FloatArray
    LA: FloatArray


class Graphs(NamedTuple):
    """The graph slots of :func:`_k_disagree` (:func:`_graph_arrays`): dense Laplacians ``lap`` (slots, N, N) or
    CSR rows ``rp``, columns ``ci`` and values ``cv`` (the other storage empty), pinning ``pin`` (slots, N)."""

    lap: FloatArray
    pin: FloatArray
    rp: IntArray
    ci: IntArray
    cv: FloatArray


class Laws(NamedTuple):
    """The run's mode flags and parameters (controller, plant uncertainty, actuator stage: the ``_I_*`` and
    ``_F_*`` indices) and the controller's per-agent gains (N, DOF), offsets (N, DOF), decentralized offsets
    (N,) and graphs."""

    ipar: IntArray
    fpar: FloatArray
    lam1: FloatArray
    lam2: FloatArray
    sigma: FloatArray
    beta: FloatArray
    alpha: FloatArray
    graphs: Graphs


class Model(NamedTuple):
    """A fleet's vehicle model as stacked tables (:func:`shoal.models.fossen3.from_tables`): inertia, its
    inverse and the linear damping (N, DOF, DOF), the quadratic damping derivatives (N, 9)."""

    M: FloatArray
    Minv: FloatArray
    D: FloatArray
    q: FloatArray


class Reports(NamedTuple):
    """What the FDI tells the fault-tolerant compensation, per agent: detection time (inf: never) and
    varsigma; the on-board FDI (:mod:`shoal.sim.engines.scalar_onboard`) overwrites them during the run."""

    det_at: FloatArray
    vsig: FloatArray


class Actuators(NamedTuple):
    """The plant's actuator stage: limits (N, DOF), lock-in-place values (N, DOF; NaN: none yet, captured in
    place at the events), the fault tables (faults, ``_N_FINT``) and (faults, ``_N_FFL``)."""

    lim_lo: FloatArray
    lim_hi: FloatArray
    held: FloatArray
    fint: IntArray
    ffl: FloatArray


class Records(NamedTuple):
    """The recorded samples (preallocated, :func:`_n_records` rows): (rows, N, DOF) each, ``t`` (rows,),
    ``leader`` (rows, DOF); the fields of :class:`~shoal.sim.result.Result`."""

    eta: FloatArray
    nu: FloatArray
    tau: FloatArray
    tau_applied: FloatArray
    z1d: FloatArray
    z1d_dot: FloatArray
    u: FloatArray
    t: FloatArray
    leader: FloatArray


class Outputs(NamedTuple):
    """Where one controller evaluation writes: thrust, desired trajectory and rate, virtual control
    (N, DOF) and the controller states' derivative ``xcd`` (N, n_xc) (the kernel's buffers or a record row)."""

    tau: FloatArray
    xcd: FloatArray
    z1d: FloatArray
    z1d_dot: FloatArray
    u: FloatArray


class Scratch(NamedTuple):
    """Work buffers (N, DOF) of :func:`_k_control` (``zdd``: desired acceleration, ``w1..w3``) and of
    :func:`_k_ftc` (``s2``: the sliding surface)."""

    zdd: FloatArray
    w1: FloatArray
    w2: FloatArray
    w3: FloatArray
    s2: FloatArray


def numba_available() -> bool:
    """True if numba can be imported (without importing it)."""
    return importlib.util.find_spec("numba") is not None


# ---------------------------------------------------------------- translation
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
    pf = _fleet_arrays(plant.fleet, n)
    if pf is None:
        return None
    prm.ipar[_I_HASQ_P] = int(pf[4])

    def set_graph(slot: int, g: CommGraph) -> None:
        prm.graphs[slot] = g

    kind = type(ctrl)
    if kind in (DecentralizedDSC, ConsensusDSC, StateConsensusDSC):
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
            prm.ipar[_I_CTRL] = CTRL_DECENTRALIZED
            try:
                prm.beta = np.array(np.broadcast_to(np.asarray(ctrl.beta, dtype=np.float64), (n,)), order="C")
                prm.alpha = np.array(np.broadcast_to(np.asarray(ctrl.alpha, dtype=np.float64), (n,)), order="C")
            except (ValueError, TypeError):
                return None
            prm.n_xc = 0
        elif isinstance(ctrl, ConsensusDSC):
            second = _SECOND.get(str(ctrl.second_derivative))
            norm = _NORM.get(str(ctrl.consensus.norm))
            sigma = _per_agent(ctrl.sigma, n)
            if second is None or norm is None or sigma is None or not _graph_ok(ctrl.graph, n):
                return None
            prm.ipar[_I_CTRL] = CTRL_CONSENSUS
            prm.ipar[_I_SECOND], prm.ipar[_I_NORM] = second, norm
            prm.fpar[_F_XI1] = float(ctrl.consensus.xi1)
            prm.fpar[_F_XI2] = float(ctrl.consensus.xi2)
            prm.fpar[_F_SMOOTH] = float(ctrl.consensus.smoothing)
            prm.fpar[_F_GAMMA] = float(ctrl.filter_time_constant)
            prm.sigma = sigma
            set_graph(0, ctrl.graph)
            prm.n_xc = 2 * DOF if second == SECOND_FILTER else DOF  # z1d (and its filtered rate)
        else:
            assert isinstance(ctrl, StateConsensusDSC)
            sigma = _per_agent(ctrl.sigma, n)
            if sigma is None or not _graph_ok(ctrl.graph, n):
                return None
            prm.ipar[_I_CTRL] = CTRL_STATE_CONSENSUS
            prm.fpar[_F_ALPHA1] = float(ctrl.alpha1)
            prm.fpar[_F_ALPHA2] = float(ctrl.alpha2)
            prm.sigma = sigma
            set_graph(0, ctrl.graph)
            prm.n_xc = DOF
    elif kind is ModelDependentTracking:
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
            set_graph(slot, g)
        prm.n_xc = DOF
    else:
        return None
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
    """Why :func:`simulate_fast` cannot run ``problem`` (and ``integrator``), or None if it can.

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
    """True if :func:`simulate_fast` can run ``problem`` (and ``integrator``, if given).

    False whenever numba is not installed; see :func:`unsupported_reason`.
    """
    return unsupported_reason(problem, integrator) is None


# ---------------------------------------------------------------- the kernel
# Plain Python functions at module level.  ``_build_kernel`` imports numba
# (lazily: importing this module does not) and replaces each of these names
# in the module namespace by its ``numba.njit(cache=True)`` dispatcher, so
# that the kernels call each other compiled and are cached on disk.
# Closures are avoided on purpose: numba cannot cache them.
#
# The arguments are the records above (named tuples: numba types each by its fields, so
# a run of another size or controller reuses the compiled kernel).  Loops over the DOF
# components run to ``DOF`` (a module global: a compile-time constant for numba); the
# calls of the model functions of :mod:`shoal.models.fossen3`, which take and return the
# components as tuples, and the rotation in yaw (``psi = eta[COL_PSI]``) are written out
# for the 3-DOF model (surge, sway, yaw): they are the vehicle model's, and another
# model needs its own plant functions and kernel anyway.


def _k_disagree(g: Any, slot: Any, vals: Any, l0: Any, l1: Any, l2: Any, out: Any) -> None:
    """out_i = sum_j L_ij x_j + a_i0 (x_i - x_0)  (CommGraph.disagreement); ``g``: :class:`Graphs`.

    Two storages of the Laplacian of graph ``slot``: dense ``lap[slot]``
    (O(N^2) per call), or CSR (``rp.shape[1] > 0``: row pointers ``rp[slot]``,
    column indices ``ci[slot]``, values ``cv[slot]`` of the nonzero entries,
    diagonal included, columns ascending), linear in the number of edges.
    Both add the nonzero products in the same (column) order, so they agree
    to the bit up to the sign of a zero.  The leader's value (l0, l1, l2) and the
    sums are the 3-DOF model's components.
    """
    lap, pin, rp, ci, cv = g
    n = vals.shape[0]
    csr = rp.shape[1] > 0
    for i in range(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        if csr:
            for k in range(rp[slot, i], rp[slot, i + 1]):
                j = ci[slot, k]
                lij = cv[slot, k]
                s0 += lij * vals[j, 0]
                s1 += lij * vals[j, 1]
                s2 += lij * vals[j, 2]
        else:
            for j in range(n):
                lij = lap[slot, i, j]
                s0 += lij * vals[j, 0]
                s1 += lij * vals[j, 1]
                s2 += lij * vals[j, 2]
        p = pin[slot, i]
        out[i, 0] = s0 + p * (vals[i, 0] - l0)
        out[i, 1] = s1 + p * (vals[i, 1] - l1)
        out[i, 2] = s2 + p * (vals[i, 2] - l2)


def _k_take(ex: Any, ich: Any, out: Any) -> None:
    """out = ex[ich]: the disagreement of the controller's channel ``ich`` through the network
    (computed by ``scalar_network._n_exchange`` before the evaluation)."""
    for i in range(out.shape[0]):
        for d in range(DOF):
            out[i, d] = ex[ich, i, d]


def _k_received(g: Any, slot: Any, vals: Any, l0: Any, l1: Any, l2: Any, net: Any, ich: Any, out: Any) -> None:
    """out = what the controller's channel ``ich`` receives: the disagreement of ``vals`` over graph
    ``slot`` of ``g`` with the leader's value (l0, l1, l2) (:func:`_k_disagree`) without a network
    (``net`` None, the other branch pruned at compile time), else the channel's disagreement through the
    network (:func:`_k_take` of ``net[A_EX]``, computed by ``scalar_network._n_exchange``)."""
    if net is None:
        _k_disagree(g, slot, vals, l0, l1, l2, out)
    else:
        _k_take(net[scalar_network.A_EX], ich, out)


def _k_control(Xc: Any, X: Any, t: Any, tn: Any, at_step: Any, lp: Any, lv: Any, la: Any, law: Any, mc: Any, out: Any,
               scr: Any, net: Any) -> None:  # fmt: skip
    """The controllers' evaluation at time ``t``: ControlOutput without S2 into ``out`` (:class:`Outputs`).

    This is the one place where :func:`_k_run` names its controllers: the generated kernel of a
    compiled block (:mod:`shoal.sim.engines.codegen`) runs the same ``_k_run`` source with its own
    ``_k_control`` of this signature (``t`` is the time a block's ``step`` gets; the built-in laws
    are time-invariant).  With a network, every channel is exchanged first (``_n_exchange``); then
    the laws of :mod:`shoal.models`: this function only gathers each agent's inputs (own state, the
    graph sums of what it receives) and stores the outputs.

    ``Xc``: the state the controllers compute from (the on-board view), ``X``: the true state (its
    positions set the links' ranges); ``tn``, ``at_step``: the network's time of this evaluation and
    whether it is a step's first (``NetworkContext.update``); ``lp``, ``lv``, ``la``: the leader
    (DOF,); ``law``: :class:`Laws`; ``mc``: the controller's :class:`Model`; ``scr``:
    :class:`Scratch`.  ``net``: None (the graph's disagreements; numba compiles the None case
    without the network branches) or the arrays of :mod:`shoal.sim.engines.scalar_network`.
    """
    if net is not None:
        scalar_network._n_exchange(Xc, X, tn, at_step, lp, lv, law, net)
    X = Xc  # from here on the laws read the controller's view, never the true state
    ipar, fpar, lam1, lam2, sigma, beta, alpha, g = law
    tau, xcd, z1d, z1dd, u = out
    zdd, w1, w2, w3 = scr.zdd, scr.w1, scr.w2, scr.w3
    n = X.shape[0]
    ctrl = ipar[_I_CTRL]
    if ctrl == CTRL_MODEL_DEPENDENT:  # ---------------- ModelDependentTracking (tracking.ren_cao_thrust)
        # w1 = eta - sigma, w2 = q_dot - vhat, u = vhat (scratch); xcd = vhat_dot; w3 = -tau1; zdd = -tau2
        for i in range(n):
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            qd0, qd1, qd2 = fossen3.to_earth(c, s, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
            for d in range(DOF):
                w1[i, d] = X[i, COL_ETA + d] - sigma[i, d]
            w2[i, 0] = qd0 - X[i, COL_XC]
            w2[i, 1] = qd1 - X[i, COL_XC + 1]
            w2[i, 2] = qd2 - X[i, COL_XC + 2]
            for d in range(DOF):
                u[i, d] = X[i, COL_XC + d]
        _k_received(g, 1, u, lv[0], lv[1], lv[2], net, 0, xcd)
        _k_received(g, 0, w1, lp[0], lp[1], lp[2], net, 1, w3)
        _k_received(g, 2, w2, 0.0, 0.0, 0.0, net, 2, zdd)
        dcomp = 1.0 if ipar[_I_DAMPCOMP] != 0 else 0.0
        for i in range(n):
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            p = fossen3.from_tables(mc.M, mc.Minv, mc.D, mc.q, i)
            nu = (X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
            for d in range(DOF):
                xcd[i, d] = -xcd[i, d]
            t12 = (-w3[i, 0] + -zdd[i, 0], -w3[i, 1] + -zdd[i, 1], -w3[i, 2] + -zdd[i, 2])
            vhat = (X[i, COL_XC], X[i, COL_XC + 1], X[i, COL_XC + 2])
            ta = tracking.ren_cao_thrust(p, dcomp, c, s, nu, vhat, (xcd[i, 0], xcd[i, 1], xcd[i, 2]), t12)
            tau[i, 0], tau[i, 1], tau[i, 2] = ta
            u[i, 0], u[i, 1], u[i, 2] = tracking.commanded_acceleration(p, c, s, nu, ta)
            for d in range(DOF):
                z1d[i, d] = lp[d] + sigma[i, d]
                z1dd[i, d] = lv[d]
        return
    # ---------------- DSC-based schemes: desired trajectory first
    if ctrl == CTRL_DECENTRALIZED:  # tracking.polar_offset
        for i in range(n):
            th = lp[2] + alpha[i]
            z = tracking.polar_offset(lp[0], lp[1], lp[2], lv[0], lv[1], lv[2], la[0], la[1], la[2],
                                      beta[i], np.cos(th), np.sin(th))  # fmt: skip
            z1d[i, 0], z1d[i, 1], z1d[i, 2] = z[0], z[1], z[2]
            z1dd[i, 0], z1dd[i, 1], z1dd[i, 2] = z[3], z[4], z[5]
            zdd[i, 0], zdd[i, 1], zdd[i, 2] = z[6], z[7], z[8]
    elif ctrl == CTRL_CONSENSUS:  # consensus generator (3.2.6)
        xi1 = fpar[_F_XI1]
        xi2 = fpar[_F_XI2]
        sm = fpar[_F_SMOOTH]
        vec = ipar[_I_NORM] == NORM_VECTOR
        for i in range(n):
            for d in range(DOF):
                z1d[i, d] = X[i, COL_XC + d]
                w1[i, d] = z1d[i, d] - sigma[i, d]
        _k_received(g, 0, w1, lp[0], lp[1], lp[2], net, 0, w2)  # w2 = e
        for i in range(n):
            if vec:
                gv, _ = consensus.vector_factors(w2[i, 0], w2[i, 1], w2[i, 2], sm)
                for d in range(DOF):
                    z1dd[i, d] = consensus.desired_rate(xi1, xi2, w2[i, d], gv)
            else:
                for d in range(DOF):
                    z1dd[i, d] = consensus.desired_rate(xi1, xi2, w2[i, d], consensus.component_factor(w2[i, d], sm))
        second = ipar[_I_SECOND]
        if second == SECOND_ANALYTIC:
            _k_received(g, 0, z1dd, lv[0], lv[1], lv[2], net, 1, w3)  # w3 = e_dot
            for i in range(n):
                if vec:
                    e = (w2[i, 0], w2[i, 1], w2[i, 2])
                    gv, hh = consensus.vector_factors(e[0], e[1], e[2], sm)
                    a = consensus.desired_accel_vector(xi1, xi2, e, (w3[i, 0], w3[i, 1], w3[i, 2]), gv, hh)
                    zdd[i, 0], zdd[i, 1], zdd[i, 2] = a
                else:
                    for d in range(DOF):
                        gc = consensus.component_factor(w2[i, d], sm)
                        zdd[i, d] = consensus.desired_accel_component(xi1, xi2, sm, w3[i, d], gc)
                for d in range(DOF):
                    xcd[i, d] = z1dd[i, d]
        elif second == SECOND_FILTER:  # controller states: z1d, then the filtered rate
            gam = fpar[_F_GAMMA]
            for i in range(n):
                for d in range(DOF):
                    zdd[i, d] = consensus.filter_rate(z1dd[i, d], X[i, COL_XC + DOF + d], gam)
                    xcd[i, d] = z1dd[i, d]
                    xcd[i, DOF + d] = zdd[i, d]
        else:
            for i in range(n):
                for d in range(DOF):
                    zdd[i, d] = 0.0
                    xcd[i, d] = z1dd[i, d]
    else:  # ctrl == CTRL_STATE_CONSENSUS, StateConsensusDSC
        a1 = fpar[_F_ALPHA1]
        a2 = fpar[_F_ALPHA2]
        for i in range(n):
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            w3[i, 0], w3[i, 1], w3[i, 2] = fossen3.to_earth(c, s, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
            for d in range(DOF):
                z1d[i, d] = X[i, COL_XC + d]
                w1[i, d] = X[i, COL_ETA + d] - sigma[i, d]
        _k_received(g, 0, w1, lp[0], lp[1], lp[2], net, 0, z1dd)
        _k_received(g, 0, w3, lv[0], lv[1], lv[2], net, 1, zdd)
        for i in range(n):
            for d in range(DOF):
                z1dd[i, d] = consensus.state_rates(a1, z1dd[i, d])
                zdd[i, d] = consensus.state_rates(a2, zdd[i, d])
                xcd[i, d] = z1dd[i, d]
    # ---------------- the DSC law (dsc.dsc_u, dsc.body_command, fossen3.inverse_dynamics)
    inv_2eps = 1.0 / (2.0 * fpar[_F_EPS])
    bscale = fpar[_F_BOUND_SCALE]
    for i in range(n):
        psi = X[i, COL_PSI]
        c = np.cos(psi)
        s = np.sin(psi)
        n0, n1, n2 = X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2]
        z2 = fossen3.to_earth(c, s, n0, n1, n2)
        rho = uncertainty.thesis_bound(bscale, psi)
        for d in range(DOF):
            u[i, d] = dsc.dsc_u(
                X[i, COL_ETA + d], z2[d], z1d[i, d], z1dd[i, d], zdd[i, d], lam1[i, d], lam2[i, d], rho[d], inv_2eps
            )
        ab0, ab1, ab2 = dsc.body_command(c, s, n0, n1, n2, u[i, 0], u[i, 1], u[i, 2])
        tau[i, 0], tau[i, 1], tau[i, 2] = fossen3.inverse_dynamics(
            fossen3.from_tables(mc.M, mc.Minv, mc.D, mc.q, i), n0, n1, n2, ab0, ab1, ab2
        )


def _k_sumsq_block(A: Any, start: Any, m: Any) -> Any:
    """sum of A.ravel()[start:start+m] ** 2 for m <= 128, in numpy's pairwise order (see _k_sumsq)."""
    if m < 8:
        res = 0.0
        for j in range(start, start + m):
            v = A[j // DOF, j % DOF]
            res += v * v
        return res
    if m <= 128:
        r0 = r1 = r2 = r3 = r4 = r5 = r6 = r7 = 0.0
        stop = start + m - (m % 8)
        for j in range(start, stop, 8):
            v0 = A[j // DOF, j % DOF]
            v1 = A[(j + 1) // DOF, (j + 1) % DOF]
            v2 = A[(j + 2) // DOF, (j + 2) % DOF]
            v3 = A[(j + 3) // DOF, (j + 3) % DOF]
            v4 = A[(j + 4) // DOF, (j + 4) % DOF]
            v5 = A[(j + 5) // DOF, (j + 5) % DOF]
            v6 = A[(j + 6) // DOF, (j + 6) % DOF]
            v7 = A[(j + 7) // DOF, (j + 7) % DOF]
            if j == start:
                r0, r1, r2, r3 = v0 * v0, v1 * v1, v2 * v2, v3 * v3
                r4, r5, r6, r7 = v4 * v4, v5 * v5, v6 * v6, v7 * v7
            else:
                r0 += v0 * v0
                r1 += v1 * v1
                r2 += v2 * v2
                r3 += v3 * v3
                r4 += v4 * v4
                r5 += v5 * v5
                r6 += v6 * v6
                r7 += v7 * v7
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        for j in range(stop, start + m):
            v = A[j // DOF, j % DOF]
            res += v * v
        return res


def _k_sumsq(A: Any, start: Any, m: Any) -> Any:
    """sum of A.ravel()[start:start+m] ** 2 for a C-contiguous (N, 3) ``A``, in numpy's pairwise order.

    ``np.sum(A * A)`` over the whole array is ``_k_sumsq(A, 0, A.size)``: numpy
    sums blocks of fewer than 8 elements left to right, blocks of up to 128
    with 8 interleaved accumulators, and halves (at multiples of 8) above.
    """
    if m <= 128:
        return _k_sumsq_block(A, start, m)
    # above 128: numpy halves (at multiples of 8) recursively; an explicit stack of
    # (start, length, partial) frames, since numba cannot cache recursive functions
    f_start = np.empty(64, dtype=np.int64)
    f_len = np.empty(64, dtype=np.int64)
    f_part = np.empty(64)
    f_stage = np.zeros(64, dtype=np.int64)
    top = 0
    f_start[0], f_len[0], f_stage[0] = start, m, 0
    result = 0.0
    while top >= 0:
        ln = f_len[top]
        if ln <= 128 or f_stage[top] == 2:
            val = _k_sumsq_block(A, f_start[top], ln) if ln <= 128 else f_part[top]
            top -= 1
            if top < 0:
                result = val
            elif f_stage[top] == 1:  # the first half is done: keep it, descend into the second
                f_part[top] = val
            else:  # the second half is done
                f_part[top] = f_part[top] + val
                f_stage[top] = 2
            continue
        n2 = ln // 2
        n2 -= n2 % 8
        if f_stage[top] == 0:
            f_stage[top] = 1
            nxt_start, nxt_len = f_start[top], n2
        else:
            f_stage[top] = 3
            nxt_start, nxt_len = f_start[top] + n2, ln - n2
        top += 1
        f_start[top], f_len[top], f_stage[top] = nxt_start, nxt_len, 0
    return result


def _k_reported(t: Any, det_at: Any) -> Any:
    """True if the FDI has reported a fault of some agent by time t (the compensation is on)."""
    for i in range(det_at.shape[0]):
        if t >= det_at[i]:
            return True
    return False


def _k_ftc(X: Any, t: Any, ipar: Any, fpar: Any, lam1: Any, fdi: Any, z1d: Any, z1dd: Any, tau: Any, s2: Any) -> None:
    """Add the fault-tolerant compensation tau_C at time t to the body thrust ``tau`` (FaultTolerantDSC).

    ``z1d``, ``z1dd`` are the desired trajectory and its rate the DSC law used (of the
    :class:`Outputs`); S2 is recomputed from them into the scratch ``s2``.  ``ipar``, ``fpar``,
    ``lam1``: those of the :class:`Laws`; ``fdi``: :class:`Reports`.  Only the arrays it reads:
    every array of an argument costs its reference count at each call.
    """
    det_at, vsig = fdi
    mode = ipar[_I_FTC]
    if mode == FTC_NONE:
        return
    n = X.shape[0]
    active = False
    for i in range(n):
        if t >= det_at[i]:
            active = True
    if not active:
        return
    d1 = fpar[_F_DELTA1]
    d2 = fpar[_F_DELTA2]
    for i in range(n):
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        z2 = fossen3.to_earth(c, s, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
        for d in range(DOF):
            s2[i, d] = dsc.surface(X[i, COL_ETA + d], z2[d], z1d[i, d], z1dd[i, d], lam1[i, d])
    if mode == FTC_STACKED:  # stacked (centralized) law on the whole fleet
        s_norm = np.sqrt(_k_sumsq(s2, 0, DOF * n))
        t_norm = np.sqrt(_k_sumsq(tau, 0, DOF * n))
        vs = 1.0
        for i in range(n):
            v = vsig[i] if t >= det_at[i] else 1.0
            if i == 0 or v < vs:
                vs = v
        gain = faults.compensation_gain(t_norm, s_norm, vs, d1, d2)
        for i in range(n):
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            e0, e1, e2 = fossen3.to_body(c, s, -s2[i, 0] * gain, -s2[i, 1] * gain, -s2[i, 2] * gain)
            tau[i, 0] = tau[i, 0] + e0
            tau[i, 1] = tau[i, 1] + e1
            tau[i, 2] = tau[i, 2] + e2
        return
    for i in range(n):  # per agent, only where a fault is reported
        if not (t >= det_at[i]):
            continue
        sn = faults.norm3(s2[i, 0], s2[i, 1], s2[i, 2])
        tn = faults.norm3(tau[i, 0], tau[i, 1], tau[i, 2])
        gain = faults.compensation_gain(tn, sn, vsig[i], d1, d2)
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        e0, e1, e2 = fossen3.to_body(c, s, -s2[i, 0] * gain, -s2[i, 1] * gain, -s2[i, 2] * gain)
        tau[i, 0] = tau[i, 0] + e0
        tau[i, 1] = tau[i, 1] + e1
        tau[i, 2] = tau[i, 2] + e2


def _k_actuate(X: Any, t: Any, ipar: Any, act: Any, tau: Any, out: Any) -> None:
    """Delivered body thrust ``out`` for the commanded ``tau`` at time t (FaultyActuators.__call__).

    ``act``: :class:`Actuators`.
    """
    lim_lo, lim_hi, held, fint, ffl = act
    mode = ipar[_I_ACT]
    n = X.shape[0]
    if mode == ACT_NONE:
        for i in range(n):
            for d in range(DOF):
                out[i, d] = tau[i, d]
        return
    nf = fint.shape[0]
    limits = ipar[_I_LIMITS] != 0
    for i in range(n):
        k0 = 1.0
        k1 = 1.0
        k2 = 1.0
        for j in range(nf):
            if fint[j, _FI_AGENT] != i or fint[j, _FI_KIND] != FAULT_LOE or t < ffl[j, _FF_ONSET]:
                continue
            v = ffl[j, _FF_EFF]
            if fint[j, _FI_ACT] != 0:
                k0 *= v
            if fint[j, _FI_ACT + 1] != 0:
                k1 *= v
            if fint[j, _FI_ACT + 2] != 0:
                k2 *= v
        t0, t1, t2 = tau[i, 0], tau[i, 1], tau[i, 2]
        if mode == ACT_EARTH:  # earth frame: R^T K R tau (the rotation in yaw)
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            b0 = k0 * (c * t0 - s * t1)
            b1 = k1 * (s * t0 + c * t1)
            b2 = k2 * t2
            o0 = c * b0 + s * b1
            o1 = -s * b0 + c * b1
            o2 = b2
        else:
            o0 = k0 * t0
            o1 = k1 * t1
            o2 = k2 * t2
        out[i, 0], out[i, 1], out[i, 2] = o0, o1, o2
        if limits:
            for d in range(DOF):
                v = out[i, d]
                if v < lim_lo[i, d]:
                    v = lim_lo[i, d]
                if v > lim_hi[i, d]:
                    v = lim_hi[i, d]
                out[i, d] = v
        for j in range(nf):
            kind = fint[j, _FI_KIND]
            if fint[j, _FI_AGENT] != i or kind == FAULT_LOE or t < ffl[j, _FF_ONSET]:
                continue
            for d in range(DOF):
                if fint[j, _FI_ACT + d] == 0:
                    continue
                if kind == FAULT_FLOAT:
                    out[i, d] = 0.0
                elif kind == FAULT_LOCK:
                    h = held[i, d]
                    out[i, d] = tau[i, d] if np.isnan(h) else h
                elif fint[j, _FI_MAX] != 0:
                    out[i, d] = lim_hi[i, d]
                else:
                    out[i, d] = lim_lo[i, d]


def _k_override(tau: Any, cmd: Any) -> None:
    """A command from outside replaces the controllers' (``tau`` (N, DOF) overwritten with ``cmd``)."""
    for i in range(tau.shape[0]):
        for d in range(DOF):
            tau[i, d] = cmd[i, d]


def _k_capture(t: Any, cmd: Any, act: Any) -> None:
    """Capture the commanded values of lock-in-place faults starting at t into ``act.held`` (FaultyActuators.at_event)."""
    fint, ffl, held = act.fint, act.ffl, act.held
    for j in range(fint.shape[0]):
        if fint[j, _FI_KIND] == FAULT_LOCK and abs(ffl[j, _FF_ONSET] - t) < 1e-9:
            i = fint[j, _FI_AGENT]
            for d in range(DOF):
                if fint[j, _FI_ACT + d] != 0:
                    held[i, d] = cmd[i, d]


def _k_plant(X: Any, tau: Any, xcd: Any, out: Any, ipar: Any, fpar: Any, mp: Any) -> None:
    """Plant derivative for the delivered thrust ``tau`` plus the controller states' ``xcd`` into ``out``
    (FleetPlant.derivatives: fossen3.to_earth, fossen3.body_acceleration, the uncertainty); ``mp``: the
    plant's :class:`Model`."""
    n = X.shape[0]
    nx = X.shape[1]
    earth = 1.0 if ipar[_I_FRAME] == FRAME_EARTH_ACCELERATION else 0.0
    uscale = fpar[_F_UNC_SCALE]
    for i in range(n):
        psi = X[i, COL_PSI]
        c = np.cos(psi)
        s = np.sin(psi)
        n0, n1, n2 = X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2]
        p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
        out[i, COL_ETA], out[i, COL_ETA + 1], out[i, COL_ETA + 2] = fossen3.to_earth(c, s, n0, n1, n2)
        a0, a1, a2 = fossen3.body_acceleration(p, n0, n1, n2, tau[i, 0], tau[i, 1], tau[i, 2])
        f0, f1, f2 = uncertainty.thesis_value(uscale, psi, np.sin(psi), np.cos(psi * psi))
        out[i, COL_NU], out[i, COL_NU + 1], out[i, COL_NU + 2] = uncertainty.with_uncertainty(
            p, earth, c, s, a0, a1, a2, f0, f1, f2
        )
        for d in range(COL_XC, nx):
            out[i, d] = xcd[i, d - COL_XC]


def _k_run(X0: Any, stepper: Any, lead: Any, law: Any, mc: Any, mp: Any, fdi: Any, act: Any, rec: Any, net: Any, onb: Any) -> Any:
    """The whole fixed-step time loop. Returns (records written, diverged step index or -1).

    Written once for every controller: the controllers are evaluated through :func:`_k_control`, which
    the generated kernel of a compiled block replaces (:func:`time_loop_source`).

    ``X0`` (N, nx) the initial state; ``stepper``: :class:`Stepper`; ``lead``: :class:`LeaderSamples`;
    ``law``: :class:`Laws`; ``mc``, ``mp``: the controller's and the plant's :class:`Model`;
    ``fdi``: :class:`Reports`; ``act``: :class:`Actuators` (``act.held``, the lock-in-place values, is
    updated in place at the event steps); ``rec``: :class:`Records`, filled.  ``net``: None (no
    network; numba compiles the loop without it) or the arrays of :mod:`shoal.sim.engines.scalar_network`
    (updated in place).  ``onb``: None (no current, sensors or filter; compiled without them) or the
    arrays of :mod:`shoal.sim.engines.scalar_onboard` (the controller then computes from ``Xc``, its view).
    """
    times, h, a_tab, b_tab, c_sw, left, is_event, record_every, threshold, k_first, k_last, cmd, has_cmd = stepper
    P, V, A, LP, LV, LA = lead
    ipar, fpar = law.ipar, law.fpar
    n, nx = X0.shape
    ns = b_tab.shape[0]
    has_act = ipar[_I_ACT] != ACT_NONE
    # _k_ftc is called only with the compensation on (a call costs the reference counts of its arguments)
    has_ftc = ipar[_I_FTC] != FTC_NONE
    X = X0  # advanced in place: the caller's array (a copy of its own)
    Xi = np.empty_like(X)
    K = np.empty((ns, n, nx))
    tau = np.empty((n, DOF))
    ta = np.empty((n, DOF))
    xcd = np.zeros((n, max(nx - COL_XC, 1)))
    out = Outputs(tau, xcd, np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)))
    scr = Scratch(np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)))
    row = 0

    for k in range(k_first, k_last):
        if k >= 0:
            if has_act and is_event[k] != 0:
                # the stage switches at t_k: capture lock-in-place values of the command at t_k
                Xc = X
                if onb is not None:
                    Xc = scalar_onboard._o_view(X, onb)
                _k_control(Xc, X, times[k], times[k], True, P[k, 0], V[k, 0], A[k, 0], law, mc, out, scr, net)
                if has_ftc and _k_reported(times[k], fdi.det_at):
                    _k_ftc(Xc, times[k], ipar, fpar, law.lam1, fdi, out.z1d, out.z1d_dot, tau, scr.s2)
                if has_cmd != 0:
                    _k_override(tau, cmd)
                _k_capture(times[k], tau, act)
            for st in range(ns):
                for i in range(n):
                    for m in range(nx):
                        acc = X[i, m]
                        for j in range(st):
                            aij = a_tab[st, j]
                            if aij != 0.0:
                                acc = acc + (h * aij) * K[j, i, m]
                        Xi[i, m] = acc
                ts = times[k] + c_sw[st] * h
                Xc = Xi
                if onb is not None:
                    Xc = scalar_onboard._o_view(Xi, onb)
                _k_control(Xc, Xi, ts, ts, st == 0, P[k, st], V[k, st], A[k, st], law, mc, out, scr, net)
                if has_ftc and _k_reported(ts, fdi.det_at):
                    _k_ftc(Xc, ts, ipar, fpar, law.lam1, fdi, out.z1d, out.z1d_dot, tau, scr.s2)
                if has_cmd != 0:  # a command from outside
                    _k_override(tau, cmd)
                if onb is not None:  # the on-board part: the known current's feed-forward, the filter's input
                    scalar_onboard._o_command(ts, Xc, tau, st, has_cmd == 0, mp, onb)
                thrust = tau
                if has_act:
                    _k_actuate(Xi, ts, ipar, act, tau, ta)
                    thrust = ta
                in_current = False
                if onb is not None:
                    in_current = scalar_onboard._o_has_current(onb)
                    if in_current:  # the plant in the current
                        scalar_onboard._o_plant(Xi, ts, thrust, xcd, K[st], ipar, fpar, mp, onb)
                if not in_current:
                    _k_plant(Xi, thrust, xcd, K[st], ipar, fpar, mp)
            ok = True
            for i in range(n):
                for m in range(nx):
                    acc = X[i, m] + (h * b_tab[0]) * K[0, i, m]
                    for st in range(1, ns):
                        acc = acc + (h * b_tab[st]) * K[st, i, m]
                    X[i, m] = acc
                    if not (abs(acc) < threshold):
                        ok = False
            if not ok:
                return row, k
            if onb is not None:
                scalar_onboard._o_after_step(k + 1, X, b_tab, mp, fdi, onb)
            if (k + 1) % record_every != 0:
                continue
            t_sw = times[k] + h * left
        else:
            t_sw = times[0]  # the initial record
        Xc = X
        if onb is not None:
            Xc = scalar_onboard._o_view(X, onb)
        o = Outputs(rec.tau[row], xcd, rec.z1d[row], rec.z1d_dot[row], rec.u[row])
        # the network (a step time) commits here if no stage has yet
        _k_control(Xc, X, t_sw, times[k + 1], True, LP[k + 1], LV[k + 1], LA[k + 1], law, mc, o, scr, net)
        if has_ftc and _k_reported(t_sw, fdi.det_at):
            _k_ftc(Xc, t_sw, ipar, fpar, law.lam1, fdi, o.z1d, o.z1d_dot, o.tau, scr.s2)
        if has_cmd != 0:
            _k_override(o.tau, cmd)
        if onb is not None:
            scalar_onboard._o_command(t_sw, Xc, o.tau, -1, has_cmd == 0, mp, onb)
        _k_actuate(X, t_sw, ipar, act, o.tau, rec.tau_applied[row])
        rec.t[row] = times[k + 1]
        for i in range(n):
            for d in range(DOF):
                rec.eta[row, i, d] = X[i, COL_ETA + d]
                rec.nu[row, i, d] = X[i, COL_NU + d]
        for d in range(DOF):
            rec.leader[row, d] = LP[k + 1, d]
        row += 1
    return row, -1


def _k_batch(
    X0: Any, stepper: Any, ref_idx: Any, lead: Any, law: Any, mc: Any, mp: Any, fdi: Any, act: Any, rec: Any,
    outcome: Any, n_chunks: Any,
) -> None:  # fmt: skip
    """B independent problems of one structure: ``_k_run`` on slice b of every stacked record, in parallel.

    No network (a network's state is per run: ``shoal.sim.batch`` runs those one by one).

    Every per-problem array of the records has a leading batch axis (``stepper.is_event`` too;
    the rest of ``stepper`` is shared); the reference samples ``lead`` have a leading axis over
    the distinct references, chosen by ``ref_idx``.  ``outcome[b]`` receives (records written,
    diverged step or -1) of problem b.  Compiled with ``parallel=True``: ``prange`` hands
    ``n_chunks`` contiguous chunks of problems to numba's threads, each running the sequential
    kernel problem after problem.  The records are taken apart before the parallel loop (numba's
    parallel loop passes arrays and numbers to its threads, not tuples of arrays) and each
    problem's are put together inside it.
    """
    times, h, a_tab, b_tab, c_sw, left, is_event, record_every, threshold, k_first, k_last, cmd, has_cmd = stepper
    P, V, A, LP, LV, LA = lead
    ipar, fpar, lam1, lam2, sigma, beta, alpha, graphs = law
    lap, pin, rp, ci, cv = graphs
    Mc, Mci, Dc, qc = mc
    Mp, Mpi, Dp, qp = mp
    det_at, vsig = fdi
    lim_lo, lim_hi, held, fint, ffl = act
    r_eta, r_nu, r_tau, r_tau_app, r_z1d, r_z1dd, r_u, r_t, r_leader = rec
    B = X0.shape[0]
    n_chunks = min(B, max(1, n_chunks))
    for ch in prange(n_chunks):
        # Private copies of every array the sequential kernel touches: slices of a stacked
        # array share its reference count, and the atomic NRT_incref/decref on a shared
        # count from every thread would serialise the threads.
        tm, at, bt, cs = times.copy(), a_tab.copy(), b_tab.copy(), c_sw.copy()
        last = -1
        lead_r = LeaderSamples(P[0].copy(), V[0].copy(), A[0].copy(), LP[0].copy(), LV[0].copy(), LA[0].copy())
        one = Records(np.empty_like(r_eta[0]), np.empty_like(r_nu[0]), np.empty_like(r_tau[0]),
                      np.empty_like(r_tau_app[0]), np.empty_like(r_z1d[0]), np.empty_like(r_z1dd[0]),
                      np.empty_like(r_u[0]), np.empty_like(r_t[0]), np.empty_like(r_leader[0]))  # fmt: skip
        for b in range(ch * B // n_chunks, (ch + 1) * B // n_chunks):
            r = ref_idx[b]
            if r != last:
                lead_r = LeaderSamples(P[r].copy(), V[r].copy(), A[r].copy(), LP[r].copy(), LV[r].copy(), LA[r].copy())
                last = r
            step_b = Stepper(tm, h, at, bt, cs, left, is_event[b].copy(), record_every, threshold, k_first, k_last,
                             cmd.copy(), has_cmd)  # fmt: skip
            graphs_b = Graphs(lap[b].copy(), pin[b].copy(), rp[b].copy(), ci[b].copy(), cv[b].copy())
            law_b = Laws(ipar[b].copy(), fpar[b].copy(), lam1[b].copy(), lam2[b].copy(), sigma[b].copy(),
                         beta[b].copy(), alpha[b].copy(), graphs_b)  # fmt: skip
            mc_b = Model(Mc[b].copy(), Mci[b].copy(), Dc[b].copy(), qc[b].copy())
            mp_b = Model(Mp[b].copy(), Mpi[b].copy(), Dp[b].copy(), qp[b].copy())
            fdi_b = Reports(det_at[b].copy(), vsig[b].copy())
            act_b = Actuators(lim_lo[b].copy(), lim_hi[b].copy(), held[b].copy(), fint[b].copy(), ffl[b].copy())
            k_rec, k_div = _k_run(X0[b].copy(), step_b, lead_r, law_b, mc_b, mp_b, fdi_b, act_b, one, None, None)
            r_eta[b] = one.eta
            r_nu[b] = one.nu
            r_tau[b] = one.tau
            r_tau_app[b] = one.tau_applied
            r_z1d[b] = one.z1d
            r_z1dd[b] = one.z1d_dot
            r_u[b] = one.u
            r_t[b] = one.t
            r_leader[b] = one.leader
            held[b] = act_b.held
            outcome[b, 0] = k_rec
            outcome[b, 1] = k_div


prange = range  # replaced by numba.prange when the batch kernel is built

_JITTED = (
    "_k_disagree",
    "_k_take",
    "_k_received",
    "_k_control",
    "_k_sumsq_block",
    "_k_sumsq",
    "_k_reported",
    "_k_ftc",
    "_k_actuate",
    "_k_override",
    "_k_capture",
    "_k_plant",
    "_k_run",
)


#: inlined at numba-IR level into their callers: no call boundary, so no reference-count
#: traffic (atomic NRT_incref/decref) on their array arguments in the inner loops
_INLINED: frozenset[str] = frozenset(
    {"_k_plant", "_k_actuate", "_k_override", "_k_capture", "_k_take", "_k_received", "_k_reported"}
)


def _compile_kernel() -> Callable[..., Any]:
    """Compile (or load from numba's on-disk cache) the kernel; imports numba lazily (run once, by :data:`_KERNEL`)."""
    import numba

    register_models()
    drop_if_models_changed(_k_run)
    # nogil: the entry point _k_run releases the GIL (simulate_batch runs the problems it cannot stack on threads
    # at once); for the functions called only from compiled code the flag changes nothing
    jit = numba.njit(cache=True, error_model="numpy", fastmath=False, nogil=True)
    inline = numba.njit(cache=True, error_model="numpy", fastmath=False, inline="always")
    gn = vars(scalar_network)
    for name in scalar_network.JITTED:
        if not isinstance(gn[name], numba.core.dispatcher.Dispatcher):
            gn[name] = jit(gn[name])
    go = vars(scalar_onboard)
    for name in scalar_onboard.JITTED:
        if not isinstance(go[name], numba.core.dispatcher.Dispatcher):
            go[name] = (inline if name in scalar_onboard.INLINED else jit)(go[name])
    g = globals()
    for name in _JITTED:
        g[name] = (inline if name in _INLINED else jit)(g[name])
    return g["_k_run"]


def _compile_batch_kernel() -> Callable[..., Any]:
    """The parallel batch kernel ``_k_batch`` (run once, by :data:`_BATCH_KERNEL`)."""
    _build_kernel()
    import numba

    g = globals()
    g["prange"] = numba.prange
    return numba.njit(cache=True, error_model="numpy", fastmath=False, parallel=True)(g["_k_batch"])


#: The scalar kernel and the parallel batch kernel, each built once on first use (thread-safe).
_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_compile_kernel)
_BATCH_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_compile_batch_kernel)


def _build_kernel() -> Callable[..., Any]:
    """The scalar kernel ``_k_run``, compiled or loaded from numba's disk cache on first use (from any thread)."""
    return _KERNEL.get()


def _build_batch_kernel() -> Callable[..., Any]:
    """The parallel batch kernel ``_k_batch``, compiled or loaded from cache on first use (from any thread)."""
    return _BATCH_KERNEL.get()


def _global_names(code: CodeType) -> set[str]:
    """The names a code object (and the code objects nested in it) looks up."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, CodeType):
            names |= _global_names(const)
    return names


def time_loop_source() -> tuple[str, tuple[str, ...]]:
    """The source of :func:`_k_run` and the names of this module it uses, but :func:`_k_control`.

    The generated kernel of a compiled block (:mod:`shoal.sim.engines.codegen`) is this source
    unchanged, with those names imported from here and its own ``_k_control``: the time loop is
    written once, here.
    """
    fn = getattr(_k_run, "py_func", _k_run)  # the plain function, also once numba has replaced the name
    names = (_global_names(fn.__code__) & set(globals())) - {"_k_control", "_k_run"}
    return inspect.getsource(fn), tuple(sorted(names))


# ---------------------------------------------------------------- driver
Storage = str  # "auto", "dense" or "csr"


def _graph_arrays(graphs: list[CommGraph | None], n: int, storage: Storage = "auto") -> Graphs:
    """(lap, pin, rp, ci, cv): the graph slots in dense or CSR storage for ``_k_disagree``.

    ``"auto"`` uses CSR when the average number of neighbours over the
    graphs in use is below N / 4, else dense.  Dense: ``lap`` (slots, N, N) and
    ``rp``, ``ci``, ``cv`` empty (slots, 0); CSR: ``lap`` empty (slots, 0, 0), the
    nonzero Laplacian entries (diagonal included) row by row.
    """
    if storage not in ("auto", "dense", "csr"):
        raise SimulationError(f"graph storage must be 'auto', 'dense' or 'csr', got {storage!r}")
    pin = np.zeros((_N_GRAPH_SLOTS, n))
    used = [(k, g) for k, g in enumerate(graphs) if g is not None]
    for k, g in used:
        pin[k] = g.pinning
    if storage == "auto":
        if used:
            off = sum(int(np.count_nonzero(g.laplacian)) - int(np.count_nonzero(np.diag(g.laplacian))) for _, g in used)
            storage = "csr" if off / (n * len(used)) < n / 4 else "dense"
        else:
            storage = "dense"
    if storage == "dense":
        lap = np.zeros((_N_GRAPH_SLOTS, n, n))
        for k, g in used:
            lap[k] = g.laplacian
        empty_i = np.zeros((_N_GRAPH_SLOTS, 0), dtype=np.int64)
        return Graphs(lap, pin, empty_i, empty_i.copy(), np.zeros((_N_GRAPH_SLOTS, 0)))
    rows_cols = [np.nonzero(np.asarray(g.laplacian)) if g is not None else None for g in graphs]
    nnz = max([1] + [rc[0].size for rc in rows_cols if rc is not None])
    rp = np.zeros((_N_GRAPH_SLOTS, n + 1), dtype=np.int64)
    ci = np.zeros((_N_GRAPH_SLOTS, nnz), dtype=np.int64)
    cv = np.zeros((_N_GRAPH_SLOTS, nnz))
    for k, gk in enumerate(graphs):
        rc = rows_cols[k]
        if gk is None or rc is None:
            continue
        rows, cols = rc  # row-major order: rows ascending, columns ascending within a row
        rp[k, 1:] = np.cumsum(np.bincount(rows, minlength=n))
        ci[k, : cols.size] = cols
        cv[k, : cols.size] = np.asarray(gk.laplacian)[rows, cols]
    return Graphs(np.zeros((_N_GRAPH_SLOTS, 0, 0)), pin, rp, ci, cv)


def _steps(problem: FleetProblem, integrator: ExplicitRK, record_every: int) -> tuple[float, int]:
    """(dt, number of steps), validated as the numpy path does."""
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    h = integrator.dt
    if not (h > 0 and np.isfinite(h)):
        raise SimulationError(f"integration step dt must be positive, got {h}")
    n_steps = int(np.rint((problem.t_final - problem.t0) / h))  # == int(round(.)) of the numpy path
    if n_steps < 1:
        raise SimulationError(f"t_final - t0 = {problem.t_final - problem.t0} s is shorter than one step dt={h}")
    return float(h), n_steps


def _tableau(integrator: ExplicitRK) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """(a, b, c, c_sw, left) of the Butcher tableau; switching signals from the left at stage ends."""
    c = np.asarray(integrator.c, dtype=np.float64)
    s = c.size
    a_tab = np.zeros((s, s))
    for i, row in enumerate(integrator.a):
        a_tab[i, : len(row)] = row
    b_tab = np.asarray(integrator.b, dtype=np.float64)
    left = 1.0 - 1e-9
    c_sw = np.ascontiguousarray(np.where(c > 0, c * left, 0.0), dtype=np.float64)
    return a_tab, b_tab, c, c_sw, left


def _reference_nodes(ref: Any, times: FloatArray, c: FloatArray, h: float) -> tuple[Any, ...]:
    """Leader samples at the distinct RK nodes: (P, V, A) (n_steps, n_distinct, DOF), the node of each
    stage (s,), and (LP, LV, LA) at the recording instants (n_steps + 1, DOF)."""
    n_steps = times.size - 1
    cu, inv = np.unique(c, return_inverse=True)  # rk4's two c = 1/2 nodes are the same instant: sample once
    nodes = ref.sample((times[:-1, None] + cu[None, :] * h).ravel())
    P, V, A = (x.reshape(n_steps, cu.size, DOF) for x in (nodes.p, nodes.v, nodes.a))
    start = ref.sample([times[0]])
    end = ref.sample([times[-1]])
    first = int(inv[0])  # the first stage's node (c = 0)
    # leader at the recording instants: start, first-stage nodes, end
    LP = np.empty((n_steps + 1, DOF))
    LV = np.empty((n_steps + 1, DOF))
    LA = np.empty((n_steps + 1, DOF))
    for dst, s0, a, b in ((LP, start.p, P, end.p), (LV, start.v, V, end.v), (LA, start.a, A, end.a)):
        dst[0] = s0[0]
        dst[1:n_steps] = a[1:, first]
        dst[n_steps] = b[0]
    return P, V, A, np.ascontiguousarray(inv, dtype=np.int64), LP, LV, LA


def _per_distinct_reference(
    problems: Sequence[Any], sample: Callable[[Any], tuple[Any, ...]]
) -> tuple[list[tuple[Any, ...]], IntArray]:
    """``sample(reference)`` once per distinct reference object of ``problems``; each problem's slot."""
    slot_of: dict[int, int] = {}
    samples: list[tuple[Any, ...]] = []
    slots = np.empty(len(problems), dtype=np.int64)
    for b, p in enumerate(problems):
        slot = slot_of.get(id(p.reference))
        if slot is None:
            slot = slot_of[id(p.reference)] = len(samples)
            samples.append(sample(p.reference))
        slots[b] = slot
    return samples, slots


def _reference_samples(ref: Any, times: FloatArray, c: FloatArray, h: float) -> tuple[FloatArray, ...]:
    """(P, V, A) at every RK node (n_steps, s, DOF) and (LP, LV, LA) at the recording instants (n_steps + 1, DOF)."""
    P, V, A, inv, LP, LV, LA = _reference_nodes(ref, times, c, h)
    return (*(np.ascontiguousarray(x[:, inv]) for x in (P, V, A)), LP, LV, LA)


def _events(problem: FleetProblem, h: float, n_steps: int) -> tuple[IntArray, list[str]]:
    """Switching events on the step grid, exactly as _simulate_fixed places them."""
    is_event = np.zeros(n_steps, dtype=np.int64)
    snapped = []
    for te in problem.event_times():
        k_e = round((te - problem.t0) / h)
        if abs(problem.t0 + k_e * h - te) > 1e-9 * max(1.0, abs(te)):
            snapped.append(f"{te:g}->{problem.t0 + k_e * h:g}")
        if 0 <= k_e < n_steps:
            is_event[k_e] = 1
    return is_event, snapped


def _initial_state(problem: FleetProblem, n_xc: int, lp0: FloatArray, lv0: FloatArray) -> FloatArray | None:
    """X0 = [eta0, nu0, xc0] (N, 6 + n_xc), or None if the controller state has an unexpected shape."""
    n = problem.plant.fleet.n_agents
    xc0 = np.asarray(problem.controller.initial_state(problem.eta0, problem.nu0, lp0, lv0), dtype=float)
    if xc0.shape != (n, n_xc):
        return None
    return np.ascontiguousarray(np.concatenate([problem.eta0, problem.nu0, xc0], axis=1), dtype=np.float64)


def _n_records(n_steps: int, record_every: int) -> int:
    """Preallocated record slots: the initial sample, every record_every-th step, one spare."""
    return n_steps // record_every + 1 + 1


def _records(n_steps: int, record_every: int, n: int, batch: tuple[int, ...] = ()) -> Records:
    """Empty :class:`Records` of a run of ``n`` agents (with leading axes ``batch``: stacked problems)."""
    rows = (*batch, _n_records(n_steps, record_every))
    return Records._make([*(np.empty((*rows, n, DOF)) for _ in range(7)), np.empty(rows), np.empty((*rows, DOF))])


def _laws(prm: _Params, graphs: Graphs) -> Laws:
    """The :class:`Laws` of the translated parameters with the graph tables ``graphs``."""
    return Laws(prm.ipar, prm.fpar, prm.lam1, prm.lam2, prm.sigma, prm.beta, prm.alpha, graphs)


def _reports(prm: _Params) -> Reports:
    """The FDI's :class:`Reports` of the translated parameters (the arrays themselves: the on-board FDI writes them)."""
    return Reports(prm.det_at, prm.vsig)


def _actuators(prm: _Params) -> Actuators:
    """The :class:`Actuators` of the translated parameters, with a copy of the held values (the run captures into it)."""
    return Actuators(prm.lim_lo, prm.lim_hi, prm.held.copy(), prm.fint, prm.ffl)


def _make_result(
    problem: FleetProblem,
    integrator: ExplicitRK,
    record_every: int,
    divergence_threshold: float,
    times: FloatArray,
    snapped: list[str],
    k_rec: int,
    k_div: int,
    rec: tuple[FloatArray, ...],
) -> Result:
    """The Result of one kernel run; ``rec`` = (eta, nu, tau, tau_applied, z1d, z1dd, u, t, leader) records."""
    r_eta, r_nu, r_tau, r_tau_app, r_z1d, r_z1dd, r_u, r_t, r_leader = rec
    status, t_div, message = "ok", None, ""
    if k_div >= 0:
        status = "diverged"
        t_div = float(times[k_div + 1])
        message = divergence_message(divergence_threshold, t_div)
    meta: dict[str, object] = {"integrator": integrator.name, "dt": integrator.dt, "record_every": record_every}
    if snapped:
        meta["events_snapped"] = ", ".join(snapped)
    return Result(
        scheme=str(problem.controller.scheme),
        t=r_t[:k_rec].copy(),
        eta=r_eta[:k_rec].copy(),
        nu=r_nu[:k_rec].copy(),
        tau=r_tau[:k_rec].copy(),
        tau_applied=r_tau_app[:k_rec].copy(),
        z1d=r_z1d[:k_rec].copy(),
        z1d_dot=r_z1dd[:k_rec].copy(),
        u=r_u[:k_rec].copy(),
        leader=r_leader[:k_rec].copy(),
        sigma=np.asarray(problem.sigma, dtype=float),
        status=status,  # type: ignore[arg-type]
        t_diverged=t_div,
        message=message,
        metadata={**problem.metadata, **meta},
    )


def simulate_fast(
    problem: FleetProblem,
    integrator: ExplicitRK,
    record_every: int,
    divergence_threshold: float,
    *,
    storage: Storage = "auto",
) -> Result | None:
    """Run ``problem`` with the compiled kernel; ``None`` if it is not supported.

    The result equals that of the numpy fixed-step path to
    round-off: same recorded samples, status, ``t_diverged``, message and
    metadata.  The first call in a fresh environment compiles the kernel
    (seconds); later calls load it from numba's on-disk cache.
    ``storage`` picks the graph storage of the kernel (``"auto"``: CSR when
    the graphs are sparse, see :func:`_graph_arrays`); results agree either way.
    """
    if unsupported_reason(problem, integrator) is not None:
        return None
    try:
        kernel = _build_kernel()
    except ImportError:  # numba present but not importable (e.g. too new a numpy for it)
        return None
    run = prepare_fast(problem, integrator, record_every, divergence_threshold, storage=storage)
    if run is None:
        return None
    # the kernel advances the state it is given in place: a copy (the on-board tables hold views of X0)
    k_rec, k_div = kernel(*run.arguments(run.prepared.X0.copy(), run.prepared.stepper, run.prepared.rec))
    return _finish_run(problem, integrator, run.prepared, int(k_rec), int(k_div), run.tables)


class CompiledRun(NamedTuple):
    """Everything the scalar time loop of one problem reads and writes, prepared once (plain, picklable data).

    The kernel updates the state arrays in place: ``act.held`` (lock-in-place values),
    ``fdi`` (the on-board FDI's reports), the network's and the on-board tables; a run
    advanced a window of steps at a time (:attr:`Stepper.k_first`, :attr:`Stepper.k_last`)
    carries them from one call to the next.

    Attributes
    ----------
    prepared
        The step grid, leader samples, initial state, records and on-board tables.
    law, mc, mp, fdi, act
        The kernel's :class:`Laws`, the controller's :class:`Model` (a block: its
        ``codegen.BlockTables``), the plant's :class:`Model`, :class:`Reports`, :class:`Actuators`.
    tables
        The network's tables (None without a network).
    """

    prepared: PreparedRun
    law: Laws
    mc: Any
    mp: Model
    fdi: Reports
    act: Actuators
    tables: scalar_network.NetworkTables | None

    @property
    def net(self) -> tuple[Any, ...] | None:
        """The network argument of the kernel (None: compiled without network code)."""
        return None if self.tables is None or self.tables.n_channels == 0 else self.tables.arrays

    def arguments(self, X: FloatArray, stepper: Stepper, rec: Records) -> tuple[Any, ...]:
        """The kernel's arguments for the state ``X``, the ``stepper`` (its window) and the records ``rec``."""
        return (X, stepper, self.prepared.lead, self.law, self.mc, self.mp, self.fdi, self.act, rec, self.net,
                self.prepared.onb)  # fmt: skip


def prepare_fast(
    problem: FleetProblem,
    integrator: ExplicitRK,
    record_every: int,
    divergence_threshold: float,
    *,
    storage: Storage = "auto",
) -> CompiledRun | None:
    """The :class:`CompiledRun` of a built-in scheme (None if the kernel does not support it)."""
    if unsupported_reason(problem, integrator) is not None:
        return None
    tr = _translate(problem)
    if tr is None:
        return None
    prm, cf, pf = tr
    run = _prepare_run(problem, integrator, record_every, divergence_threshold, prm.n_xc, prm)
    if run is None:
        return None
    tables = _network(problem, _network_graphs(prm), run.stepper.h)
    law = _laws(prm, _graph_arrays(prm.graphs, problem.plant.fleet.n_agents, storage))
    return CompiledRun(run, law, cf, pf, _reports(prm), _actuators(prm), tables)


class PreparedRun(NamedTuple):
    """What every single-problem run of the scalar time loop prepares alike (built-in schemes and blocks).

    Attributes
    ----------
    stepper, lead, X0, rec, onb
        The time loop's :class:`Stepper` (step grid, step, tableau, events), its
        :class:`LeaderSamples`, the initial state ``[eta0, nu0, xc0]``, the empty
        :class:`Records` and the on-board tables (None without).
    snapped
        The switching events moved onto the step grid (for the metadata).
    """

    stepper: Stepper
    lead: LeaderSamples
    X0: FloatArray
    rec: Records
    onb: tuple[Any, ...] | None
    snapped: list[str]


def _prepare_run(
    problem: FleetProblem, integrator: ExplicitRK, record_every: int, divergence_threshold: float, n_xc: int, prm: _Params
) -> PreparedRun | None:
    """The :class:`PreparedRun` of ``problem`` with ``n_xc`` controller states per agent (None if the
    controller's initial state has another shape); the reference sampled exactly as ``_simulate_fixed`` does."""
    h, n_steps = _steps(problem, integrator, record_every)
    a_tab, b_tab, c, c_sw, left = _tableau(integrator)
    times = np.asarray(problem.t0 + h * np.arange(n_steps + 1), dtype=np.float64)
    lead = LeaderSamples(*_reference_samples(problem.reference, times, c, h))
    is_event, snapped = _events(problem, h, n_steps)
    X0 = _initial_state(problem, n_xc, lead.LP[0], lead.LV[0])
    if X0 is None:
        return None
    rec = _records(n_steps, record_every, problem.plant.fleet.n_agents)
    onb = _onboard(problem, X0, h, n_steps, int(b_tab.size), prm)
    n = problem.plant.fleet.n_agents
    stepper = Stepper(times, h, a_tab, b_tab, c_sw, float(left), is_event, int(record_every), float(divergence_threshold),
                      -1, n_steps, np.zeros((n, DOF)), 0)  # fmt: skip
    return PreparedRun(stepper, lead, X0, rec, onb, snapped)


def _finish_run(
    problem: FleetProblem,
    integrator: ExplicitRK,
    run: PreparedRun,
    k_rec: int,
    k_div: int,
    tables: scalar_network.NetworkTables | None,
) -> Result:
    """The Result of the prepared ``run`` after the kernel stopped at record ``k_rec`` (diverged at step
    ``k_div``, or -1), with the metadata of its network ``tables`` and on-board blocks."""
    st = run.stepper
    res = _make_result(problem, integrator, st.record_every, st.threshold, st.times, run.snapped, k_rec, k_div, run.rec)
    _add_metadata(res, problem, tables, run.onb, st.h)
    return res


def _add_metadata(
    res: Result, problem: FleetProblem, tables: scalar_network.NetworkTables | None, onb: tuple[Any, ...] | None, h: float
) -> None:
    """What the network (``tables``) and the on-board blocks (``onb``) of the run add to its metadata."""
    if tables is not None:
        res.metadata.update(tables.statistics())
    if onb is not None:
        assert problem.onboard is not None
        res.metadata.update(scalar_onboard.onboard_metadata(problem.onboard))
        res.metadata.update(scalar_onboard.estimator_metadata(problem.onboard, onb, h))


def _onboard(
    problem: FleetProblem, X0: FloatArray, h: float, n_steps: int, n_stages: int, prm: _Params
) -> tuple[Any, ...] | None:
    """The on-board tables of ``problem`` (None without current and sensors; :mod:`shoal.sim.engines.scalar_onboard`).

    With the computed FDI on, the controller's FDI is the run's own (``OnboardRun.knowledge``:
    the estimator's decisions overwrite the report arrays), so the FDI model's reports are
    cleared; without it (``[fdi] source = "model"``) the FDI model informs the controller,
    whatever else is on board (as :func:`shoal.sim.simulate` does in the numpy engine).
    """
    if not problem.has_onboard:
        return None
    assert problem.onboard is not None
    if problem.onboard.estimator is not None:
        prm.det_at[:] = np.inf
        prm.vsig[:] = 1.0
    return scalar_onboard.onboard_tables(
        problem.onboard, problem.plant.fleet, problem.plant.uncertainty, X0, h, n_steps, n_stages, float(problem.t0)
    )


def _network_graphs(prm: _Params) -> list[CommGraph]:
    """The graph of every channel the translated controller exchanges, in the order of its
    ``graph.disagreement`` calls (the channel numbers of :func:`_k_take`)."""
    ctrl = int(prm.ipar[_I_CTRL])
    g = prm.graphs
    if ctrl == CTRL_CONSENSUS:
        return [g[0], g[0]] if prm.ipar[_I_SECOND] == SECOND_ANALYTIC else [g[0]]  # type: ignore[list-item]
    if ctrl == CTRL_STATE_CONSENSUS:
        return [g[0], g[0]]  # type: ignore[list-item]
    if ctrl == CTRL_MODEL_DEPENDENT:
        return [g[1], g[0], g[2]]  # type: ignore[list-item]  # vhat (graph_b), eta (graph_a), q_dot_error (graph_c)
    return []


def _network(problem: FleetProblem, graphs: list[CommGraph], h: float) -> scalar_network.NetworkTables | None:
    """The network tables of ``problem`` for the channels exchanged over ``graphs`` (None without a network)."""
    if not problem.has_network:
        return None
    assert problem.network is not None
    return scalar_network.network_tables(problem.network, graphs, h, float(problem.t0))
