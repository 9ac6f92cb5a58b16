"""``shoal tolerance``: the tolerance boundaries of the fault-tolerant schemes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from shoal.cli.common import console as _console
from shoal.cli.common import default_out, fail
from shoal.errors import ShoalError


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
    from shoal.sim.kernel_cache import cold_start_notice
    from shoal.study.runner import all_runs
    from shoal.study.tolerance import RecoveryCriterion, analyse, boundaries_markdown

    if vary not in ("detection_delay", "severity_error", "isolation"):
        raise fail(f"--vary must be detection_delay, severity_error or isolation, got {vary!r}")
    if refine not in ("half_dt", "adaptive"):
        raise fail(f"--refine must be half_dt or adaptive, got {refine!r}")
    try:
        sev = [float(x) for x in severities.split(",") if x.strip()]
    except ValueError:
        raise fail(f"--severities must be comma-separated numbers, got {severities!r}") from None
    if any(not 0 <= s < 1 for s in sev):
        raise fail("--severities must lie in [0, 1)")
    try:
        loaded = load_scenario(scenario)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    crit = RecoveryCriterion(band=band, settle_within=within)
    raw = loaded.raw
    if dt is not None:
        if not dt > 0:
            raise fail(f"--dt must be positive, got {dt}")
        raw = {**raw, "simulation": {**raw.get("simulation", {}), "dt": dt}}
    out_dir = out if out is not None else default_out(loaded.name + "-tolerance")
    out_dir.mkdir(parents=True, exist_ok=True)
    console = _console()
    if notice := cold_start_notice(all_runs(loaded)):
        console.print(notice, markup=False)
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
        raise fail(str(exc)) from None
    cols = ("analysis", "parameter", "condition", "dt", "boundary", "recovered_at_boundary", "runs", "note")
    write_csv(out_dir / "tolerance.csv", [r.__dict__ for r in rows], cols)
    md = boundaries_markdown(rows, crit)
    (out_dir / "tolerance.md").write_text(f"# Tolerance analysis: {loaded.name} ({vary})\n\n" + md, encoding="utf-8")
    from shoal.plots.figures import plot_tolerance

    plot_tolerance(rows, out_dir / "tolerance.png", f"{loaded.name}: {vary}")
    console.print(md)
    console.print(f"wrote [bold]{out_dir}[/]: tolerance.csv, tolerance.md, tolerance.png")


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    app.command("tolerance")(tolerance_cmd)
