"""``shoal show``: what a scenario holds, and with ``--diagram`` the agent diagram of each run."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

import numpy as np
import typer

from shoal.cli.common import ScenarioArgument, SetOption, add_command, fail, write_stdout
from shoal.cli.common import console as _console
from shoal.errors import ShoalError


class DiagramFormat(StrEnum):
    """How ``--diagram`` prints: plain text or a Mermaid flowchart."""

    text = "text"
    mermaid = "mermaid"


def show_cmd(
    scenario: ScenarioArgument,
    diagram: Annotated[
        bool, typer.Option("--diagram", help="Print the agent diagram: blocks, ports (shape, unit), wires, channels, periods")
    ] = False,
    case: Annotated[str | None, typer.Option("--case", help="Only this case (label); default: every case")] = None,
    scheme: Annotated[str | None, typer.Option("--scheme", help="Only this scheme (id); default: every scheme")] = None,
    fmt: Annotated[
        DiagramFormat, typer.Option("--format", help="text, or mermaid (a flowchart for docs)", case_sensitive=False)
    ] = DiagramFormat.text,
    set_: SetOption = None,
) -> None:
    """Describe SCENARIO: its cases and schemes, and with --diagram the agent diagram of every run.

    The diagram is the one the scenario builder wires and validates for each run (every agent
    of a fleet has the same): the blocks with their ports (shape, unit, frame), state, period and
    features, the wires between ports, the virtual leader and the network channels between agents.
    Exit code 2 for an invalid scenario, case or scheme.
    """
    from shoal.api import load

    if _open_loop(scenario, diagram, set_) or _path_following(scenario, diagram, set_):
        return
    if _thruster_formation(scenario, diagram, set_):
        return
    try:
        s = load(scenario)
        if set_:
            from shoal.api import set_options

            s = s.with_values(set_options(set_))
        cases = [case] if case is not None else list(s.cases)
        schemes = [scheme] if scheme is not None else list(s.schemes)
        if not diagram:
            _summary(s.name, s.loaded.spec.scenario.description, cases, schemes)
            return
        parts = []
        for c in cases:
            for sid in schemes:
                d = s.diagram(c, sid)
                parts.append(d.to_mermaid() if fmt is DiagramFormat.mermaid else d.to_text())
    except ShoalError as exc:
        raise fail(str(exc)) from None
    sep = "\n" if fmt is DiagramFormat.text else "\n%% ----\n"
    write_stdout(_console(), sep.join(parts))


def _open_loop(scenario: str, diagram: bool, set_: list[str] | None) -> bool:
    """Describe SCENARIO if it is an open-loop one ([open_loop]); else False."""
    from shoal.scenarios.open_loop_section import load_open_loop_scenario, read_open_loop_raw

    try:
        if read_open_loop_raw(scenario) is None:
            return False
        from shoal.api import set_options

        loaded = load_open_loop_scenario(scenario, set_options(set_ or []))
    except (ShoalError, ValueError) as exc:
        raise fail(str(exc)) from None
    s = loaded.section
    cur = s.current.model if s.current.model != "fossen" or s.current.speed else "none"
    commands = ", ".join(f"{k} = {v}" for k, v in s.commands.items()) or "none (all 0)"
    lines = [f"{loaded.name}: {loaded.spec.scenario.description}".rstrip(": "),
             f"open loop: vehicle {s.vehicle}, t_final {s.t_final:g} s, dt {s.dt:g} s, integrator {s.integrator}, "
             f"attitude {s.attitude}, current {cur}", f"commands: {commands}"]  # fmt: skip
    if diagram:
        lines += ["diagram (no controller, no network, one vehicle):",
                  "  commands(t) [expressions] -> actuators (first order, saturated) -> 6-DOF vehicle "
                  f"({'quaternion' if s.attitude == 'quaternion' else 'Euler-angle'} kinematics) <- current ({cur})"]  # fmt: skip
    write_stdout(_console(), "\n".join(lines) + "\n")
    return True


#: What ``shoal show`` says of a path-following scenario's ``engine``.
_PLANT_ENGINE = {
    "numpy": "numpy (the reference loop)",
    "numba": "numba: the fleet's guidance, autopilots, plant with its faults and FDI compiled, three calls a step "
    "(network, coordination, reconfiguration numpy)",
}


def _path_following(scenario: str, diagram: bool, set_: list[str] | None) -> bool:
    """Describe SCENARIO if it is a path-following one ([path_following]); else False."""
    from shoal.scenarios.path_names import is_path_scenario_source

    if not is_path_scenario_source(scenario):
        return False
    from shoal.cli.path_follow_cmd import load_with_settings

    try:
        sc = load_with_settings(scenario, set_)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    legs = np.linalg.norm(np.diff(sc.waypoints, axis=0), axis=1)
    faults = ", ".join(f"vehicle {f.vehicle + 1} {f.actuator} {f.kind} at {f.onset:g} s" for f in sc.faults) or "none"
    nav = sc.navigation
    sensing = "the true state (no [path_following.sensing6])"
    if nav is not None:
        sensor_faults = ", ".join(f"vehicle {f.agent} {f.sensor} {f.kind} at {f.onset:g} s" for f in nav.suite.faults)
        sensing = (f"own sensors ({', '.join(nav.suite.sensors())}), 16-state EKF, "
                   f"{'sensor FDI' if nav.fdi is not None else 'no sensor FDI'}, current {sc.sensing_current} to the filters; "
                   f"sensor faults: {sensor_faults or 'none'}")  # fmt: skip
    lines = [f"{sc.name}: {sc.description}".rstrip(": "),
             f"path following: {sc.n} x {', '.join(sorted({v.name for v in sc.vehicles}))}, scheme {sc.scheme}, "
             f"{sc.waypoints.shape[0]} waypoints ({legs.sum():.0f} m), {sc.speed:g} m/s, t_final {sc.t_final:g} s, "
             f"dt {sc.dt:g} s, current {sc.current[0]:g} m/s at {sc.current[1]:g} deg",
             f"engine: {'auto = ' if sc.engine == 'auto' else ''}{_PLANT_ENGINE[sc.resolved_engine]}",
             f"network: {sc.network.model}; graph: {sc.graph.name}; faults: {faults}; on a fault: {sc.ftc.on_fault}",
             f"navigation: {sensing}"]  # fmt: skip
    if sc.surface is not None:
        relay = f", relaying {len(sc.relay.edges)} pairs" if sc.relay is not None else ""
        lines.append(f"surface leader: {sc.surface.vehicle.name} (3-DOF) on the path's track{relay}")
    if diagram:
        seen = "estimate" if nav is not None else "true state"
        lines += ["diagram (per vehicle, every dt; compiled or numpy by the engine above):",
                  *(["  sensors -> EKF" + (" -> sensor FDI (exclusion)" if nav is not None and nav.fdi else "")
                     + " -> estimate"] if nav is not None else []),
                  f"  {seen} -> LOS guidance (own path copy) -> path variable s_i -> network ({sc.network.model}) "
                  f"-> coordination ({sc.scheme}) -> speed reference",
                  f"  {seen} -> heading, depth, speed autopilots -> fins, propeller (faults) -> vehicle (6-DOF) "
                  "-> actuator FDI -> reconfiguration"]  # fmt: skip
    write_stdout(_console(), "\n".join(lines) + "\n")
    return True


def _thruster_formation(scenario: str, diagram: bool, set_: list[str] | None) -> bool:
    """Describe SCENARIO if it is a thruster formation ([thruster_formation]); else False."""
    from shoal.study.thruster_formation_scenario import load_thruster_formation, thruster_formation_source, with_settings

    found = thruster_formation_source(scenario)
    if found is None:
        return False
    raw, origin, base = found
    try:
        sc = load_thruster_formation(with_settings(raw, set_ or [], origin), origin, base)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    spec = sc.spec
    net = "ideal" if spec.network is None or spec.network.is_ideal else spec.network.model
    faults = ", ".join(f"agent {a + 1} thruster {f.thruster} {f.kind} at {f.onset:g} s" for a, f in spec.faults) or "none"
    iso = "the computed thruster FDI" if spec.isolation == "fdi" else f"isolated {spec.isolation_delay:g} s after the onset"
    lines = [f"{sc.name}: thruster formation of {spec.n_agents} x {spec.vehicle.name} ({spec.vehicle.n_thrusters} "
             f"thrusters), t_final {spec.t_final:g} s, dt {spec.dt:g} s, engine {sc.engine}",
             f"schemes: {', '.join(sc.schemes)}", f"cases: {', '.join(sc.cases)}",
             f"current: {spec.current[0]:g} m/s at {np.degrees(spec.current[1]):g} deg "
             f"({'known' if spec.controller_knows_current else 'unknown'} to the controller); network: {net}",
             f"faults: {faults}; diagnosis: {iso}"]  # fmt: skip
    if "rl" in raw:
        lines.append(f"learning task: [rl] with {', '.join(sorted(raw['rl']))}")
    if diagram:
        lines += ["diagram (per agent, every dt; numpy, or the compiled 6-DOF kernel, beside the formation engines):",
                  f"  poses and rates -> 6-DOF cooperative law (scheme; network: {net}) -> demanded body force",
                  "  -> allocation (what the diagnosis has isolated, in the case 'reallocation') -> thruster bank "
                  "(rates, limits, faults) -> hull (RK4, current) -> thruster FDI"]  # fmt: skip
    write_stdout(_console(), "\n".join(lines) + "\n")
    return True


def _summary(name: str, description: str, cases: list[str], schemes: list[str]) -> None:
    lines = [f"{name}: {description}".rstrip(": "), f"cases: {', '.join(repr(c) for c in cases)}",
             f"schemes: {', '.join(schemes)}", "(--diagram prints the agent diagram of each run)"]  # fmt: skip
    write_stdout(_console(), "\n".join(lines) + "\n")


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "show", show_cmd)
