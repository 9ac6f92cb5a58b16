"""``shoal list`` and ``shoal check``: what ships, and the conformance checks over it."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from shoal.cli.common import add_command, esc
from shoal.cli.common import console as _console


def list_cmd() -> None:
    """List the bundled scenarios with a one-line description each."""
    from shoal.scenarios.loader import bundled_names, load_scenario

    table = Table(title="Bundled scenarios (run with `shoal run NAME`)", show_lines=False)
    table.add_column("name", style="bold")
    table.add_column("cases", justify="right")
    table.add_column("schemes")
    table.add_column("description")
    for name in bundled_names():
        s = load_scenario(name)
        table.add_row(
            esc(name), str(len(s.cases)), esc(", ".join(e.id for e in s.spec.schemes)), esc(s.spec.scenario.description)
        )
    _console().print(table)


def check_cmd(
    scenarios: Annotated[bool, typer.Option("--scenarios/--no-scenarios", help="Also check every bundled scenario")] = True,
) -> None:
    """Run the shipped conformance checks over catalog vehicles, controllers and bundled scenarios."""
    from shoal.conformance import run_checks

    results = run_checks(include_scenarios=scenarios)
    table = Table(title="shoal conformance checks")
    for col in ("subject", "check", "result", "detail"):
        table.add_column(col)
    for r in results:
        table.add_row(esc(r.subject), esc(r.check), "[green]pass[/]" if r.passed else "[red]FAIL[/]", esc(r.detail))
    console = _console()
    console.print(table)
    failed = [r for r in results if not r.passed]
    console.print(f"{len(results) - len(failed)} passed, {len(failed)} failed")
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "list", list_cmd)
    add_command(app, "check", check_cmd)
