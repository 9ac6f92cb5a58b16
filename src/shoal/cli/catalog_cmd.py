"""``shoal list``, ``shoal vehicles`` and ``shoal check``: what ships, and the conformance checks over it."""

from __future__ import annotations

from typing import Annotated, Any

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
    emit(_console(), [table, verify], mode)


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


def vehicles_cmd(
    plain: Annotated[bool, PLAIN] = False,
    as_json: Annotated[bool, JSON] = False,
) -> None:
    """List the catalog vehicles: name, provenance, mass and main parameters (--json: full matrices)."""
    from rich.text import Text

    mode = _mode(plain, as_json)
    table, records = vehicles_table()
    console = _console()
    if mode != "rich":
        emit(console, [table], mode, {"vehicles": records} if mode == "json" else None)
        return
    # on a terminal the description and provenance (a paragraph each) go below the table of numbers
    narrow = TableData(table.name, table.title, [c for c in table.columns if not c.fold], table.rows)
    emit(console, [narrow], mode)
    for r in table.rows:
        console.print(Text(r["name"], style="bold") + Text(f": {r['description']}. {r['provenance']}"))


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
