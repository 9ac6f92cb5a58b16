"""Turn a validated :class:`ScenarioSpec` into simulation objects.

This is the only module that maps configuration onto models, graphs,
controllers and problems; it names the offending key in every error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.control.base import Controller
from shoal.control.consensus import ConsensusGains
from shoal.control.dsc import DSCGains
from shoal.control.model_dependent import ModelDependentTracking
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC, StateConsensusDSC
from shoal.errors import ExpressionError, GraphError, ModelError, ScenarioError, ShoalError, SimulationError
from shoal.formation.offsets import Formation, regular_polygon, thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs.graph import CommGraph, complete, from_edges, leader_only
from shoal.graphs.thesis import thesis_graph
from shoal.metrics.definitions import MetricSpec
from shoal.scenarios.schema import ControllerSpec, GraphSpec, MDGains, ScenarioSpec, SchemeEntry
from shoal.sim.integrators import Integrator, make_integrator
from shoal.sim.plant import FleetPlant
from shoal.sim.simulate import FleetProblem
from shoal.vehicles.catalog import get_vehicle, vehicle_from_mapping
from shoal.vehicles.model import FleetModel, VehicleModel
from shoal.vehicles.uncertainty import ExpressionUncertainty, NoUncertainty, ThesisUncertainty, UncertaintyModel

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


def _wrap(exc: Exception, source: str, key: str) -> ScenarioError:
    return ScenarioError(str(exc), source=source, key=key)


def build_vehicles(spec: ScenarioSpec, source: str) -> list[VehicleModel]:
    """Vehicles of the fleet, from the catalog or the scenario's [vehicles.*]."""
    out = []
    for k, name in enumerate(spec.fleet.vehicles):
        try:
            if name in spec.vehicles:
                entry = spec.vehicles[name].model_dump(exclude_none=True)
                out.append(vehicle_from_mapping(name, entry))
            else:
                out.append(get_vehicle(name))
        except ModelError as exc:
            raise _wrap(exc, source, f"fleet.vehicles[{k}]") from None
    return out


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
    arr = np.array(value, dtype=float)
    if arr.shape != (n, 3):
        raise ScenarioError(f"needs {n} rows of 3 numbers (one per agent), got shape {arr.shape}", source=source, key=key)
    if not np.all(np.isfinite(arr)):
        row = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise ScenarioError(f"row {row} (agent {row + 1}) is not finite; give finite initial values", source=source, key=key)
    return arr


def build_initial(spec: ScenarioSpec, n: int, source: str) -> tuple[FloatArray, FloatArray]:
    """Initial earth pose and body velocity (N, 3)."""
    eta = _initial(spec.fleet.initial_eta, n, TABLE_3_1_ETA, "fleet.initial_eta", source)
    nu = _initial(spec.fleet.initial_nu, n, TABLE_3_1_NU, "fleet.initial_nu", source)
    eta = eta.copy()
    eta[:, :2] *= spec.fleet.initial_scale_eta
    return eta, nu * spec.fleet.initial_scale_nu


def build_graph(g: GraphSpec, n: int, source: str, key: str = "graph") -> CommGraph:
    """The communication graph; checks its size against the fleet."""
    try:
        if g.thesis is not None:
            graph = thesis_graph(g.thesis)
            if g.weight != 1.0 or g.pinning_weight != 1.0:
                graph = graph.scaled(g.weight, g.pinning_weight)
        else:
            assert g.edges is not None and g.pinned is not None
            edges = [tuple(e) for e in g.edges]
            graph = from_edges(
                n,
                edges,  # type: ignore[arg-type]
                g.pinned,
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
        else:
            form = Formation(np.array(f.offsets, dtype=float))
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
    try:
        assert u.components is not None and u.bounds is not None
        return ExpressionUncertainty.from_text(u.components, u.bounds, frame=u.frame)
    except ExpressionError as exc:
        raise _wrap(exc, source, "uncertainty.components") from None


def _controller_spec(base: ControllerSpec, scheme: SchemeEntry, source: str, k: int) -> ControllerSpec:
    if not scheme.controller and scheme.md is None:
        return base
    data = base.model_dump()
    data.update(scheme.controller)
    if scheme.md is not None:
        data["md"] = {**data["md"], **scheme.md}
    from pydantic import ValidationError

    from shoal.scenarios.loader import validation_to_error

    try:
        return ControllerSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_to_error(exc, source, f"schemes[{k}].controller") from None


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
    """The controller of one scheme."""
    n = fleet.n_agents
    c = _controller_spec(spec.controller, scheme, source, k)
    gains = DSCGains.uniform(c.lambda1, c.lambda2, c.epsilon, n)
    graph_spec = GraphSpec.model_validate(scheme.graph) if scheme.graph is not None else spec.graph
    graph = build_graph(graph_spec, n, source, f"schemes[{k}].graph" if scheme.graph is not None else "graph")
    sigma = formation.offsets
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


def spec_t0() -> float:
    """Start time of every run (s)."""
    return 0.0


def build_runs(spec: ScenarioSpec, source: str, case: str = "") -> list[BuiltRun]:
    """One :class:`BuiltRun` per scheme of the (already case-resolved) spec."""
    vehicles = build_vehicles(spec, source)
    fleet = FleetModel(tuple(vehicles))
    n = fleet.n_agents
    eta0, nu0 = build_initial(spec, n, source)
    uncertainty = build_uncertainty(spec, source)
    formation = build_formation(spec, n, source)
    reference = build_reference(spec, source)
    build_graph(spec.graph, n, source)
    sim = spec.simulation
    integ = make_integrator(sim.integrator, sim.dt, rtol=sim.rtol, atol=sim.atol)
    m = spec.metrics
    mspec = MetricSpec(
        error_reference=m.error_reference,
        steady_window=m.steady_window,
        steady_statistic=m.steady_statistic,
        settling_reference=m.settling_reference,
        settling_band_relative=m.settling_band_relative,
        settling_band_absolute=m.settling_band_absolute,
        effort_signal=m.effort_signal,
    )
    plant = FleetPlant(fleet, uncertainty)
    runs = []
    for k, scheme in enumerate(spec.schemes):
        ctrl = build_controller(spec, scheme, k, fleet, uncertainty, formation, reference, source)
        try:
            problem = FleetProblem(
                plant,
                ctrl,
                reference,
                eta0,
                nu0,
                sim.t_final,
                formation.offsets,
                metadata={"scenario": spec.scenario.name, "case": case, "scheme": scheme.id},
            )
        except SimulationError as exc:
            raise _wrap(exc, source, "fleet") from None
        runs.append(
            BuiltRun(
                case, scheme.id, scheme.label or scheme.id, problem, integ, sim.record_every, sim.divergence_threshold, mspec
            )
        )
    return runs


def check_buildable(spec: ScenarioSpec, source: str, case: str = "") -> None:
    """Build every scheme once so semantic errors surface at load time."""
    try:
        build_runs(spec, source, case)
    except ScenarioError as exc:
        if case:
            raise ScenarioError(f"(case {case}) {exc.reason}", source=exc.source, key=exc.key) from None
        raise
    except ShoalError as exc:  # pragma: no cover - every path above wraps its errors
        raise ScenarioError(str(exc), source=source) from None
