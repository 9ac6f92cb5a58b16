"""``shoal sweep``: parameter grids and Monte-Carlo studies into a resumable Parquet store.

Registered on the main app by ``register(app)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from shoal.cli.common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    QuietOption,
    add_command,
    esc,
    fail,
    stdout_console,
    writable_dir,
    write_failed,
)
from shoal.cli.common import progress as run_progress
from shoal.errors import ShoalError


class _RateColumn(ProgressColumn):
    """Runs per second (or seconds per run when slower than one a second)."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        if not speed:
            return Text("-- runs/s", style="progress.data.speed")
        if speed >= 1:
            return Text(f"{speed:.2f} runs/s", style="progress.data.speed")
        return Text(f"{1 / speed:.1f} s/run", style="progress.data.speed")


def _fmt(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        if math.isnan(x):
            return "—"
        if x == 0:
            return "0"
        if abs(x) < 1e-2 or abs(x) >= 1e4:
            return f"{x:.3e}"
        return f"{x:.4g}"
    return str(x)


def print_summary(console: Console, store: Path) -> None:
    """Aggregated tables of a store: mean, std and worst case per metric, per swept parameters and scheme."""
    from shoal.report.sweep import scheme_labels
    from shoal.study.store import SweepStore
    from shoal.study.sweep import summary_tables

    st = SweepStore.open(store)
    groups, stats, status = summary_tables(st)
    m = st.manifest
    labels = scheme_labels(m)

    def cell(row: Any, c: str) -> str:
        return labels.get(str(row[c]), str(row[c])) if c == "scheme" else _fmt(row[c])

    mc = m.get("monte_carlo")
    n_done = len(st.finished_run_ids())
    console.print(
        f"[bold]{esc(m['scenario']['name'])}[/]: {n_done} of {m['n_runs']} runs finished"
        + (f"; Monte-Carlo N={mc['n']} seed={mc['seed']}" if mc else "")
        + (esc(f"; grid {', '.join(f'{k} ({len(v)})' for k, v in m['grid'].items())}") if m.get("grid") else "")
    )
    show = [g for g in groups if not (g == "case" and set(stats.get("case", [])) <= {""})]
    if len(status):
        t = Table(title="run status per group (one per run, case and scheme)")
        cols = [c for c in status.columns if c not in groups]
        for c in [*show, *cols]:
            t.add_column(esc(c), justify="left" if c in show else "right", min_width=len(str(c)))
        for _, row in status.iterrows():
            t.add_row(*[esc(cell(row, c)) for c in show], *[str(int(row[c])) for c in cols])
        console.print(t)
    for metric, dofs in dict.fromkeys(zip(stats["metric"], stats["dofs"], strict=True)):
        part = stats[(stats["metric"] == metric) & (stats["dofs"] == dofs)]
        unit = str(part["unit"].iloc[0])
        t = Table(
            title=f"{esc(metric)} ({esc(dofs)}; {esc(unit)}): team RMS over agents and {esc(dofs)}, "
            "statistics over runs (worst = max)"
        )
        for c in [*show, "n", f"mean ({unit})", f"std ({unit})", f"worst ({unit})", "worst run"]:
            t.add_column(esc(c), justify="left" if c in show else "right", min_width=len(c) if c in show else None)
        nan = int(part["nan"].sum())
        for _, row in part.iterrows():
            t.add_row(
                *[esc(cell(row, c)) for c in show],
                str(int(row["n"])) + (f" (+{int(row['nan'])} NaN)" if row["nan"] else ""),
                _fmt(row["mean"]),
                _fmt(row["std"]),
                _fmt(row["worst"]),
                esc(_fmt(row["worst_run"])),
            )
        if nan:
            t.caption = "NaN: the metric is undefined for that run (e.g. the error never settles)"
        console.print(t)
    console.print(
        f"per-agent rows: [bold]{esc(store)}/results/*.parquet[/]; runs: [bold]{esc(store)}/runs/*.parquet[/]", soft_wrap=True
    )


def sweep_cmd(
    scenario: Annotated[str | None, typer.Argument(help="A scenario .toml file or a bundled name")] = None,
    grid: Annotated[
        list[str] | None, typer.Option("--grid", "-g", help="key=v1,v2,... (TOML values); repeat for a cartesian product")
    ] = None,
    monte_carlo: Annotated[int, typer.Option("--monte-carlo", help="N draws from the scenario's [monte_carlo] section")] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Root seed of the Monte-Carlo draws")] = 0,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Store directory (resumed when it exists)")] = None,
    workers: Annotated[
        int,
        typer.Option("--workers", "-j", help="Local processes (1: this process, the batched engine's threads use every core)"),
    ] = 1,
    cluster: Annotated[str | None, typer.Option("--cluster", help="Dask scheduler address, e.g. tcp://host:8786")] = None,
    chunk_size: Annotated[
        int | None,
        typer.Option(
            "--chunk-size", help="Runs simulated together and committed as one Parquet part (default: ~128 simulations)"
        ),
    ] = None,
    summary: Annotated[Path | None, typer.Option("--summary", help="Print the tables of an existing STORE and exit")] = None,
    quiet: QuietOption = False,
    plain: Annotated[bool, typer.Option("--plain", help="With --summary: tab-separated tables for scripts")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="With --summary: one JSON object on stdout")] = False,
) -> None:
    """Sweep scenario keys over a grid and/or Monte-Carlo draws; results go to a resumable Parquet store.

    Every run is the whole scenario (all cases and schemes) with the grid
    point's and draw's values set.  Running the same command again resumes
    the store.  Exit codes: 0 every run ok, 2 invalid input, 3 some runs
    diverged or raised (recorded in runs/), 130 interrupted (finished runs kept).
    """
    from shoal.scenarios.loader import load_scenario
    from shoal.scenarios.preflight import check_memory
    from shoal.sim.cold_start import cold_start_notice
    from shoal.study.runner import all_runs
    from shoal.study.sweep import plan_sweep, run_sweep

    console = stdout_console(highlight=False)
    if summary is not None:
        if scenario is not None or grid or monte_carlo or out is not None:
            raise fail("--summary STORE prints an existing store and takes no scenario, --grid, --monte-carlo or --out")
        try:
            if plain or as_json:
                from shoal.cli.output import output_mode
                from shoal.cli.sweep_tables import emit_sweep_summary

                emit_sweep_summary(console, summary, output_mode(plain, as_json))
            else:
                print_summary(console, summary)
        except (ShoalError, ValueError) as exc:
            raise fail(str(exc)) from None
        return
    if plain or as_json:
        raise fail("--plain and --json go with --summary STORE")
    if scenario is None:
        raise fail("give a SCENARIO (a .toml file or a bundled name) to sweep, or --summary STORE to print a store")
    if out is None:
        raise fail("give the store directory with --out STORE (run the same command again to resume it)")
    if not grid and not monte_carlo:
        raise fail("nothing to sweep: give --grid key=v1,v2,... and/or --monte-carlo N")
    from shoal.scenarios.path_names import is_path_scenario_source

    if is_path_scenario_source(scenario):
        if cluster is not None or chunk_size is not None:
            raise fail(
                "a path-following scenario sweeps by --grid and --monte-carlo N (the network's and sensors' seeds) in "
                "local --workers; --cluster and --chunk-size are for formation scenarios"
            )
        _path_sweep(console, scenario, out, (grid or [], monte_carlo, seed), workers, quiet)
        return
    try:
        loaded = load_scenario(scenario)
        plan = plan_sweep(loaded.raw, loaded.source, grid or [], monte_carlo, seed)
        if cluster is None and workers > 1:  # each local worker holds one run's whole scenario at a time
            check_memory(
                [(c.label, c.spec) for c in loaded.cases],
                loaded.source,
                concurrent=min(workers, len(plan.tasks)),
                what="--workers",
            )
    except ShoalError as exc:
        raise fail(str(exc)) from None
    writable_dir(out)
    for note in plan.notes:
        console.print(f"[dim]note: {esc(note)}[/]")
    base = all_runs(loaded)
    # the sweep's batched engine runs every draw compiled: its start-up is shared by all the sweep's runs
    if notice := cold_start_notice(base, shared_by=max(1, len(plan.tasks) * len(base))):
        console.print(notice, markup=False)
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=console,
        disable=quiet,
        transient=True,
    )
    task_id = progress.add_task(esc(f"sweep {plan.name}"), total=len(plan.tasks))
    failed_now = 0

    def on_progress(done: int, total: int, rec: Any) -> None:
        nonlocal failed_now
        if rec is None:
            progress.reset(task_id, total=total, completed=done)
            return
        failed_now += sum(s != "ok" for s in rec.statuses)
        desc = esc(f"sweep {plan.name}") + (f" [red]({failed_now} failed)[/]" if failed_now else "")
        progress.update(task_id, completed=done, description=desc)

    report = _into_store(console, out, progress, "runs",
                         lambda: run_sweep(plan, out, workers=workers, cluster=cluster, chunk_size=chunk_size,
                                           progress=on_progress))  # fmt: skip
    counts = ", ".join(f"{v} {k}" for k, v in sorted(report.status_counts.items()))
    console.print(
        f"{report.n_runs} runs ({report.skipped} already in the store, {report.executed} run now); "
        f"per case and scheme: {counts or 'none'}"
    )
    _wrote(console, out)
    _lost(console, report)
    if report.n_failed:
        raise typer.Exit(EXIT_DIVERGED)


def _into_store(console: Any, out: Path, progress: Progress, what: str, run: Callable[[], Any]) -> Any:
    """``run()`` (a sweep into the store ``out``) under ``progress``; an interrupt, a bad store or a write error
    become the CLI's exits (130, 2, the write failure's) with one line, the finished ``what`` kept."""
    from shoal.study.store import StoreError

    try:
        with progress:
            return run()
    except KeyboardInterrupt:
        console.print(f"[yellow]interrupted:[/] finished {what} are in {esc(out)}; run the same command again to resume")
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except (StoreError, ShoalError) as exc:
        raise fail(str(exc)) from None
    except OSError as exc:
        raise write_failed(exc, "the store") from None


def _lost(console: Any, report: Any) -> None:
    """Name the runs a backend lost (a worker process that died), exit 3: running the command again retries them."""
    if report.lost:
        console.print(
            f"[yellow]{len(report.lost)} run(s) could not be executed[/] (first: run {report.lost[0][0]}: "
            f"{esc(report.lost[0][1])}); run the same command again to retry them"
        )
        raise typer.Exit(EXIT_DIVERGED)


def _wrote(console: Any, out: Path) -> None:
    console.print(
        f"wrote [bold]{esc(out)}[/] (manifest.json, results/, runs/); tables: shoal sweep --summary {esc(out)}", soft_wrap=True
    )


def _path_sweep(console: Any, scenario: str, out: Path, what: tuple[list[str], int, int], workers: int, quiet: bool) -> None:
    """``shoal sweep`` of a path-following scenario into the store ``out``: ``what`` = (the --grid options, the
    Monte-Carlo draws of its random seeds, the root seed)."""
    from shoal.scenarios.path_section import load_path_scenario
    from shoal.study.path_sweep import plan_path_sweep, run_path_sweep

    try:
        grid, monte_carlo, seed = what
        plan = plan_path_sweep(load_path_scenario(scenario), monte_carlo, seed, grid)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    writable_dir(out)
    if plan.keys:
        engine = "numpy" if plan.scenario.resolved_engine == "numpy" else "compiled but for the coordination"
        console.print(f"[dim]note: each draw sets {esc(', '.join(plan.keys))}; runs are {engine}, one after the other "
                      "(--workers N: N at once)[/]")  # fmt: skip
    progress = run_progress(console, quiet)
    task_id = progress.add_task(esc(f"sweep {plan.name}"), total=len(plan.draws))

    def on_progress(done: int, total: int, failed: int) -> None:
        desc = esc(f"sweep {plan.name}") + (f" [red]({failed} failed)[/]" if failed else "")
        progress.update(task_id, completed=done, total=total, description=desc)

    report = _into_store(console, out, progress, "runs", lambda: run_path_sweep(plan, out, workers=workers, progress=on_progress))
    counts = ", ".join(f"{v} {k}" for k, v in sorted(report.status_counts.items()))
    console.print(f"{report.n_runs} runs ({report.skipped} already in the store, {report.executed} run now): {counts or 'none'}")
    _wrote(console, out)
    _lost(console, report)
    if report.n_failed:
        raise typer.Exit(EXIT_DIVERGED)


def register(app: typer.Typer) -> None:
    """Add the ``sweep`` command to ``app``."""
    add_command(app, "sweep", sweep_cmd)
