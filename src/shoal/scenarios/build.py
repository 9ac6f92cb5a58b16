"""Turn a validated :class:`ScenarioSpec` into simulation objects.

This is the only module that maps configuration onto models, graphs,
controllers and problems; it names the offending key in every error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from shoal.blocks.diagram import AgentDiagram
from shoal.control.base import Controller
from shoal.control.consensus import ConsensusGains
from shoal.control.dsc import DSCGains
from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.control.model_dependent import ModelDependentTracking
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC, StateConsensusDSC
from shoal.errors import DiagramError, ExpressionError, GraphError, ModelError, ScenarioError, ShoalError, SimulationError
from shoal.faults.actuator import ActuatorFault, ActuatorLimits, FaultyActuators, parse_actuators
from shoal.faults.fdi import FDIModel, FDIReport
from shoal.formation.offsets import Formation, lattice_cols, regular_polygon, thesis_formation
from shoal.formation.offsets import lattice as lattice_formation
from shoal.formation.reference import Reference
from shoal.graphs import generate
from shoal.graphs.graph import CommGraph, complete, from_edges, leader_only
from shoal.graphs.thesis import thesis_graph
from shoal.math.expr import Expression
from shoal.metrics.definitions import MetricSpec
from shoal.network.params import NetworkParams
from shoal.scenarios import user_blocks
from shoal.scenarios.diagram import agent_diagram
from shoal.scenarios.network_section import network_params
from shoal.scenarios.onboard_section import estimator_spec, onboard_params
from shoal.scenarios.preflight import (
    check_event_times,
    check_lock_onsets,
    check_steady_window,
    check_steps,
    check_time_expressions,
    check_uncertainty,
)
from shoal.scenarios.schema import (
    INITIAL_RULES,
    ControllerSpec,
    FleetSpec,
    FTCSpec,
    GraphSpec,
    MDGains,
    ScenarioSpec,
    SchemeEntry,
)
from shoal.scenarios.validation import validation_to_error
from shoal.sim.integrators import Integrator, make_integrator
from shoal.sim.onboard import OnboardParams
from shoal.sim.plant import FleetPlant
from shoal.sim.problem import FleetProblem
from shoal.vehicles.catalog import get_vehicle, vehicle_from_mapping
from shoal.vehicles.model import FleetModel, VehicleModel
from shoal.vehicles.uncertainty import STATE_VARIABLES, ExpressionUncertainty, NoUncertainty, ThesisUncertainty, UncertaintyModel

FloatArray = NDArray[np.float64]

#: Table 3.1 initial conditions: eta(0) = [x, y, psi], nu(0) = [u, v, r].
TABLE_3_1_ETA = (
    (0.3, 1.0, math.pi / 3),
    (0.4, 1.2, math.pi / 6),
    (0.3, 0.1, math.pi / 3),
    (-1.0, -0.5, math.pi / 2),
    (-0.1, -0.2, 2 * math.pi / 3),
    (-0.2, 0.5, math.pi / 4),
)
TABLE_3_1_NU = (
    (0.1, 0.04, 0.4),
    (0.02, 0.12, 0.03),
    (0.05, 0.02, 0.15),
    (0.1, 0.3, 0.04),
    (0.3, 0.01, 0.4),
    (0.4, 0.04, 0.6),
)


@dataclass(frozen=True)
class BuiltRun:
    """Everything needed to simulate and evaluate one (case, scheme)."""

    case: str
    scheme: str
    label: str
    problem: FleetProblem
    integrator: Integrator
    record_every: int
    divergence_threshold: float
    metrics: MetricSpec
    engine: str = "auto"
    adjacency: FloatArray | sp.csr_matrix | None = None
    fdi: FDIModel | None = None
    diagram: AgentDiagram | None = None


def graph_for_metrics(graph: CommGraph) -> FloatArray | sp.csr_matrix:
    """The adjacency the metrics read (``BuiltRun.adjacency``): dense (N, N) for a small fleet, CSR for a large one
    (above :data:`shoal.graphs.record.DENSE_RECORD_MAX_AGENTS`, as the run record)."""
    from shoal.graphs.record import DENSE_RECORD_MAX_AGENTS

    return np.asarray(graph.adjacency) if graph.n_agents <= DENSE_RECORD_MAX_AGENTS else graph.sparse_adjacency


def _wrap(exc: Exception, source: str, key: str) -> ScenarioError:
    return ScenarioError(str(exc), source=source, key=key)


def _table(value: Any, source: str, key: str) -> FloatArray:
    """A list of equally long rows of numbers as a 2-D array; a ragged list is an error naming the row."""
    lengths = [len(row) for row in value]
    if lengths and any(n != lengths[0] for n in lengths):
        k = next(i for i, n in enumerate(lengths) if n != lengths[0])
        raise ScenarioError(
            f"row {k} has {lengths[k]} numbers but row 0 has {lengths[0]}; give rows of equal length",
            source=source,
            key=key,
        )
    return np.array(value, dtype=float).reshape(len(lengths), lengths[0] if lengths else 0)


def build_vehicles(spec: ScenarioSpec, source: str) -> list[VehicleModel]:
    """Vehicles of the fleet, from the catalog or the scenario's [vehicles.*]."""
    out = []
    counted = spec.fleet.count is not None
    made: dict[str, VehicleModel] = {}  # a counted fleet names one vehicle many times: build it once
    for k, name in enumerate(spec.fleet.vehicles):
        if name in made:
            out.append(made[name])
            continue
        try:
            if name in spec.vehicles:
                entry = spec.vehicles[name].model_dump(exclude_none=True)
                for m in ("mass_matrix", "damping"):
                    if m in entry and _table(entry[m], source, f"vehicles.{name}.{m}").shape != (3, 3):
                        raise ScenarioError("needs 3 rows of 3 numbers (a 3x3 matrix)", source=source, key=f"vehicles.{name}.{m}")
                out.append(vehicle_from_mapping(name, entry))
            else:
                out.append(get_vehicle(name))
        except ModelError as exc:
            raise _wrap(exc, source, "fleet.vehicle" if counted else f"fleet.vehicles[{k}]") from None
        made[name] = out[-1]
    return out


def initial_rule(fleet: FleetSpec, n: int) -> FloatArray:
    """Initial poses (N, 3) of ``fleet.initial_eta = "lattice"`` or ``"random-disc"``.

    ``lattice``: agent ``r * cols + c + 1`` at x = r * spacing, y = c * spacing, heading 0, with
    ``cols`` the nearest to a square (``ceil(sqrt(N))``).  ``random-disc``: uniform in the disc of
    ``initial_radius`` (default ``spacing * sqrt(N / pi)``) around the origin, headings uniform in
    [-pi, pi), drawn with ``initial_seed``.
    """
    h = fleet.initial_spacing
    if fleet.initial_eta == "lattice":
        r, c = np.divmod(np.arange(n), lattice_cols(n))
        return np.stack([h * r, h * c, np.zeros(n)], axis=1).astype(float)
    radius = fleet.initial_radius if fleet.initial_radius is not None else h * math.sqrt(n / math.pi)
    rng = np.random.default_rng(fleet.initial_seed)
    rho, theta = radius * np.sqrt(rng.random(n)), 2 * math.pi * rng.random(n)
    return np.stack([rho * np.cos(theta), rho * np.sin(theta), rng.uniform(-math.pi, math.pi, n)], axis=1)


def _initial(value: Any, n: int, table: tuple[tuple[float, ...], ...], key: str, source: str) -> FloatArray:
    if value == "zero":
        return np.zeros((n, 3))
    if value == "thesis-table-3.1":
        if n > len(table):
            raise ScenarioError(
                f"Table 3.1 gives initial values for 6 agents, the fleet has {n}; list the values explicitly",
                source=source,
                key=key,
            )
        return np.array(table[:n], dtype=float)
    arr = _table(value, source, key)
    if arr.shape != (n, 3):
        raise ScenarioError(f"needs {n} rows of 3 numbers (one per agent), got shape {arr.shape}", source=source, key=key)
    if not np.all(np.isfinite(arr)):
        row = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise ScenarioError(f"row {row} (agent {row + 1}) is not finite; give finite initial values", source=source, key=key)
    return arr


def build_initial(spec: ScenarioSpec, n: int, source: str) -> tuple[FloatArray, FloatArray]:
    """Initial earth pose and body velocity (N, 3)."""
    if isinstance(spec.fleet.initial_eta, str) and spec.fleet.initial_eta in INITIAL_RULES:
        eta = initial_rule(spec.fleet, n)
    else:
        eta = _initial(spec.fleet.initial_eta, n, TABLE_3_1_ETA, "fleet.initial_eta", source)
    nu = _initial(spec.fleet.initial_nu, n, TABLE_3_1_NU, "fleet.initial_nu", source)
    eta = eta.copy()
    eta[:, :2] *= spec.fleet.initial_scale_eta
    return eta, nu * spec.fleet.initial_scale_nu


def generated_graph(g: GraphSpec, n: int, formation: Formation | None = None) -> CommGraph:
    """The sparse graph of ``graph.generator`` for n agents (proximity: between the formation offsets)."""
    pinned: list[int] | Literal["all"] = "all" if g.pinned == "all" else list(g.pinned or [1])
    w, pw = g.weight, g.pinning_weight
    if g.generator == "circulant":
        return generate.circulant(n, g.k, pinned, weight=w, pinning_weight=pw)
    if g.generator == "lattice":
        cols = lattice_cols(n, g.lattice_cols)
        if n % cols:
            raise GraphError(f"a lattice graph of {n} agents needs graph.lattice_cols dividing {n}, got {cols}")
        return generate.lattice(n // cols, cols, pinned, weight=w, pinning_weight=pw)
    if g.generator == "random_regular":
        return generate.random_regular(n, g.degree, g.seed, pinned, weight=w, pinning_weight=pw)
    if formation is None:
        raise GraphError("generator = 'proximity' needs the formation offsets")
    assert g.radius is not None
    return generate.proximity(np.asarray(formation.offsets), g.radius, pinned, weight=w, pinning_weight=pw)


def build_graph(g: GraphSpec, n: int, source: str, key: str = "graph", formation: Formation | None = None) -> CommGraph:
    """The communication graph; checks its size against the fleet (``formation``: for proximity graphs)."""
    try:
        if g.thesis is not None:
            graph = thesis_graph(g.thesis)
            if g.pinned is not None:
                m = graph.n_agents
                chosen = list(range(1, m + 1)) if g.pinned == "all" else list(g.pinned)
                bad = [p for p in chosen if not 1 <= p <= m]
                if bad:
                    raise GraphError(f"pinned agent {bad[0]} does not exist (graph {g.thesis} has agents 1..{m})")
                a0 = np.zeros(m)
                a0[[p - 1 for p in chosen]] = 1.0
                graph = CommGraph(graph.adjacency, a0, f"{graph.name}+pinned-{'all' if g.pinned == 'all' else chosen}")
            if g.weight != 1.0 or g.pinning_weight != 1.0:
                graph = graph.scaled(g.weight, g.pinning_weight)
        elif g.generator is not None:
            graph = generated_graph(g, n, formation)
        else:
            assert g.edges is not None and g.pinned is not None
            edges = [tuple(e) for e in g.edges]
            graph = from_edges(
                n,
                edges,  # type: ignore[arg-type]
                range(1, n + 1) if g.pinned == "all" else g.pinned,
                undirected=g.undirected,
                weight=g.weight,
                pinning_weight=g.pinning_weight,
            )
    except GraphError as exc:
        raise _wrap(exc, source, key) from None
    if graph.n_agents != n:
        raise ScenarioError(
            f"graph {graph.name!r} has {graph.n_agents} agents but the fleet has {n}; match fleet.vehicles to the graph",
            source=source,
            key=key,
        )
    return graph


def build_formation(spec: ScenarioSpec, n: int, source: str) -> Formation:
    """Formation offsets for n agents."""
    f = spec.formation
    try:
        if f.shape == "thesis":
            form = thesis_formation(n)
        elif f.shape == "polygon":
            form = regular_polygon(n, f.radius)
        elif f.shape == "lattice":
            form = lattice_formation(n, f.spacing, f.cols)
        else:
            form = Formation(_table(f.offsets, source, "formation.offsets"))
    except ScenarioError as exc:
        raise ScenarioError(exc.reason, source=source, key="formation.offsets") from None
    if form.n_agents != n:
        raise ScenarioError(
            f"formation has {form.n_agents} offsets but the fleet has {n} agents", source=source, key="formation.offsets"
        )
    return form


def build_reference(spec: ScenarioSpec, source: str) -> Reference:
    """The virtual leader."""
    r = spec.reference
    try:
        return Reference.from_text(str(r.x), str(r.y), str(r.psi))
    except ExpressionError as exc:
        for comp in ("x", "y", "psi"):
            try:
                Reference.from_text(*(str(getattr(r, c)) if c == comp else "0" for c in ("x", "y", "psi")))
            except ExpressionError:
                raise _wrap(exc, source, f"reference.{comp}") from None
        raise _wrap(exc, source, "reference") from None


def build_uncertainty(spec: ScenarioSpec, source: str) -> UncertaintyModel:
    """The true uncertainty (its bound is what controllers may use)."""
    u = spec.uncertainty
    if u.model == "none":
        return NoUncertainty(frame=u.frame)
    if u.model == "thesis":
        return ThesisUncertainty(frame=u.frame, scale=u.scale)
    assert u.components is not None and u.bounds is not None
    for name, texts in (("components", u.components), ("bounds", u.bounds)):
        for i, text in enumerate(texts):
            try:
                Expression(text, STATE_VARIABLES)
            except ExpressionError as exc:
                raise _wrap(exc, source, f"uncertainty.{name}[{i}]") from None
    return ExpressionUncertainty.from_text(u.components, u.bounds, frame=u.frame)


def _controller_spec(base: ControllerSpec, scheme: SchemeEntry, source: str, k: int) -> ControllerSpec:
    if not scheme.controller and scheme.md is None:
        return base
    data = base.model_dump()
    data.update(scheme.controller)
    if scheme.md is not None:
        data["md"] = {**data["md"], **scheme.md}
    from pydantic import ValidationError

    try:
        return ControllerSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_to_error(exc, source, f"schemes[{k}].controller", ControllerSpec) from None


def _md_graphs(graph: CommGraph, md: MDGains) -> tuple[CommGraph, CommGraph, CommGraph]:
    a0 = md.a if md.a0 is None else md.a0
    b0 = md.b if md.b0 is None else md.b0
    c0 = md.c if md.c0 is None else md.c0
    return graph.scaled(md.a, a0), graph.scaled(md.b, b0), graph.scaled(md.c, c0)


def build_controller(
    spec: ScenarioSpec,
    scheme: SchemeEntry,
    k: int,
    fleet: FleetModel,
    uncertainty: UncertaintyModel,
    formation: Formation,
    reference: Reference,
    source: str,
) -> Controller:
    """The controller of one scheme (a ``block`` entry: the user's class, its module imported)."""
    n = fleet.n_agents
    graph_spec = GraphSpec.model_validate(scheme.graph) if scheme.graph is not None else spec.graph
    graph = build_graph(graph_spec, n, source, f"schemes[{k}].graph" if scheme.graph is not None else "graph", formation)
    sigma = formation.offsets
    if scheme.block is not None:
        context = dict(fleet=fleet, sigma=sigma, graph=graph, reference=reference, uncertainty=uncertainty, scheme=scheme.id)
        cls = user_blocks.load_class(scheme.block, source, f"schemes[{k}].block")
        ctrl: Controller = user_blocks.construct(cls, scheme.params or {}, context, source, f"schemes[{k}]")
        return ctrl
    c = _controller_spec(spec.controller, scheme, source, k)
    gains = DSCGains.uniform(c.lambda1, c.lambda2, c.epsilon, n)
    cons = ConsensusGains(c.xi1, c.xi2, c.consensus_smoothing, c.consensus_norm)
    sid = scheme.id
    if sid == "decentralized":
        psi0 = float(reference.sample([spec_t0()]).p[0, 2])
        beta, alpha = formation.polar(psi0)
        return DecentralizedDSC(fleet, gains, uncertainty, beta, alpha)
    if sid in ("semi_desired", "centralized"):
        if sid == "centralized":
            pinned = (
                [i + 1 for i in range(n)]
                if c.centralized_pinning == "all"
                else [int(i) + 1 for i in np.flatnonzero(graph.pinning)]
            )
            weight = float(graph.pinning.max()) if graph.pinning.max() > 0 else 1.0
            graph = complete(n, pinned, pinning_weight=weight) if n > 1 else leader_only(n)
        return ConsensusDSC(
            fleet,
            gains,
            uncertainty,
            graph,
            cons,
            sigma,
            second_derivative=c.second_derivative,
            filter_time_constant=c.filter_time_constant,
            initial=c.initial_desired,
            scheme=sid,
        )
    if sid == "semi_states":
        return StateConsensusDSC(fleet, gains, uncertainty, graph, c.alpha1, c.alpha2, sigma, initial=c.initial_desired)
    # model-dependent baseline
    md_graph = leader_only(n) if sid == "md_decentralized" else graph
    ga, gb, gc = _md_graphs(md_graph, c.md)
    return ModelDependentTracking(
        fleet,
        ga,
        gb,
        gc,
        sigma,
        damping_compensation=c.md.damping_compensation,
        initial_estimate=c.md.initial_estimate,
        scheme=sid,
    )


def build_faults(spec: ScenarioSpec, n: int, source: str) -> FaultyActuators | None:
    """The plant-side actuator stage, or None when there are no faults and no limits."""
    if not spec.faults and spec.fault_model.limits is None:
        return None
    faults = []
    for k, f in enumerate(spec.faults):
        key = f"faults[{k}]"
        if f.agent > n:
            raise ScenarioError(f"agent {f.agent} does not exist (agents are 1..{n})", source=source, key=f"{key}.agent")
        try:
            acts = parse_actuators(f.actuator)
            eff = Expression(f.effectiveness) if f.effectiveness is not None else None
            faults.append(ActuatorFault(f.agent, acts, f.kind, f.onset, f.severity, eff, f.min_effectiveness, f.hard_over))
        except (ScenarioError, ExpressionError) as exc:
            raise ScenarioError(getattr(exc, "reason", str(exc)), source=source, key=key) from None
    limits = None
    if spec.fault_model.limits is not None:
        lim = _table(spec.fault_model.limits, source, "fault_model.limits")
        if lim.shape != (3, 2):
            raise ScenarioError(
                "limits must be [[lo, hi] surge, [lo, hi] sway, [lo, hi] yaw]", source=source, key="fault_model.limits"
            )
        try:
            limits = ActuatorLimits(np.tile(lim[:, 0], (n, 1)), np.tile(lim[:, 1], (n, 1)))
        except ScenarioError as exc:
            raise ScenarioError(exc.reason, source=source, key="fault_model.limits") from None
    try:
        return FaultyActuators(n, tuple(faults), spec.fault_model.frame, limits)
    except ScenarioError as exc:
        raise ScenarioError(exc.reason, source=source, key="faults") from None


def build_fdi(spec: ScenarioSpec, n: int, source: str) -> FDIModel:
    """The FDI model: what the fault-tolerant controller is told."""
    fdi = spec.fdi
    reports: list[FDIReport] = []
    first_onset = min((f.onset for f in spec.faults), default=0.0)
    try:
        if fdi.mode == "perfect":
            by_agent: dict[int, tuple[float, list[float]]] = {}
            for k, f in enumerate(spec.faults):
                if f.kind != "loe":
                    continue
                onset, sev = by_agent.get(f.agent, (f.onset, [0.0, 0.0, 0.0]))
                estimate = fdi.severity_scale * f.severity
                if f.effectiveness is None and estimate >= 1.0:
                    raise ScenarioError(
                        f"severity_scale = {fdi.severity_scale:g} estimates the severity {f.severity:g} of faults[{k}] "
                        f"as {estimate:g}, at or above 1 (a total loss: the compensation of eq. 4.1.14 divides by "
                        f"1 - f_hat); give a scale below {1.0 / f.severity:.4g}",
                        source=source,
                        key="fdi.severity_scale",
                    )
                for a in parse_actuators(f.actuator):
                    sev[a] = estimate if f.effectiveness is None else sev[a]
                by_agent[f.agent] = (min(onset, f.onset), sev)
            for agent, (onset, sev) in sorted(by_agent.items()):
                reports.append(FDIReport(agent, onset + fdi.delay, (sev[0], sev[1], sev[2])))
        elif fdi.mode == "reports":
            for k, r in enumerate(fdi.reports):
                sev_list = [float(r.severity)] * 3 if isinstance(r.severity, float | int) else [float(x) for x in r.severity]
                if len(sev_list) != 3:
                    raise ScenarioError("severity needs 1 or 3 values", source=source, key=f"fdi.reports[{k}].severity")
                when = r.detected_at if r.detected_at is not None else first_onset + fdi.delay
                try:
                    reports.append(FDIReport(r.agent, when, (sev_list[0], sev_list[1], sev_list[2])))
                except ScenarioError as exc:
                    raise ScenarioError(exc.reason, source=source, key=f"fdi.reports[{k}]") from None
        return FDIModel(n, tuple(reports))
    except ScenarioError as exc:
        if exc.source is not None:
            raise
        raise ScenarioError(exc.reason, source=source, key="fdi") from None


def run_records(actuator: FaultyActuators | None, fdi: FDIModel | None, graph: CommGraph | FloatArray) -> dict[str, object]:
    """What a run's results carry about its faults, FDI model, limits and graph, as plain data.

    ``fault_events``, ``fdi_reports`` (when ``fdi`` informs the run), ``actuator_limits`` (when
    limited) and ``graph_adjacency`` (dense lists for a small fleet, CSR arrays for a large one:
    :func:`shoal.graphs.record.graph_record`): the records :mod:`shoal.io.events` reads.
    """
    from shoal.graphs.record import graph_record

    adjacency = graph.csr_arrays if isinstance(graph, CommGraph) else CommGraph(graph, np.ones(len(graph))).csr_arrays
    out: dict[str, object] = {
        "fault_events": actuator.fault_events() if actuator is not None else (),
        "graph_adjacency": graph_record(*adjacency),
    }
    if fdi is not None:
        out["fdi_reports"] = fdi.report_events()
    if actuator is not None and actuator.limits is not None:
        out["actuator_limits"] = {"lower": actuator.limits.lower.tolist(), "upper": actuator.limits.upper.tolist()}
    return out


def _ftc_spec(base: FTCSpec, scheme: SchemeEntry, source: str, k: int) -> FTCSpec:
    if scheme.ftc is None:
        return base
    from pydantic import ValidationError

    try:
        return FTCSpec.model_validate({**base.model_dump(), **scheme.ftc})
    except ValidationError as exc:
        raise validation_to_error(exc, source, f"schemes[{k}].ftc", FTCSpec) from None


def spec_t0() -> float:
    """Start time of every run (s)."""
    return 0.0


def build_network_params(spec: ScenarioSpec, n: int, source: str) -> NetworkParams | None:
    """The ``[network]`` section as :class:`NetworkParams` (None for the ideal exchange), checked against the run."""
    params = network_params(spec.network, n, source=source)  # checked even when ideal: a bad value is never ignored
    if spec.network.model == "ideal":
        return None
    if params.is_ideal:
        return params
    lanes_cannot = (
        "a continuous delay (no broadcast period, TDMA, loss, jitter or quantization)" if params.is_continuous
        else "proximity graphs" if spec.network.proximity_range is not None
        else "a schedule of graphs" if spec.network.topology
        else None
    )  # fmt: skip
    if spec.simulation.engine == "simd" and lanes_cannot is not None:
        raise ScenarioError(
            f"engine 'simd' runs packet networks, not {lanes_cannot} (the scalar compiled engine and numpy do); use engine = "
            "'auto', 'numba' or 'numpy'",
            source=source,
            key="simulation.engine",
        )
    if spec.simulation.integrator not in ("rk4", "heun", "euler"):
        raise ScenarioError(
            "a communication network needs a fixed-step integrator (packets and delays live on the step grid); "
            "use integrator = 'rk4'",
            source=source,
            key="simulation.integrator",
        )
    return params


def build_onboard(spec: ScenarioSpec, n: int, source: str) -> OnboardParams | None:
    """``[current]``, ``[sensing]`` and ``[fdi] source = "estimator"`` as :class:`OnboardParams` (None when all are off)."""
    estimator = spec.fdi.estimator if spec.fdi.source == "estimator" else None
    if estimator is None:  # the estimator's values are checked even while the FDI model is in use
        estimator_spec(spec.fdi.estimator, spec.simulation.dt, None, source)
    onboard = onboard_params(
        spec.current, spec.sensing, estimator, n_agents=n, sim_dt=spec.simulation.dt, source=source, faults=spec.sensor_faults
    )
    if onboard is None:
        return None
    on = [k for k, v in (("current.model", onboard.current), ("sensing.enabled", onboard.sensing),
                         ("fdi.source", onboard.estimator)) if v is not None]  # fmt: skip
    off_lanes = [k for k in on if k != "current.model"]  # the SIMD lanes run currents
    if spec.simulation.engine == "simd" and off_lanes:
        raise ScenarioError(
            f"engine 'simd' cannot run {off_lanes[0]} (sensors and the computed FDI run in the scalar kernel, "
            "engine = 'numba', and in numpy; the SIMD lanes run currents); use engine = 'auto', 'numba' or 'numpy'",
            source=source,
            key="simulation.engine",
        )
    if spec.simulation.integrator not in ("rk4", "heun", "euler"):
        raise ScenarioError(
            f"{on[0]} needs a fixed-step integrator (sensors and the FDI live on the step grid); use integrator = 'rk4'",
            source=source,
            key="simulation.integrator",
        )
    return onboard


def build_runs(spec: ScenarioSpec, source: str, case: str = "") -> list[BuiltRun]:
    """One :class:`BuiltRun` per scheme of the (already case-resolved) spec."""
    vehicles = build_vehicles(spec, source)
    fleet = FleetModel(tuple(vehicles))
    n = fleet.n_agents
    eta0, nu0 = build_initial(spec, n, source)
    uncertainty = build_uncertainty(spec, source)
    formation = build_formation(spec, n, source)
    reference = build_reference(spec, source)
    scenario_graph = build_graph(spec.graph, n, source, formation=formation)
    sim = spec.simulation
    integ = make_integrator(sim.integrator, sim.dt, rtol=sim.rtol, atol=sim.atol)
    m = spec.metrics
    mspec = MetricSpec(
        error_reference=m.error_reference,
        steady_window=m.steady_window,
        steady_statistic=m.steady_statistic,
        settling_reference=m.settling_reference,
        settling_envelope_fraction=m.settling_envelope_fraction,
        settling_band_relative=m.settling_band_relative,
        settling_band_absolute=m.settling_band_absolute,
        effort_signal=m.effort_signal,
        recovery_band_relative=m.recovery_band_relative,
        recovery_band_absolute=m.recovery_band_absolute,
    )
    plant = FleetPlant(fleet, uncertainty)
    actuator = build_faults(spec, n, source)
    network = build_network_params(spec, n, source)
    fdi = build_fdi(spec, n, source)
    onboard = build_onboard(spec, n, source)
    estimator = spec.fdi.source == "estimator"
    meta: dict[str, object] = {"scenario": spec.scenario.name, "case": case}
    if spec.faults:
        meta["t_fault"] = min(f.onset for f in spec.faults)
    meta.update(run_records(actuator, None if estimator else fdi, scenario_graph))
    meta["fdi_estimator"] = estimator
    if spec.sensor_faults:  # the sensor faults' records (shoal.io.events.SENSOR_FAULT_EVENTS)
        meta["sensor_fault_events"] = [
            {"agent": f.agent, "sensor": f.sensor, "kind": f.kind, "onset": f.onset,
             "end": None if f.end is None else float(f.end), "magnitude": f.magnitude}
            for f in spec.sensor_faults
        ]  # fmt: skip
    runs = []
    for k, scheme in enumerate(spec.schemes):
        ctrl = build_controller(spec, scheme, k, fleet, uncertainty, formation, reference, source)
        if scheme.block is not None:
            lead = reference.sample([spec_t0()])
            user_blocks.check_runs(ctrl, eta0, nu0, lead.p[0], lead.v[0], lead.a[0], source, f"schemes[{k}].block")
        ftc = _ftc_spec(spec.ftc, scheme, source, k)
        run_meta = {**meta, "scheme": scheme.id, "ftc": ftc.enabled}
        if ftc.enabled:
            if scheme.id.startswith("md_") or scheme.block is not None:
                what = "the block scheme " if scheme.block is not None else ""
                raise ScenarioError(
                    f"the fault-tolerant compensation (ftc) needs a built-in DSC scheme, not {what}{scheme.id}; "
                    "set ftc = { enabled = false } for this scheme",
                    source=source,
                    key=f"schemes[{k}]",
                )
            # with the estimator the engine replaces the empty model by the run's computed FDI (shoal.sim.onboard)
            told = FDIModel(n) if estimator else fdi
            ctrl = FaultTolerantDSC(ctrl, told, ftc.delta1, ftc.delta2, stacked=scheme.id == "centralized")
            if told.reports:
                run_meta["t_detect"] = min(r.detected_at for r in fdi.reports)
        try:
            problem = FleetProblem(
                plant,
                ctrl,
                reference,
                eta0,
                nu0,
                sim.t_final,
                formation.offsets,
                metadata=run_meta,
                actuator=actuator,
                network=network,
                onboard=onboard,
                integrator=integ,
                engine=sim.engine,
                divergence_threshold=sim.divergence_threshold,
            )
        except SimulationError as exc:
            raise _wrap(exc, source, "fleet") from None
        try:  # one agent diagram per problem, validated once here (shoal.scenarios.diagram)
            diagram = agent_diagram(problem, f"{spec.scenario.name} {scheme.id}".strip())
        except DiagramError as exc:
            raise _wrap(exc, source, f"schemes[{k}]" + (".block" if scheme.block is not None else "")) from None
        runs.append(
            BuiltRun(
                case,
                scheme.id,
                scheme.label or scheme.id,
                problem,
                integ,
                sim.record_every,
                sim.divergence_threshold,
                mspec,
                sim.engine,
                graph_for_metrics(scenario_graph),
                None if estimator else fdi,
                diagram,
            )
        )
    return runs


def check_buildable(spec: ScenarioSpec, source: str, case: str = "") -> None:
    """Build every scheme once and run the pre-flight checks, so semantic errors surface at load time.

    The step, time-expression and uncertainty checks are those of
    :mod:`shoal.scenarios.preflight`; the memory check is made by the loader
    over all cases first.
    """
    try:
        check_steps(spec, source)
        check_steady_window(spec, source, spec_t0())
        check_event_times(spec, source, spec_t0())
        check_lock_onsets(spec, source)
        build_runs(spec, source, case)
        check_time_expressions(spec, source)
        eta0, nu0 = build_initial(spec, len(spec.fleet.vehicles), source)
        check_uncertainty(spec, eta0, nu0, source)
    except ScenarioError as exc:
        if case:
            raise ScenarioError(f"(case {case}) {exc.reason}", source=exc.source, key=exc.key) from None
        raise
    except ShoalError as exc:  # pragma: no cover - every path above wraps its errors
        raise ScenarioError(str(exc), source=source) from None
