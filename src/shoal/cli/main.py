"""``shoal`` command line: the app and its entry point; each command lives in its own module."""

from __future__ import annotations

import sys
from typing import Annotated

import typer
from rich.console import Console
from rich.text import Text

from shoal import __version__
from shoal.cli import calibrate_cmd, catalog_cmd, fleet_cmd, report_cmd, reproduce_cmd, run_cmd, sweep_cmd, tolerance_cmd
from shoal.cli.common import EXIT_INPUT
from shoal.errors import ShoalError

app = typer.Typer(
    name="shoal",
    help="Cooperative control and fault recovery of fleets of heterogeneous AUVs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        print(f"shoal {__version__}")
        raise typer.Exit(0)


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")] = False,
) -> None:
    """Simulate, compare and check cooperative AUV control schemes."""


catalog_cmd.register(app)
run_cmd.register(app)
fleet_cmd.register(app)
tolerance_cmd.register(app)
reproduce_cmd.register(app)
sweep_cmd.register(app)
report_cmd.register(app)
calibrate_cmd.register(app)


def run() -> None:
    """Console-script entry point; turns stray shoal errors into exit code 2."""
    try:
        app()
    except ShoalError as exc:  # pragma: no cover - commands catch their own
        Console(stderr=True).print(Text("error: ", style="bold red") + Text(str(exc)))
        sys.exit(EXIT_INPUT)


if __name__ == "__main__":  # pragma: no cover
    run()
