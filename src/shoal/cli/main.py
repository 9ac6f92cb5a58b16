"""``shoal`` command line: list, run, check."""

from __future__ import annotations

import datetime as _dt
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from shoal import __version__
from shoal.cli.report_cmd import register as register_report
from shoal.cli.sweep_cmd import register as register_sweep
from shoal.errors import ShoalError

app = typer.Typer(
    name="shoal",
    help="Cooperative control and fault recovery of fleets of heterogeneous AUVs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130


def _console() -> Console:
    return Console(stderr=False, highlight=False)


def _fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    Console(stderr=True, highlight=False).print(f"[bold red]error:[/] {message}", soft_wrap=True)
    return typer.Exit(code)


def _version(value: bool) -> None:
    if value:
        print(f"shoal {__version__}")
        raise typer.Exit(0)


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")] = False,
) -> None:
    """Simulate, compare and check cooperative AUV control schemes."""


@app.command("list")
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
        table.add_row(name, str(len(s.cases)), ", ".join(e.id for e in s.spec.schemes), s.spec.scenario.description)
    _console().print(table)


def _progress(console: Console, quiet: bool) -> Progress:
    """The progress bar of long commands: description, bar, count, elapsed and remaining time."""
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet,
        transient=True,
    )


def _default_out(name: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{name.replace('/', '-')}-{stamp}"


def _fmt(x: float) -> str:
    if x != x:  # NaN
        return "—"
    if x == 0:
        return "0"
    if abs(x) < 1e-2 or abs(x) >= 1e4:
        return f"{x:.3e}"
    return f"{x:.4g}"


@app.command("run")
def run_cmd(
    scenario: Annotated[str, typer.Argument(help="A scenario .toml file or a bundled name such as thesis/3.7.2")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory (default runs/<name>-<timestamp>)")] = None,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Write figures/*.png")] = True,
    report: Annotated[bool, typer.Option("--report/--no-report", help="Write report.html (self-contained, offline)")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar")] = False,
) -> None:
    """Run every case and scheme of SCENARIO and write metrics, time series, figures and report.html.

    Exit codes: 0 all runs finished, 2 invalid input, 3 a run diverged
    (its status and time are in runs.csv), 130 interrupted (finished runs kept).
    """
    from shoal.io.outputs import write_csv, write_resolved_scenario, write_timeseries
    from shoal.scenarios.loader import load_scenario
    from shoal.study.runner import RunOutcome, all_runs, run_built
    from shoal.study.tables import METRICS_COLUMNS, metrics_rows, run_rows, team_table

    try:
        loaded = load_scenario(scenario)
        runs = all_runs(loaded)
    except ShoalError as exc:
        raise _fail(str(exc)) from None
    out_dir = out if out is not None else _default_out(loaded.name)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _fail(f"cannot create output directory {out_dir}: {exc.strerror}") from None
    write_resolved_scenario(out_dir / "scenario.toml", _resolved(loaded))
    console = _console()
    outcomes: list[RunOutcome] = []
    run_cols = ("case", "scheme", "label", "status", "t_diverged", "message", "wall_s")

    def save() -> None:
        write_csv(out_dir / "metrics.csv", metrics_rows(outcomes), METRICS_COLUMNS)
        write_csv(out_dir / "runs.csv", run_rows(outcomes), run_cols)

    interrupted = False
    progress = _progress(console, quiet)
    try:
        with progress:
            task = progress.add_task(f"{loaded.name}", total=len(runs))
            for k, run in enumerate(runs):
                name = f"case {run.case} · {run.label}" if run.case else run.label
                progress.update(task, description=f"{loaded.name}: {name}")

                def advance(f: float, k: int = k) -> None:
                    progress.update(task, completed=k + f)

                outcomes.append(run_built(run, advance))
                progress.update(task, completed=k + 1)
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
                _fmt(r["settling_time"]),
                _fmt(r["steady_state_error"]),
                _fmt(r["max_error"]),
                _fmt(r["max_abs_control_effort"]),
            )
    console.print(table)


@app.command("tolerance")
def tolerance_cmd(
    scenario: Annotated[str, typer.Argument(help="A fault scenario file or bundled name, e.g. thesis/4.3.3.2")],
    vary: Annotated[str, typer.Option("--vary", help="detection_delay | severity_error | isolation")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory")] = None,
    case: Annotated[str | None, typer.Option("--case", help="Scenario case label (default: the first)")] = None,
    severities: Annotated[str, typer.Option("--severities", help="detection_delay: severities to test")] = "0.8,0.85,0.9,0.95",
    max_delay: Annotated[float, typer.Option("--max-delay", help="Largest delay searched (s)")] = 20.0,
    band: Annotated[float, typer.Option("--band", help="Recovered: |error| below this at the end (m, rad)")] = 0.5,
    within: Annotated[float, typer.Option("--within", help="... from t_c + this many seconds (s)")] = 30.0,
    refine: Annotated[str, typer.Option("--refine", help="half_dt (rk4 at dt and dt/2) or adaptive (DOP853)")] = "half_dt",
    dt: Annotated[float | None, typer.Option("--dt", help="Integration step to search at (default: the scenario's)")] = None,
) -> None:
    """Search the tolerance boundary of a fault-tolerant scheme (Table 4.18, 4.3.3.3, 4.3.3.4).

    Writes tolerance.csv, tolerance.md and tolerance.png; every boundary is
    computed at dt and dt/2 (or with the adaptive solver) to show whether it
    depends on the integration.
    """
    from shoal.io.outputs import write_csv
    from shoal.scenarios.loader import load_scenario
    from shoal.study.tolerance import RecoveryCriterion, analyse, boundaries_markdown

    if vary not in ("detection_delay", "severity_error", "isolation"):
        raise _fail(f"--vary must be detection_delay, severity_error or isolation, got {vary!r}")
    if refine not in ("half_dt", "adaptive"):
        raise _fail(f"--refine must be half_dt or adaptive, got {refine!r}")
    try:
        sev = [float(x) for x in severities.split(",") if x.strip()]
    except ValueError:
        raise _fail(f"--severities must be comma-separated numbers, got {severities!r}") from None
    if any(not 0 <= s < 1 for s in sev):
        raise _fail("--severities must lie in [0, 1)")
    try:
        loaded = load_scenario(scenario)
    except ShoalError as exc:
        raise _fail(str(exc)) from None
    crit = RecoveryCriterion(band=band, settle_within=within)
    raw = loaded.raw
    if dt is not None:
        if not dt > 0:
            raise _fail(f"--dt must be positive, got {dt}")
        raw = {**raw, "simulation": {**raw.get("simulation", {}), "dt": dt}}
    out_dir = out if out is not None else _default_out(loaded.name + "-tolerance")
    out_dir.mkdir(parents=True, exist_ok=True)
    console = _console()
    try:
        with console.status("searching ...") as status:
            rows = analyse(
                raw,
                vary,  # type: ignore[arg-type]
                case=case,
                criterion=crit,
                severities=sev,
                max_delay=max_delay,
                refine=refine,  # type: ignore[arg-type]
                progress=lambda msg: status.update(msg),
            )
    except (ShoalError, ValueError) as exc:
        raise _fail(str(exc)) from None
    cols = ("analysis", "parameter", "condition", "dt", "boundary", "recovered_at_boundary", "runs", "note")
    write_csv(out_dir / "tolerance.csv", [r.__dict__ for r in rows], cols)
    md = boundaries_markdown(rows, crit)
    (out_dir / "tolerance.md").write_text(f"# Tolerance analysis: {loaded.name} ({vary})\n\n" + md, encoding="utf-8")
    from shoal.plots.figures import plot_tolerance

    plot_tolerance(rows, out_dir / "tolerance.png", f"{loaded.name}: {vary}")
    console.print(md)
    console.print(f"wrote [bold]{out_dir}[/]: tolerance.csv, tolerance.md, tolerance.png")


@app.command("reproduce")
def reproduce_cmd(
    sections: Annotated[
        list[str] | None, typer.Argument(help="Thesis sections, e.g. 3.7.2 4.3.2 (default: all with tables)")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory")] = None,
    figures: Annotated[
        bool, typer.Option("--figures/--no-figures", help="Redraw the thesis figures (figures/figure-N.png)")
    ] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar")] = False,
) -> None:
    """Run the thesis experiments and compare every published number with shoal's.

    Writes comparison.csv (table,row,column,thesis,shoal,rel_diff,status,note),
    summary.csv and REPRODUCTION.md.
    """
    from shoal.io.outputs import write_csv
    from shoal.reproduce.claims import check_claims
    from shoal.reproduce.compare import compare_scenario, load_thesis_tables, summarize
    from shoal.reproduce.report import reproduction_markdown
    from shoal.scenarios.loader import bundled_names, load_scenario
    from shoal.study.runner import all_runs, run_built

    values = load_thesis_tables()
    # every bundled thesis experiment (so every thesis figure with data is redrawn), not the -literal variants
    scenarios = sorted(n for n in bundled_names() if n.startswith("thesis/") and not n.endswith("-literal"))
    if sections:
        wanted = {f"thesis/{s.removeprefix('thesis/')}" for s in sections}
        unknown = sorted(w for w in wanted if w not in bundled_names())
        if unknown:
            raise _fail(f"unknown section(s) {', '.join(unknown)}; bundled thesis scenarios are listed by `shoal list`")
        scenarios = sorted(wanted)
    out_dir = out if out is not None else _default_out("reproduce")
    out_dir.mkdir(parents=True, exist_ok=True)
    console = _console()
    rows = []
    claims = []
    progress = _progress(console, quiet)
    outcomes_by: dict[str, list[Any]] = {}
    with progress:
        runs_by = {name: all_runs(load_scenario(name)) for name in scenarios}
        task = progress.add_task("reproduce", total=sum(len(r) for r in runs_by.values()))
        for name, runs in runs_by.items():
            outcomes = []
            for run in runs:
                progress.update(task, description=f"{name} case {run.case} {run.scheme}".strip())
                outcomes.append(run_built(run))
                progress.advance(task)
            outcomes_by[name] = outcomes
            rows.extend(compare_scenario([v for v in values if v.scenario == name], outcomes))
            claims.extend(check_claims(name, outcomes))
    cols = ("table", "row", "column", "thesis", "shoal", "rel_diff", "status", "note")
    write_csv(out_dir / "comparison.csv", [r.__dict__ for r in rows], cols)
    summary = summarize(rows)
    write_csv(
        out_dir / "summary.csv",
        summary,
        ("table", "metric", "numbers", "match", "differs", "not_comparable", "median_abs_rel_diff"),
    )
    table_sections = {v.table: v.scenario.removeprefix("thesis/") for v in values}
    (out_dir / "REPRODUCTION.md").write_text(reproduction_markdown(rows, summary, claims, table_sections), encoding="utf-8")
    if figures:
        from shoal.report.thesis_figures import render_thesis_figures

        figs = render_thesis_figures(outcomes_by, out_dir / "figures")
        console.print(f"{len(figs)} thesis figures in {out_dir / 'figures'}")
    table = Table(title="Reproduction of the thesis tables (see REPRODUCTION.md)")
    for c in ("table", "metric", "numbers", "match", "differs", "n/c", "median |rel diff|"):
        table.add_column(c, justify="right" if c not in ("table", "metric") else "left")
    for srow in summary:
        table.add_row(
            str(srow["table"]),
            str(srow["metric"]),
            str(srow["numbers"]),
            str(srow["match"]),
            str(srow["differs"]),
            str(srow["not_comparable"]),
            f"{srow['median_abs_rel_diff']:.1%}",
        )
    console.print(table)
    n_match = sum(r.status == "match" for r in rows)
    n_hold = sum(c.holds is True for c in claims)
    console.print(f"{n_match} of {len(rows)} published numbers match; {n_hold} of {len(claims)} qualitative claims hold")
    console.print(f"wrote [bold]{out_dir}[/]")


@app.command("check")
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
        table.add_row(r.subject, r.check, "[green]pass[/]" if r.passed else "[red]FAIL[/]", r.detail)
    console = _console()
    console.print(table)
    failed = [r for r in results if not r.passed]
    console.print(f"{len(results) - len(failed)} passed, {len(failed)} failed")
    if failed:
        raise typer.Exit(1)


register_sweep(app)
register_report(app)


def run() -> None:
    """Console-script entry point; turns stray shoal errors into exit code 2."""
    try:
        app()
    except ShoalError as exc:  # pragma: no cover - commands catch their own
        Console(stderr=True).print(f"[bold red]error:[/] {exc}")
        sys.exit(EXIT_INPUT)


if __name__ == "__main__":  # pragma: no cover
    run()
