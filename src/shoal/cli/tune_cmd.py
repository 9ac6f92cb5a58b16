"""``shoal tune``: controller gains by batched optimisation over scenario sets, with a held-out check."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from shoal.cli.common import EXIT_DIVERGED, EXIT_INTERRUPTED, QuietOption, SetOption, add_command, esc, fail, stdout_console
from shoal.errors import ShoalError


def tune_cmd(
    scenarios: Annotated[list[str], typer.Argument(help="Scenario .toml files or bundled names (the scenario set)")],
    param: Annotated[
        list[str] | None,
        typer.Option("--param", "-p", help="KEY=LO:HI[:log], a numeric dotted key; schemes.ID.KEY for one scheme. Repeatable."),
    ] = None,
    objective: Annotated[
        list[str] | None,
        typer.Option(
            "--objective",
            help=(
                "[W*]METRIC[.COMPONENT] [+ ...][@mean|@worst|@cvar0.9]; repeat for a Pareto front (NSGA-II). "
                "Metrics: steady_state_error, max_error, settling_time, max_abs_control_effort (effort), "
                "max_error_after_fault, recovery_time, max_abs_control_effort_after_fault, saturation (share of the run "
                "past fault_model.limits); components: position (m), "
                "heading (rad), x, y, psi. Default: steady_state_error.position + 0.00001*max_abs_control_effort.position "
                "(the team steady-state position error of every scheme, m, plus 0.00001 m per unit of effort, 10 kN adds 0.1 m)"
            ),
        ),
    ] = None,
    aggregate: Annotated[
        str, typer.Option("--aggregate", help="Over the draws of each scheme: mean, worst or cvar0.9 (mean of the worst 10 %)")
    ] = "mean",
    bound: Annotated[
        list[str] | None,
        typer.Option("--bound", help="METRIC.COMPONENT<=LIMIT (or >=) in every run, else infeasible. Repeatable."),
    ] = None,
    method: Annotated[
        str, typer.Option("--method", help="auto (cma for one objective, nsga2 for several), cma, de, nsga2")
    ] = "auto",
    population: Annotated[int, typer.Option("--population", help="Candidates per generation")] = 8,
    generations: Annotated[int, typer.Option("--generations", help="Generations")] = 6,
    draws: Annotated[int, typer.Option("--draws", help="Tuning draws of each scenario ([monte_carlo] section)")] = 3,
    held_out: Annotated[int, typer.Option("--held-out", help="Held-out draws of each scenario (never seen by the search)")] = 3,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the draws and of the search")] = 0,
    schemes: Annotated[str, typer.Option("--schemes", help="Only these scheme ids (comma-separated; default all)")] = "",
    overlay: Annotated[
        list[str] | None, typer.Option("--overlay", help="Overlay merged into every scenario first (file or overlays/NAME)")
    ] = None,
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory (rerun the same command to resume)")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace another tune stored in --out")] = False,
    threads: Annotated[int | None, typer.Option("--threads", help="numba threads of the batched engine")] = None,
    quiet: QuietOption = False,
) -> None:
    """Tune scenario keys (controller gains) by batched optimisation over a set of scenario draws.

    Example: shoal tune thesis/4.3.2 -p controller.lambda1=0.5:4 -p controller.lambda2=0.5:6 --out runs/tune

    Each scenario is drawn --draws + --held-out times from its [monte_carlo]
    section (without one: perturbed initial positions, std 0.5 m, and
    headings, std 0.05 rad); the search sees only the first --draws.  Every
    population runs as one batch (candidates x draws x schemes).  A run that
    diverges, fails or leaves a --bound is infeasible, and so is a candidate
    with any such run.  Writes overlay.toml (the chosen values; include it in
    any scenario), candidates.parquet, comparison.csv (the scenario's values
    against the chosen ones on the tuning and the held-out draws),
    report.md/html with the convergence (and Pareto) figures, and
    heldout/*.toml with replay.txt (shoal run command lines).  Exit codes:
    0 done, 2 invalid input, 3 no candidate feasible, 130 interrupted (rerun
    the same command to resume).
    """
    from shoal.study.tune import (
        DEFAULT_OBJECTIVE,
        NoFeasibleError,
        load_tune_sources,
        make_problem,
        parse_bound,
        parse_objective,
        parse_range,
    )
    from shoal.study.tune_outputs import check_or_start, flush_runs, write_outputs
    from shoal.study.tune_search import pick_method, search

    if out is None:
        raise fail("give the output directory with --out DIR (run the same command again to resume)")
    t0 = time.perf_counter()
    try:
        params = [parse_range(p) for p in param or []]
        objectives = [parse_objective(o, aggregate) for o in objective or [DEFAULT_OBJECTIVE]]
        bounds = [parse_bound(b) for b in bound or []]
        kind = pick_method(method, len(objectives))
        if kind == "nsga2":
            _require_pymoo()
        sources, defaulted = load_tune_sources(scenarios, overlay or [], set_ or [], schemes)
        problem = make_problem(
            sources, params, objectives, bounds, draws=draws, held_out=held_out, seed=seed, defaulted=defaulted, n_threads=threads
        )
        if population < 2 or generations < 1:
            raise fail(f"--population must be >= 2 and --generations >= 1, got {population} and {generations}")
        stored = check_or_start(out, problem, force)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    except OSError as exc:
        raise fail(f"cannot write --out {out}: {exc.strerror or exc}") from None
    console = stdout_console(highlight=False)
    n_runs = sum(len(problem._pairs_of(s.scenario)) for s in problem.split("tune"))
    if not quiet:
        console.print(
            f"tune {len(params)} key(s) of {', '.join(sources)} with {kind}: {population} candidates x {generations} "
            f"generations, {n_runs} runs per candidate ({draws} draws x cases x schemes); {held_out} held-out draws"
            + (f"; {stored} stored runs read back" if stored else ""),
            markup=False,
        )
        for name in defaulted:
            console.print(f"note: {name} has no [monte_carlo] section; drawing perturbed initial states", markup=False)

    def on_progress(gen: int, total: int, best: tuple[float, ...] | None, msg: str) -> None:
        if not quiet:
            b = f", best {best[0]:.4g}" if best else ""
            console.print(f"generation {gen}/{total}: {msg}{b} ({time.perf_counter() - t0:.1f} s)", markup=False)

    try:
        result = search(
            problem,
            method=kind,
            population=population,
            generations=generations,
            seed=seed,
            progress=on_progress,
            after_generation=lambda _loop: flush_runs(out, problem),
        )
        title = " ".join(scenarios)
        info = write_outputs(out, problem, result, title, time.perf_counter() - t0)
    except KeyboardInterrupt:
        try:
            flush_runs(out, problem)
        except OSError:
            pass
        console.print(f"interrupted: the runs so far are in {esc(out)}/runs; run the same command again to resume")
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except NoFeasibleError as exc:
        flush_runs(out, problem)
        raise fail(str(exc), code=EXIT_DIVERGED) from None
    except ShoalError as exc:
        raise fail(str(exc)) from None
    _print_result(console, problem, result, info, time.perf_counter() - t0, out)
    if result.unsolved:
        raise fail(
            f"no feasible candidate for the scheme(s) {', '.join(result.unsolved)} (their own values are kept in "
            "overlay.toml); narrow or move their ranges (--param schemes.ID.KEY=LO:HI)",
            code=EXIT_DIVERGED,
        )


def _require_pymoo() -> None:
    from shoal.cli.common import require_extra

    require_extra("tune", ("pymoo",), "several --objective (a Pareto front with NSGA-II)")


def _print_result(console: object, problem: object, result: object, info: dict[str, object], wall: float, out: Path) -> None:
    from rich.console import Console

    from shoal.cli.output import Column, TableData, emit
    from shoal.study.tune import TuneProblem
    from shoal.study.tune_search import SearchResult

    assert isinstance(console, Console) and isinstance(problem, TuneProblem) and isinstance(result, SearchResult)
    rows = [r for r in info["comparison"] if str(r["metric"]).startswith("objective")]  # type: ignore[attr-defined]
    table = TableData(
        "tune",
        "Objective: the scenario's values against the chosen ones",
        [
            Column("set", "set"),
            Column("scheme", "scheme"),
            Column("metric", "objective"),
            Column("scenario_values", "scenario's values", numeric=True),
            Column("chosen", "chosen", numeric=True),
            Column("feasible_runs_scenario_values", "feasible runs (scenario's values)"),
            Column("feasible_runs_chosen", "feasible runs (chosen)"),
        ],
        rows,
    )
    emit(console, [table], "rich")
    for k, v in result.chosen.values.items():
        console.print(f"  {k} = {v:.6g} (scenario: {problem.baseline[k]:.6g})", markup=False)
    console.print(
        f"{len(result.candidates)} candidates in {result.generations} generations, {wall:.1f} s; "
        f"wrote {out}: overlay.toml, candidates.parquet, comparison.csv, report.md, report.html, replay.txt",
        markup=False,
    )


def register(app: typer.Typer) -> None:
    """Add the ``tune`` command to ``app``."""
    add_command(app, "tune", tune_cmd)
