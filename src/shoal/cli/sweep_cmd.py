"""``shoal sweep``: parameter grids and Monte-Carlo studies into a resumable Parquet store.

Registered on the main app by ``register(app)``.
"""

from __future__ import annotations

import math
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

from shoal.errors import ShoalError

EXIT_INPUT = 2
EXIT_FAILED = 3
EXIT_INTERRUPTED = 130


def _fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    Console(stderr=True, highlight=False).print(Text("error: ", style="bold red") + Text(message), soft_wrap=True)
    return typer.Exit(code)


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
    from shoal.study.store import SweepStore
    from shoal.study.sweep import summary_tables

    st = SweepStore.open(store)
    groups, stats, status = summary_tables(st)
    m = st.manifest
    mc = m.get("monte_carlo")
    n_done = len(st.finished_run_ids())
    console.print(
        f"[bold]{m['scenario']['name']}[/]: {n_done} of {m['n_runs']} runs finished"
        + (f"; Monte-Carlo N={mc['n']} seed={mc['seed']}" if mc else "")
        + (f"; grid {', '.join(f'{k} ({len(v)})' for k, v in m['grid'].items())}" if m.get("grid") else "")
    )
    show = [g for g in groups if not (g == "case" and set(stats.get("case", [])) <= {""})]
    if len(status):
        t = Table(title="run status per group (one per run, case and scheme)")
        cols = [c for c in status.columns if c not in groups]
        for c in [*show, *cols]:
            t.add_column(str(c), justify="left" if c in show else "right")
        for _, row in status.iterrows():
            t.add_row(*[_fmt(row[c]) for c in show], *[str(int(row[c])) for c in cols])
        console.print(t)
    for metric in dict.fromkeys(stats["metric"]):
        part = stats[stats["metric"] == metric]
        t = Table(title=f"{metric}: team RMS over agents and dofs, statistics over runs (worst = max)")
        for c in [*show, "n", "mean", "std", "worst", "worst run"]:
            t.add_column(c, justify="left" if c in show else "right")
        nan = int(part["nan"].sum())
        for _, row in part.iterrows():
            t.add_row(
                *[_fmt(row[c]) for c in show],
                str(int(row["n"])) + (f" (+{int(row['nan'])} NaN)" if row["nan"] else ""),
                _fmt(row["mean"]),
                _fmt(row["std"]),
                _fmt(row["worst"]),
                _fmt(row["worst_run"]),
            )
        if nan:
            t.caption = "NaN: the metric is undefined for that run (e.g. the error never settles)"
        console.print(t)
    console.print(f"per-agent rows: [bold]{store}/results/*.parquet[/]; runs: [bold]{store}/runs/*.parquet[/]", soft_wrap=True)


def sweep_cmd(
    scenario: Annotated[str | None, typer.Argument(help="A scenario .toml file or a bundled name")] = None,
    grid: Annotated[
        list[str] | None, typer.Option("--grid", "-g", help="key=v1,v2,... (TOML values); repeat for a cartesian product")
    ] = None,
    monte_carlo: Annotated[int, typer.Option("--monte-carlo", help="N draws from the scenario's [monte_carlo] section")] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Root seed of the Monte-Carlo draws")] = 0,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Store directory (resumed when it exists)")] = None,
    workers: Annotated[int, typer.Option("--workers", "-j", help="Local worker processes")] = 2,
    cluster: Annotated[str | None, typer.Option("--cluster", help="Dask scheduler address, e.g. tcp://host:8786")] = None,
    chunk_size: Annotated[int, typer.Option("--chunk-size", help="Runs per Parquet part")] = 10,
    summary: Annotated[Path | None, typer.Option("--summary", help="Print the tables of an existing STORE and exit")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar")] = False,
) -> None:
    """Sweep scenario keys over a grid and/or Monte-Carlo draws; results go to a resumable Parquet store.

    Every run is the whole scenario (all cases and schemes) with the grid
    point's and draw's values set.  Running the same command again resumes
    the store.  Exit codes: 0 every run ok, 2 invalid input, 3 some runs
    diverged or raised (recorded in runs/), 130 interrupted (finished runs kept).
    """
    from shoal.scenarios.loader import load_scenario
    from shoal.sim.kernel_cache import cold_start_notice
    from shoal.study.runner import all_runs
    from shoal.study.store import StoreError
    from shoal.study.sweep import plan_sweep, run_sweep

    console = Console(highlight=False)
    if summary is not None:
        if scenario is not None or grid or monte_carlo or out is not None:
            raise _fail("--summary STORE prints an existing store and takes no scenario, --grid, --monte-carlo or --out")
        try:
            print_summary(console, summary)
        except ShoalError as exc:
            raise _fail(str(exc)) from None
        return
    if scenario is None:
        raise _fail("give a SCENARIO (a .toml file or a bundled name) to sweep, or --summary STORE to print a store")
    if out is None:
        raise _fail("give the store directory with --out STORE (run the same command again to resume it)")
    if not grid and not monte_carlo:
        raise _fail("nothing to sweep: give --grid key=v1,v2,... and/or --monte-carlo N")
    try:
        loaded = load_scenario(scenario)
        plan = plan_sweep(loaded.raw, loaded.source, grid or [], monte_carlo, seed)
    except ShoalError as exc:
        raise _fail(str(exc)) from None
    for note in plan.notes:
        console.print(f"[dim]note: {note}[/]")
    if notice := cold_start_notice(all_runs(loaded)):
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
    task_id = progress.add_task(f"sweep {plan.name}", total=len(plan.tasks))
    failed_now = 0

    def on_progress(done: int, total: int, rec: Any) -> None:
        nonlocal failed_now
        if rec is None:
            progress.reset(task_id, total=total, completed=done)
            return
        failed_now += sum(s != "ok" for s in rec.statuses)
        desc = f"sweep {plan.name}" + (f" [red]({failed_now} failed)[/]" if failed_now else "")
        progress.update(task_id, completed=done, description=desc)

    try:
        with progress:
            report = run_sweep(plan, out, workers=workers, cluster=cluster, chunk_size=chunk_size, progress=on_progress)
    except KeyboardInterrupt:
        console.print(f"[yellow]interrupted:[/] finished runs are in {out}; run the same command again to resume")
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except (StoreError, ShoalError) as exc:
        raise _fail(str(exc)) from None
    counts = ", ".join(f"{v} {k}" for k, v in sorted(report.status_counts.items()))
    console.print(
        f"{report.n_runs} runs ({report.skipped} already in the store, {report.executed} run now); "
        f"per case and scheme: {counts or 'none'}"
    )
    console.print(f"wrote [bold]{out}[/] (manifest.json, results/, runs/); tables: shoal sweep --summary {out}", soft_wrap=True)
    if report.lost:
        console.print(
            f"[yellow]{len(report.lost)} run(s) could not be executed[/] (first: run {report.lost[0][0]}: "
            f"{report.lost[0][1]}); run the same command again to retry them"
        )
        raise typer.Exit(EXIT_FAILED)
    if report.n_failed:
        raise typer.Exit(EXIT_FAILED)


def register(app: typer.Typer) -> None:
    """Add the ``sweep`` command to ``app``."""
    app.command("sweep")(sweep_cmd)
