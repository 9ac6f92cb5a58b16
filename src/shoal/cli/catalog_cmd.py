"""``shoal list``, ``shoal vehicles`` and ``shoal check``: what ships, and the conformance checks over it."""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
import typer

from shoal.cli.common import add_command, fail
from shoal.cli.common import console as _console
from shoal.cli.output import Column, OutputMode, TableData, emit, output_mode

PLAIN = typer.Option("--plain", help="Tab-separated text for scripts (no boxes, full precision)")
JSON = typer.Option("--json", help="One JSON object on stdout for scripts")


def _mode(plain: bool, as_json: bool) -> OutputMode:
    try:
        return output_mode(plain, as_json)
    except ValueError as exc:
        raise fail(str(exc)) from None


def list_cmd(
    plain: Annotated[bool, PLAIN] = False,
    as_json: Annotated[bool, JSON] = False,
) -> None:
    """List the bundled scenarios with a one-line description each."""
    from shoal.scenarios.loader import bundled_names, load_scenario

    mode = _mode(plain, as_json)
    rows = []
    for name in bundled_names():
        s = load_scenario(name)
        rows.append(
            {
                "name": name,
                "cases": len(s.cases),
                "schemes": ", ".join(e.id for e in s.spec.schemes),
                "description": s.spec.scenario.description,
            }
        )
    table = TableData(
        "scenarios",
        "Bundled scenarios (run with `shoal run NAME`)",
        [
            Column("name", "name"),
            Column("cases", "cases", numeric=True),
            Column("schemes", "schemes", fold=True),
            Column("description", "description", fold=True),
        ],
        rows,
    )
    from shoal.scenarios.verification import load_check, verification_names

    checks = [load_check(name) for name in verification_names()]
    verify = TableData(
        "verification",
        "Verification scenarios: a block against theory (run with `shoal tolerance NAME --vary comm_delay`)",
        [Column("name", "name"), Column("model", "model"), Column("description", "description", fold=True)],
        [{"name": c.name, "model": c.spec.model.kind, "description": c.spec.scenario.description} for c in checks],
    )
    from shoal.scenarios.path_names import path_scenario_names
    from shoal.scenarios.path_section import load_path_scenario

    paths = [load_path_scenario(name) for name in path_scenario_names()]
    follow = TableData(
        "path_following",
        "Path-following scenarios: 6-DOF REMUS 100 fleets (run with `shoal run NAME` or `shoal path-follow NAME`)",
        [Column("name", "name"), Column("vehicles", "vehicles", numeric=True), Column("scheme", "scheme"),
         Column("description", "description", fold=True)],
        [{"name": p.name, "vehicles": p.n, "scheme": p.scheme, "description": p.description} for p in paths],
    )  # fmt: skip
    from shoal.study.thruster_formation_scenario import bundled_thruster_formation, thruster_formation_source

    formations = []
    for name in bundled_thruster_formation():
        found = thruster_formation_source(name)
        tf = found[0]["thruster_formation"] if found is not None else {}
        formations.append({"name": name, "vehicles": len(tf.get("offsets", [])), "vehicle": str(tf.get("vehicle", ""))})
    thr = TableData(
        "thruster_formation",
        "Thruster-vehicle formations: 6-DOF DSC schemes, a thruster failure with and without reallocation (`shoal run NAME`)",
        [Column("name", "name"), Column("vehicles", "vehicles", numeric=True), Column("vehicle", "vehicle")],
        formations,
    )
    from shoal.scenarios.open_loop_section import load_open_loop_scenario, open_loop_names

    loops = [load_open_loop_scenario(name) for name in open_loop_names()]
    open_loop = TableData(
        "open_loop",
        "Open-loop scenarios: a 6-DOF vehicle driven by commands of t (run with `shoal run NAME`)",
        [Column("name", "name"), Column("vehicle", "vehicle"), Column("description", "description", fold=True)],
        [{"name": c.name, "vehicle": c.section.vehicle, "description": c.spec.scenario.description} for c in loops],
    )
    emit(_console(), [table, verify, follow, thr, open_loop], mode)


def vehicles_table() -> tuple[TableData, list[dict[str, Any]]]:
    """The catalog as a table (main parameters) and as full records (matrices, provenance) for ``--json``."""
    from shoal.vehicles.catalog import catalog_entry, get_vehicle, list_vehicles
    from shoal.vehicles.model import QUADRATIC_NAMES

    rows: list[dict[str, Any]] = []
    records: list[dict[str, Any]] = []
    for name, description in list_vehicles().items():
        v = get_vehicle(name)
        entry = catalog_entry(name)
        m = entry.get("hydrodynamics", {}).get("m")
        M, D = v.mass_matrix, v.damping
        quadratic = {k: float(x) for k, x in zip(QUADRATIC_NAMES, v.quadratic, strict=True) if x != 0}
        rows.append(
            {
                "name": name,
                "description": description,
                "rigid_body_mass": None if m is None else float(m),
                "m11": float(M[0, 0]),
                "m22": float(M[1, 1]),
                "m33": float(M[2, 2]),
                "d11": float(D[0, 0]),
                "d22": float(D[1, 1]),
                "d33": float(D[2, 2]),
                "quadratic_damping": "yes" if quadratic else "no",
                "provenance": " ".join(v.provenance.split()),
            }
        )
        records.append(
            {
                "name": name,
                "description": description,
                "provenance": " ".join(v.provenance.split()),
                "rigid_body_mass": None if m is None else float(m),
                "mass_matrix": M.tolist(),
                "damping": D.tolist(),
                "quadratic": quadratic,
                "units": "kg, kg m^2 (M); N s/m, N m s/rad (D); Fossen sign convention for quadratic damping",
            }
        )
    table = TableData(
        "vehicles",
        "Catalog vehicles (a name for fleet.vehicles): M = rigid body + added mass, D = linear damping (surge, sway, yaw)",
        [
            Column("name", "name"),
            Column("description", "description", fold=True),
            Column("rigid_body_mass", "m (kg)", "kg", numeric=True),
            Column("m11", "M11 (kg)", "kg", numeric=True),
            Column("m22", "M22 (kg)", "kg", numeric=True),
            Column("m33", "M33 (kg m²)", "kg m^2", numeric=True),
            Column("d11", "D11 (N s/m)", "N s/m", numeric=True),
            Column("d22", "D22 (N s/m)", "N s/m", numeric=True),
            Column("d33", "D33 (N m s/rad)", "N m s/rad", numeric=True),
            Column("quadratic_damping", "quadratic"),
            Column("provenance", "provenance", fold=True),
        ],
        rows,
    )
    return table, records


def six_dof_table(vehicles: dict[str, Any]) -> tuple[TableData, list[dict[str, Any]]]:
    """6-DOF vehicles (:class:`shoal.vehicles.six_dof.SixDofVehicle` by name) as a table and as full records."""
    rows: list[dict[str, Any]] = []
    records: list[dict[str, Any]] = []
    for name, v in vehicles.items():
        M, h, a = v.matrix("M"), v.params.hull, v.params.act
        row = {
            "name": name,
            "description": v.description,
            "rigid_body_mass": float(v.mass),
            "m11": float(M[0, 0]),
            "m22": float(M[1, 1]),
            "m44": float(M[3, 3]),
            "m66": float(M[5, 5]),
            "bg": float(h.zg - h.zb),
            "actuators": f"propeller <= {a.n_max:g} rpm (T {a.t_n:g} s); rudder, stern planes <= "
            f"{np.degrees(a.delta_max):g} deg (T {a.t_delta:g} s)",
            "provenance": v.provenance,
        }
        rows.append(row)
        records.append({**row, "mass_matrix": M.tolist(), "units": "kg, kg m, kg m^2 (M, about CO); m (BG)"})
    table = TableData(
        "vehicles_6dof",
        "6-DOF vehicles: M = rigid body + added mass about CO; BG = z_g - z_b",
        [
            Column("name", "name"),
            Column("description", "description", fold=True),
            Column("rigid_body_mass", "m (kg)", "kg", numeric=True),
            Column("m11", "M11 (kg)", "kg", numeric=True),
            Column("m22", "M22 (kg)", "kg", numeric=True),
            Column("m44", "M44 (kg m²)", "kg m^2", numeric=True),
            Column("m66", "M66 (kg m²)", "kg m^2", numeric=True),
            Column("bg", "BG (m)", "m", numeric=True),
            Column("actuators", "actuators", fold=True),
            Column("provenance", "provenance", fold=True),
        ],
        rows,
    )
    return table, records


def thruster_table(vehicles: dict[str, Any]) -> tuple[TableData, list[dict[str, Any]]]:
    """Thruster vehicles (:class:`shoal.vehicles.thrusters.ThrusterVehicle` by name) as a table and as full records."""
    rows: list[dict[str, Any]] = []
    records: list[dict[str, Any]] = []
    for name, v in vehicles.items():
        M = np.array([[float(x) for x in row] for row in v.hull.M])
        dof = ", ".join(("surge", "sway", "heave", "roll", "pitch", "yaw")[d] for d in v.controlled_dof)
        row = {
            "name": name,
            "description": v.description,
            "rigid_body_mass": float(v.mass),
            "m11": float(M[0, 0]),
            "m66": float(M[5, 5]),
            "bg": float(v.hull.zg - v.hull.zb),
            "thrusters": v.n_thrusters,
            "actuators": f"{v.n_thrusters} thrusters, {v.lower.min():g} to {v.upper.max():g} N; controls {dof}",
            "provenance": v.provenance
            + ("" if v.length_m is None else f" Length {v.length_m:g} m (collision checks only): {v.length_provenance}"),
        }
        rows.append(row)
        records.append({**row, "length_m": v.length_m, "mass_matrix": M.tolist(), "configuration_matrix": v.b.tolist(),
                        "min_thrust": v.lower.tolist(), "max_thrust": v.upper.tolist()})  # fmt: skip
    table = TableData(
        "vehicles_thrusters",
        "Thruster vehicles: M = rigid body + added mass about CO; BG = z_g - z_b",
        [
            Column("name", "name"),
            Column("description", "description", fold=True),
            Column("rigid_body_mass", "m (kg)", "kg", numeric=True),
            Column("m11", "M11 (kg)", "kg", numeric=True),
            Column("m66", "M66 (kg m²)", "kg m^2", numeric=True),
            Column("bg", "BG (m)", "m", numeric=True),
            Column("thrusters", "thrusters", numeric=True),
            Column("actuators", "actuators", fold=True),
            Column("provenance", "provenance", fold=True),
        ],
        rows,
    )
    return table, records


def _six_dof(path: str | None) -> tuple[TableData, list[dict[str, Any]]]:
    from shoal.errors import ModelError
    from shoal.vehicles.six_dof import get_six_dof_vehicle, list_six_dof_vehicles, six_dof_vehicles_from_file
    from shoal.vehicles.thrusters import is_thruster_file, thruster_vehicles_from_file

    try:
        if path is not None and is_thruster_file(path):
            return thruster_table(thruster_vehicles_from_file(path))
        if path is not None:
            return six_dof_table(six_dof_vehicles_from_file(path))
        return six_dof_table({name: get_six_dof_vehicle(name) for name in list_six_dof_vehicles()})
    except ModelError as exc:
        raise fail(str(exc)) from None


def vehicles_cmd(
    plain: Annotated[bool, PLAIN] = False,
    as_json: Annotated[bool, JSON] = False,
    file: Annotated[
        str | None,
        typer.Option("--file", help="Check a 6-DOF vehicle file ([vehicle.NAME] tables: remus or thrusters) and list it"),
    ] = None,
) -> None:
    """List the catalog vehicles: name, provenance, mass and main parameters (--json: full matrices)."""
    from rich.text import Text

    mode = _mode(plain, as_json)
    six, six_records = _six_dof(file)
    table, records = vehicles_table() if file is None else (None, [])
    tables = [six] if table is None else [table, six]
    thr_records: list[dict[str, Any]] = []
    if file is None:  # the bundled thruster vehicles (the generic example and the BlueROV2 Heavy), with provenance
        from shoal.vehicles.thrusters import bundled_thruster_vehicles

        thr, thr_records = thruster_table(bundled_thruster_vehicles())
        tables.append(thr)
    console = _console()
    if mode != "rich":
        extra = {"vehicles": records, "vehicles_6dof": six_records} if mode == "json" else None
        if extra is not None and thr_records:
            extra["vehicles_thrusters"] = thr_records
        emit(console, tables, mode, extra)
        return
    # on a terminal the description and provenance (a paragraph each) go below the table of numbers
    for t in tables:
        narrow = TableData(t.name, t.title, [c for c in t.columns if not c.fold], t.rows)
        emit(console, [narrow], mode)
        for r in t.rows:
            more = f" Actuators: {r['actuators']}." if "actuators" in r else ""
            console.print(Text(r["name"], style="bold") + Text(f": {r['description']}.{more} {r['provenance']}"))


def check_cmd(
    scenarios: Annotated[bool, typer.Option("--scenarios/--no-scenarios", help="Also check every bundled scenario")] = True,
) -> None:
    """Run the shipped conformance checks over catalog vehicles, controllers and bundled scenarios."""
    from shoal.conformance import run_checks

    results = run_checks(include_scenarios=scenarios)
    rows = [
        {"subject": r.subject, "check": r.check, "result": "pass" if r.passed else "FAIL", "detail": r.detail} for r in results
    ]
    table = TableData(
        "checks",
        "shoal conformance checks",
        [
            Column("subject", "subject"),
            Column("check", "check"),
            Column("result", "result"),
            Column("detail", "detail", fold=True),
        ],
        rows,
        styles={(i, "result"): "green" if r.passed else "red" for i, r in enumerate(results)},
    )
    console = _console()
    emit(console, [table], "rich")
    failed = [r for r in results if not r.passed]
    console.print(f"{len(results) - len(failed)} passed, {len(failed)} failed")
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "list", list_cmd)
    add_command(app, "vehicles", vehicles_cmd)
    add_command(app, "check", check_cmd)
