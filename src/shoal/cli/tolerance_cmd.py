"""``shoal tolerance``: the tolerance boundaries of the fault-tolerant schemes."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.text import Text

from shoal.cli.common import ForceOption, SetOption, add_command, claim_out, default_out, esc, fail, write_stdout
from shoal.cli.common import console as _console
from shoal.cli.output import Column, TableData, emit, output_mode
from shoal.errors import ShoalError


def tolerance_cmd(
    scenario: Annotated[str, typer.Argument(help="A fault scenario file or bundled name, e.g. thesis/4.3.3.2")],
    vary: Annotated[
        str,
        typer.Option(
            "--vary",
            help="detection_delay | severity_error | isolation (faults); comm_delay | packet_loss | broadcast_period (network)",
        ),
    ],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory")] = None,
    case: Annotated[str | None, typer.Option("--case", help="Scenario case label (default: the first)")] = None,
    severities: Annotated[str, typer.Option("--severities", help="detection_delay: severities to test")] = "0.8,0.85,0.9,0.95",
    max_delay: Annotated[float, typer.Option("--max-delay", help="Largest delay searched (s)")] = 20.0,
    band: Annotated[float, typer.Option("--band", help="Recovered: |error| below this at the end (m, rad)")] = 0.5,
    within: Annotated[float, typer.Option("--within", help="... from t_c + this many seconds (s)")] = 30.0,
    refine: Annotated[str, typer.Option("--refine", help="half_dt (rk4 at dt and dt/2) or adaptive (DOP853)")] = "half_dt",
    dt: Annotated[float | None, typer.Option("--dt", help="Integration step to search at (default: the scenario's)")] = None,
    force: ForceOption = False,
    plain: Annotated[bool, typer.Option("--plain", help="The table as tab-separated text for scripts")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="The table as one JSON object on stdout")] = False,
    set_: SetOption = None,
) -> None:
    """Search the tolerance boundary of a fault-tolerant scheme (Table 4.18, 4.3.3.3, 4.3.3.4).

    Writes tolerance.csv, tolerance.md and tolerance.png and prints the
    boundaries beside the thesis' published limits; every boundary is
    computed at dt and dt/2 (or with the adaptive solver) to show whether it
    depends on the integration.  An --out holding results is refused unless --force.
    --set KEY=VALUE changes the scenario first, as for shoal run (repeatable).
    """
    from shoal.api import set_options
    from shoal.io.outputs import write_csv, write_text
    from shoal.scenarios.verification import is_verification
    from shoal.sim.cold_start import cold_start_notice
    from shoal.study.runner import all_runs
    from shoal.study.tolerance import TOLERANCE_COLUMNS, RecoveryCriterion, analyse, boundaries_markdown, boundary_rows

    try:
        mode = output_mode(plain, as_json)
        values = set_options(set_ or [])
    except ValueError as exc:
        raise fail(str(exc)) from None
    _check_options(max_delay=max_delay, band=band, within=within)
    if is_verification(scenario):
        _verification(scenario, vary, out, force, mode, values)
        return
    if vary in SCHEME_COMM_VARY:
        _schemes_comm(scenario, vary, out, case, band, max_delay, force, mode, values)
        return
    if vary not in ("detection_delay", "severity_error", "isolation"):
        raise fail(
            "--vary must be detection_delay, severity_error, isolation, comm_delay, packet_loss or broadcast_period, "
            f"got {vary!r}"
        )
    if refine not in ("half_dt", "adaptive"):
        raise fail(f"--refine must be half_dt or adaptive, got {refine!r}")
    try:
        sev = [float(x) for x in severities.split(",") if x.strip()]
    except ValueError:
        raise fail(f"--severities must be comma-separated numbers, got {severities!r}") from None
    if any(not 0 <= s < 1 for s in sev):
        raise fail("--severities must lie in [0, 1)")
    loaded = _load(scenario, values)
    crit = RecoveryCriterion(band=band, settle_within=within)
    raw = loaded.raw
    if dt is not None:
        if not dt > 0:
            raise fail(f"--dt must be positive, got {dt}")
        raw = {**raw, "simulation": {**raw.get("simulation", {}), "dt": dt}}
    with _output_dir(out, loaded.name, force) as out_dir:
        console = _console()
        status_console = console if mode == "rich" else Console(stderr=True, highlight=False)
        if notice := cold_start_notice(all_runs(loaded)):
            status_console.print(notice, markup=False)
        try:
            with status_console.status("searching ...") as status:
                rows = analyse(
                    raw,
                    vary,  # type: ignore[arg-type]
                    case=case,
                    criterion=crit,
                    severities=sev,
                    max_delay=max_delay,
                    refine=refine,  # type: ignore[arg-type]
                    progress=lambda msg: status.update(esc(msg)),
                )
        except (ShoalError, ValueError) as exc:
            raise fail(str(exc)) from None
        write_csv(out_dir / "tolerance.csv", boundary_rows(rows), TOLERANCE_COLUMNS)
        md = boundaries_markdown(rows, crit)
        write_text(out_dir / "tolerance.md", f"# Tolerance analysis: {loaded.name} ({vary})\n\n" + md)
        from shoal.plots.figures import plot_tolerance

        plot_tolerance(rows, out_dir / "tolerance.png", f"{loaded.name}: {vary}")
        table = tolerance_table(rows, f"{loaded.name}: tolerance to {vary.replace('_', ' ')}, shoal beside the thesis")
        criterion = (
            f"recovered: no divergence and every agent's |error| <= {crit.band:g} (m for x, y; rad for psi) "
            f"from t_c + {crit.settle_within:g} s to the end"
        )
        _report(console, mode, table, {"scenario": loaded.name, "vary": vary, "criterion": criterion}, out_dir)


def _report(console: Console, mode: Any, table: TableData, meta: dict[str, str], out_dir: Path) -> None:
    """Print the table, the criterion and what was written, for people or scripts."""
    files = ["tolerance.csv", "tolerance.md", "tolerance.png"]
    if mode == "json":
        emit(console, [table], mode, {**meta, "out": str(out_dir), "files": files})
        return
    emit(console, [table], mode)
    if mode == "plain":
        write_stdout(console, f"# {meta['criterion']}\n# wrote {out_dir}: {', '.join(files)}\n")
        return
    console.print(Text(meta["criterion"], style="dim"))
    console.print(Text("wrote ") + Text(str(out_dir), style="bold") + Text(f": {', '.join(files)}"))


COMM_VARY = ("comm_delay", "broadcast_period")
SCHEME_COMM_VARY = ("comm_delay", "packet_loss", "broadcast_period")


def _schemes_comm(
    scenario: str,
    vary: str,
    out: Path | None,
    case: str | None,
    band: float,
    max_delay: float,
    force: bool,
    mode: Any,
    values: dict[str, Any],
) -> None:
    """``shoal tolerance SCENARIO --vary comm_delay|packet_loss|broadcast_period``: what each scheme survives."""
    from shoal.study.comm_tolerance import scheme_comm_tolerance

    loaded = _load(scenario, values)
    with _output_dir(out, loaded.name, force) as out_dir:
        console = _console()
        status_console = console if mode == "rich" else Console(stderr=True, highlight=False)
        hi = max_delay if vary == "comm_delay" else None
        try:
            with status_console.status("searching ...") as status:
                rows = scheme_comm_tolerance(
                    loaded.raw, vary, case=case, bound=band, hi=hi, progress=lambda msg: status.update(esc(msg))
                )
        except (ShoalError, ValueError) as exc:
            raise fail(str(exc)) from None
        criterion = (
            f"survives: no divergence and every agent's position error to its formation point <= {band:g} m "
            "over the last quarter of the run"
        )
        lines = ["| scheme | largest value survived | runs | note |", "| --- | --- | --- | --- |"]
        lines += [f"| {r.condition} | {r.text()} | {r.runs} | {r.note} |" for r in rows]
        _write_files(out_dir, rows, loaded.name, vary, criterion, lines)
        table = tolerance_table(rows, f"{loaded.name}: tolerance to {vary.replace('_', ' ')} per scheme")
        _report(console, mode, table, {"scenario": loaded.name, "vary": vary, "criterion": criterion}, out_dir)


def _check_options(*, max_delay: float, band: float, within: float) -> None:
    """The numeric options are refused by name before any scenario is read (not later, as a scenario key)."""
    import math

    if not (math.isfinite(max_delay) and max_delay > 0):
        raise fail(f"--max-delay must be a positive number of seconds (the largest delay searched), got {max_delay:g}")
    if not (math.isfinite(band) and band > 0):
        raise fail(f"--band must be a positive error bound (m for x, y; rad for psi), got {band:g}")
    if not (math.isfinite(within) and within >= 0):
        raise fail(f"--within must be a number of seconds >= 0, got {within:g}")


def _set_prefix(message: str, values: dict[str, Any]) -> str:
    """``message`` prefixed by the --set options given (a refused verification key is one of them)."""
    if not values:
        return message
    given = " ".join(f"--set {k}={v!r}" for k, v in values.items())
    return f"{given}: {message}"


def _load(scenario: str, values: dict[str, Any]) -> Any:
    """The scenario with the ``--set`` values applied (as ``shoal run --set``); input errors exit 2."""
    from shoal.scenarios.loader import load_scenario
    from shoal.study.sweep import set_values

    try:
        loaded = load_scenario(scenario)
        if values:
            loaded, _ = set_values(loaded.raw, loaded.source, values, option="--set")
    except ShoalError as exc:
        raise fail(str(exc)) from None
    return loaded


@contextmanager
def _output_dir(out: Path | None, name: str, force: bool) -> Iterator[Path]:
    """``--out`` (or the default name), refused if it holds other results unless ``--force``; locked while in use."""
    out_dir = out if out is not None else default_out(name + "-tolerance")
    with claim_out(out_dir, force):
        yield out_dir


def _write_files(out_dir: Path, rows: Sequence[Any], name: str, vary: str, criterion: str, table_md: list[str]) -> None:
    """tolerance.csv, tolerance.md (heading, criterion, the given Markdown table) and tolerance.png."""
    from shoal.io.outputs import write_csv, write_text
    from shoal.plots.figures import plot_tolerance
    from shoal.study.tolerance import TOLERANCE_COLUMNS, boundary_rows

    write_csv(out_dir / "tolerance.csv", boundary_rows(rows), TOLERANCE_COLUMNS)
    md = [f"# Tolerance analysis: {name} ({vary})", "", criterion, "", *table_md]
    write_text(out_dir / "tolerance.md", "\n".join(md) + "\n")
    plot_tolerance(rows, out_dir / "tolerance.png", f"{name}: {vary}")


def _verification(scenario: str, vary: str, out: Path | None, force: bool, mode: Any, values: dict[str, Any]) -> None:
    """``shoal tolerance verify/...``: the communication limits of a verification scenario beside theory."""
    from shoal.scenarios.verification import load_check
    from shoal.study.comm_tolerance import comm_tolerance

    if vary not in COMM_VARY:
        raise fail(f"a verification scenario varies comm_delay or broadcast_period, got --vary {vary!r}")
    try:
        check = load_check(scenario, values)
    except ShoalError as exc:
        raise fail(_set_prefix(str(exc), values)) from None
    with _output_dir(out, check.name, force) as out_dir:
        console = _console()
        status_console = console if mode == "rich" else Console(stderr=True, highlight=False)
        try:
            with status_console.status("searching ...") as status:
                rows = comm_tolerance(check, vary, progress=lambda msg: status.update(esc(msg)))  # type: ignore[arg-type]
        except ShoalError as exc:
            raise fail(_set_prefix(str(exc), values)) from None
        except ValueError as exc:
            raise fail(f"{check.source}: {exc}") from None
        criterion = (
            "converges: the envelope of the largest distance from the fleet mean decays "
            f"(fitted exponential rate < 0 over the last 70 % of a {check.spec.simulation.t_final:g} s run), "
            "or the distance has fallen to round-off"
        )
        lines = ["| integration | limit found (s) | theory (s) | note |", "| --- | --- | --- | --- |"]
        for r in rows:
            theory = "—" if r.thesis is None else f"{r.thesis.value:.5g} ({r.thesis.printed})"
            lines.append(f"| {r.dt} | {r.boundary:.5g} | {theory} | {r.note} |")
        _write_files(out_dir, rows, check.name, vary, criterion, lines)
        table = tolerance_table(rows, f"{check.name}: tolerance to {vary.replace('_', ' ')}, shoal beside theory")
        _report(console, mode, table, {"scenario": check.name, "vary": vary, "criterion": criterion}, out_dir)


def tolerance_table(rows: Sequence[Any], title: str) -> TableData:
    """The boundaries found beside the thesis' published limits ("no limit found" spelled out)."""
    from shoal.study.tolerance import boundary_rows

    data = [
        {
            **r,
            "shoal": b.text(),
            "thesis": "—" if b.thesis is None else b.thesis.text(),
            "thesis_printed": None if b.thesis is None else b.thesis.printed,
        }
        for r, b in zip(boundary_rows(rows), rows, strict=True)
    ]
    parameters = list(dict.fromkeys(b.parameter for b in rows))
    if len(parameters) == 1:  # one quantity: name it in the title, not on every row
        title = f"{title}: {parameters[0]}"
    cols = [
        *([Column("parameter", "parameter", fold=True)] if len(parameters) > 1 else []),
        Column("condition", "condition"),
        Column("dt", "integration"),
        Column("shoal", "shoal"),
        Column("thesis", "thesis"),
        Column("runs", "runs", numeric=True),
        Column("note", "note", fold=True),
    ]
    styles = {(i, "shoal"): "yellow" for i, b in enumerate(rows) if b.result != "limit"}
    return TableData("tolerance", title, cols, data, styles=styles)


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "tolerance", tolerance_cmd)
