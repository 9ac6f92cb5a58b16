"""``shoal run``: every case and scheme of a scenario, with metrics, time series, figures and report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from shoal.cli.common import EXIT_DIVERGED, EXIT_INTERRUPTED, default_out, fail, fmt, progress
from shoal.cli.common import console as _console
from shoal.errors import ShoalError


def run_cmd(
    scenario: Annotated[str, typer.Argument(help="A scenario .toml file or a bundled name such as thesis/3.7.2")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory (default runs/<name>-<timestamp>)")] = None,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Write figures/*.png")] = True,
    report: Annotated[bool, typer.Option("--report/--no-report", help="Write report.html (self-contained, offline)")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar")] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", "-s", metavar="KEY=VALUE", help="Set a dotted scenario key to a TOML value, as sweep --grid; repeatable"
        ),
    ] = None,
) -> None:
    """Run every case and scheme of SCENARIO and write metrics, time series, figures and report.html.

    Exit codes: 0 all runs finished, 2 invalid input, 3 a run diverged
    (its status and time are in runs.csv), 130 interrupted (finished runs kept).
    """
    from shoal.io.outputs import write_csv, write_resolved_scenario, write_timeseries
    from shoal.scenarios.loader import load_scenario
    from shoal.sim.kernel_cache import cold_start_notice
    from shoal.study.runner import RunOutcome, all_runs, run_built
    from shoal.study.tables import METRICS_COLUMNS, metrics_rows, run_rows, team_table

    try:
        loaded = load_scenario(scenario)
        if set_:
            loaded = _with_set(loaded, set_)
        runs = all_runs(loaded)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    out_dir = out if out is not None else default_out(loaded.name)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise fail(f"cannot create output directory {out_dir}: {exc.strerror}") from None
    write_resolved_scenario(out_dir / "scenario.toml", _resolved(loaded))
    console = _console()
    outcomes: list[RunOutcome] = []
    run_cols = ("case", "scheme", "label", "status", "t_diverged", "message", "wall_s")

    def save() -> None:
        write_csv(out_dir / "metrics.csv", metrics_rows(outcomes), METRICS_COLUMNS)
        write_csv(out_dir / "runs.csv", run_rows(outcomes), run_cols)

    if notice := cold_start_notice(runs):
        console.print(notice, markup=False)
    interrupted = False
    bar = progress(console, quiet)
    try:
        with bar:
            task = bar.add_task(f"{loaded.name}", total=len(runs))
            for k, run in enumerate(runs):
                name = f"case {run.case} · {run.label}" if run.case else run.label
                bar.update(task, description=f"{loaded.name}: {name}")

                def advance(f: float, k: int = k) -> None:
                    bar.update(task, completed=k + f)

                outcomes.append(run_built(run, advance))
                bar.update(task, completed=k + 1)
                save()
    except KeyboardInterrupt:
        interrupted = True
    save()
    if outcomes:
        write_timeseries(out_dir / "timeseries.nc", outcomes)
    if figures and outcomes and not interrupted:
        from shoal.plots.figures import plot_case

        for case in dict.fromkeys(o.case for o in outcomes):
            group = [o for o in outcomes if o.case == case]
            plot_case(group, runs[0].metrics, out_dir / "figures", case)
    wrote_report = report and bool(outcomes) and not interrupted
    if wrote_report:
        from shoal.report.writer import write_report

        write_report(out_dir)
    _print_summary(console, loaded.name, outcomes, team_table(outcomes))
    extras = (", figures/" if figures and not interrupted else "") + (", report.html" if wrote_report else "")
    console.print(f"\nwrote [bold]{out_dir}[/]: metrics.csv, runs.csv, timeseries.nc, scenario.toml" + extras)
    if interrupted:
        console.print(f"[yellow]interrupted:[/] {len(outcomes)} of {len(runs)} runs finished and were saved")
        raise typer.Exit(EXIT_INTERRUPTED)
    if any(not o.ok for o in outcomes):
        raise typer.Exit(EXIT_DIVERGED)


def _with_set(loaded: Any, options: list[str]) -> Any:
    """``--set key=value`` options applied as ``shoal sweep --grid`` applies a grid point (shoal.api)."""
    from shoal.api import set_options
    from shoal.study.sweep import set_values

    changed, notes = set_values(loaded.raw, loaded.source, set_options(options), option="--set")
    for note in notes:
        _console().print(f"note: {note}", markup=False, highlight=False)
    return changed


def _resolved(loaded: Any) -> dict[str, Any]:
    data = loaded.spec.model_dump(mode="json")
    data["cases"] = [c.model_dump(mode="json") for c in _case_entries(loaded.raw)]
    if not data["cases"]:
        data.pop("cases")
    return data


def _case_entries(raw: dict[str, Any]) -> list[Any]:
    from shoal.scenarios.schema import CaseEntry

    return [CaseEntry.model_validate(c) for c in raw.get("cases", [])]


def _print_summary(console: Console, name: str, outcomes: list[Any], team: list[dict[str, Any]]) -> None:
    table = Table(title=f"{name}: team RMS over agents and dofs (per-agent values in metrics.csv)")
    for col in ("case", "scheme", "status", "settling time (s)", "steady-state error", "max error", "max |control effort|"):
        table.add_column(col, justify="right" if col not in ("case", "scheme", "status") else "left")
    by_key = {(r["case"], r["scheme"]): r for r in team}
    for o in outcomes:
        r = by_key.get((o.case, o.scheme))
        status = "ok" if o.ok else f"[red]{o.result.status} at t={o.result.t_diverged:.2f} s[/]"
        if r is None:
            table.add_row(o.case, o.label, status, "—", "—", "—", "—")
        else:
            table.add_row(
                o.case,
                o.label,
                status,
                fmt(r["settling_time"]),
                fmt(r["steady_state_error"]),
                fmt(r["max_error"]),
                fmt(r["max_abs_control_effort"]),
            )
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    app.command("run")(run_cmd)
