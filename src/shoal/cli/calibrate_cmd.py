"""``shoal calibrate``: fit unstated constants to published tables, cross-validated, written as an overlay."""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from shoal.cli.common import console as _console
from shoal.cli.common import default_out, fail
from shoal.errors import ShoalError


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:.1%}"


def calibrate_cmd(
    param: Annotated[
        list[str] | None,
        typer.Option(
            "--param",
            "-p",
            help="KEY=LOW:HIGH[:log] (continuous) or KEY=V1,V2,... (discrete); schemes.ID.KEY for one scheme. Repeatable.",
        ),
    ] = None,
    tables: Annotated[str, typer.Option("--tables", "-t", help="Tables to fit: 3.16-3.25, 3.17,4.12 or a chapter (4)")] = "",
    metrics: Annotated[str, typer.Option("--metrics", "-m", help="Only these metrics (comma-separated; default all)")] = "",
    fix: Annotated[list[str] | None, typer.Option("--fix", help="KEY=VALUE held fixed during the fit. Repeatable.")] = None,
    overlay: Annotated[
        list[str] | None, typer.Option("--overlay", help="Overlay merged into every scenario first (file or overlays/NAME)")
    ] = None,
    cv: Annotated[str, typer.Option("--cv", help="scenario (leave one out), tables (k-fold) or none")] = "scenario",
    folds: Annotated[int, typer.Option("--folds", help="k of --cv tables")] = 3,
    targets_file: Annotated[
        Path | None, typer.Option("--targets", help="Published numbers (thesis_tables.csv layout; default: the thesis')")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory (overlay.toml, calibration.csv/.md)")] = None,
    cache: Annotated[Path | None, typer.Option("--cache", help="Point cache (default: OUT/cache); rerun to resume")] = None,
    threads: Annotated[int | None, typer.Option("--threads", help="numba threads of the batched engine")] = None,
    max_iterations: Annotated[int, typer.Option("--max-iterations", help="least-squares evaluations per fit")] = 25,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display")] = False,
) -> None:
    """Fit scenario parameters to published numbers and cross-validate the fit.

    Example: shoal calibrate -t 3.16-3.25 -m steady_state_error
    -p controller.consensus_smoothing=0.2:2:log -p schemes.centralized.controller.consensus_smoothing=0.2:2:log

    Writes overlay.toml (include it in any scenario), calibration.csv (per
    table: numbers, in-sample and out-of-sample match rate and median
    |relative error|) and calibration.md.  Every evaluated point is cached,
    so an interrupted or repeated run continues from the cache.
    """
    from shoal.io.outputs import write_csv
    from shoal.reproduce.compare import compare_scenario, load_thesis_tables, read_tables
    from shoal.study.calibrate import (
        CalibrationError,
        calibrate,
        calibration_markdown,
        expand_values,
        load_sources,
        overlay_toml,
        parse_parameter,
        select_targets,
    )
    from shoal.study.sweep import SweepError, parse_value

    try:
        params = [parse_parameter(p) for p in param or []]
        keys = [p.key for p in params]
        if len(set(keys)) != len(keys):
            raise CalibrationError("--param: a key is given twice")
        fixed: dict[str, Any] = {}
        for f in fix or []:
            k, sep, v = f.partition("=")
            if not sep or not k.strip():
                raise CalibrationError(f"--fix {f!r}: expected KEY=VALUE, e.g. --fix uncertainty.frame=body_force")
            fixed[k.strip()] = parse_value(v.strip(), k.strip())
        if cv not in ("scenario", "tables", "none"):
            raise CalibrationError(f"--cv must be scenario, tables or none, got {cv!r}")
        if targets_file is not None:
            if not targets_file.is_file():
                raise CalibrationError(f"--targets {targets_file}: no such file")
            values = read_tables(targets_file.read_text(encoding="utf-8"), str(targets_file))
        else:
            values = load_thesis_tables()
        targets = select_targets(values, tables, metrics)
        sources = load_sources(sorted({t.scenario for t in targets}), overlay or [])
    except (ShoalError, SweepError) as exc:
        raise fail(str(exc)) from None
    out_dir = out if out is not None else default_out("calibrate")
    out_dir.mkdir(parents=True, exist_ok=True)
    console = _console()
    console.print(
        f"{len(targets)} published numbers of {len({t.table for t in targets})} tables in {len(sources)} scenario(s); "
        f"{len(params)} parameter(s); cross-validation: {cv}"
    )
    try:
        with console.status("calibrating ...", spinner="dots") as status:

            def on_progress(points: int, runs: int, msg: str) -> None:
                if not quiet:
                    status.update(f"calibrating: {points} points evaluated, {runs} runs simulated ({msg})")

            result = calibrate(
                sources,
                targets,
                params,
                partial(compare_scenario, reference=values),
                fixed=fixed,
                cv=cv,  # type: ignore[arg-type]
                folds=folds,
                cache_dir=cache if cache is not None else out_dir / "cache",
                n_threads=threads,
                progress=on_progress,
                max_iterations=max_iterations,
            )
    except ShoalError as exc:
        raise fail(str(exc)) from None
    except KeyboardInterrupt:
        raise fail("interrupted; rerun the same command to continue from the cache", code=130) from None
    desc = f"shoal calibrate --tables {tables or 'all'}" + (f" --metrics {metrics}" if metrics else "")
    written = expand_values(result.fit.values, [src.raw for src in sources.values()])
    (out_dir / "overlay.toml").write_text(overlay_toml(written, desc), encoding="utf-8")
    write_csv(
        out_dir / "calibration.csv",
        [s.__dict__ for s in result.tables],
        ("table", "numbers", "in_match", "in_median", "out_match", "out_median"),
    )
    (out_dir / "calibration.md").write_text(calibration_markdown(result, desc), encoding="utf-8")
    table = Table(title="Calibration: per table, in sample (fit on all) and out of sample (held out)")
    for c in ("table", "numbers", "match in", "median |rel| in", "match out", "median |rel| out"):
        table.add_column(c, justify="left" if c == "table" else "right")
    for s in result.tables:
        table.add_row(s.table, str(s.numbers), _pct(s.in_match), _pct(s.in_median), _pct(s.out_match), _pct(s.out_median))
    console.print(table)
    for k, v in result.fit.values.items():
        console.print(f"  {k} = {v:.6g}" if isinstance(v, float) else f"  {k} = {v!r}")
    mi, medi, n = result.in_sample
    mo, medo, _ = result.out_of_sample
    console.print(
        f"in sample: {_pct(mi)} of {n} numbers match (median |rel| {_pct(medi)}); "
        f"out of sample: {_pct(mo)} (median |rel| {_pct(medo)}); "
        f"{result.evaluations} points, {result.simulated_runs} runs simulated, {result.cache_hits} from the cache, "
        f"{result.wall_s:.0f} s"
    )
    console.print(f"wrote [bold]{out_dir}[/]: overlay.toml, calibration.csv, calibration.md")


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    app.command("calibrate")(calibrate_cmd)
