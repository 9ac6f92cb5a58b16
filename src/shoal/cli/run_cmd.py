"""``shoal run``: every case and scheme of a scenario, with metrics, time series, figures and report."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.text import Text

from shoal.cli.common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    FiguresOption,
    ForceOption,
    QuietOption,
    ReportOption,
    RunOutOption,
    ScenarioArgument,
    SetOption,
    SummaryJsonOption,
    SummaryPlainOption,
    VerboseOption,
    add_command,
    default_out,
    esc,
    fail,
    progress,
    require_extra,
    write_stdout,
)
from shoal.cli.common import console as _console
from shoal.cli.output import Column, OutputMode, TableData, emit, output_mode
from shoal.errors import ShoalError


def run_cmd(
    scenario: ScenarioArgument,
    out: RunOutOption = None,
    figures: FiguresOption = True,
    report: ReportOption = True,
    quiet: QuietOption = False,
    force: ForceOption = False,
    plain: SummaryPlainOption = False,
    as_json: SummaryJsonOption = False,
    set_: SetOption = None,
    verbose: VerboseOption = False,
    mcap: Annotated[
        bool, typer.Option("--mcap", help="Also write recording.mcap (ROS 2 message types: Foxglove, ros2 bag)")
    ] = False,
    actions: Annotated[
        str | None,
        typer.Option("--actions", help="Replay a recorded shoal.rl episode (JSON: its draws and actions) on its case and scheme"),
    ] = None,
) -> None:
    """Run every case and scheme of SCENARIO and write metrics, time series, figures and report.html.

    An --out directory that already holds results is refused unless --force,
    and one another shoal command is writing into is refused.
    Exit codes: 0 all runs finished, 2 invalid input, 3 a run diverged
    (its status and time are in runs.csv), 130 interrupted (finished runs kept).
    """
    from shoal.io.outputs import OutputDirError, claim_output_dir
    from shoal.scenarios.loader import load_scenario
    from shoal.study.runner import all_runs

    try:
        mode = output_mode(plain, as_json)
    except ValueError as exc:
        raise fail(str(exc)) from None
    from shoal.study.thruster_formation_scenario import thruster_formation_source

    found = thruster_formation_source(str(scenario))
    if found is not None:  # the [thruster_formation] form (6-DOF thruster vehicles): its own runner
        from shoal.cli.thruster_formation_cmd import run_thruster_formation

        if mcap:
            raise fail("--mcap is not available for a [thruster_formation] scenario")

        run_thruster_formation(found, out, figures=figures, quiet=quiet, force=force, settings=set_ or [], actions=actions)
        return
    if mcap:
        require_mcap()
    from shoal.scenarios.path_names import is_path_scenario_source

    if is_path_scenario_source(scenario):  # a [path_following] scenario (docs/cooperative-path-following.md)
        from shoal.cli.path_follow_cmd import run_path_scenario

        return run_path_scenario(scenario, out, figures=figures, force=force, mode=mode, mcap=mcap, settings=set_,
                                 actions=actions)  # fmt: skip
    if _open_loop(scenario, out, figures=figures, force=force, mode=mode, set_=set_):
        return
    try:
        loaded = load_scenario(scenario)
        if set_:
            loaded = _with_set(loaded, set_)
        runs = all_runs(loaded)
        runner = None
        if actions is not None:
            from shoal.rl.replay import replay_runs

            runs, runner = replay_runs(loaded, runs, actions)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    out_dir = out if out is not None else default_out(loaded.name)
    try:
        lock = claim_output_dir(out_dir, force=force)
    except OutputDirError as exc:
        raise fail(str(exc)) from None
    from shoal.report.background import OutputHelper

    with lock:
        # forked now, before numba loads: it imports matplotlib while numba and the runs take the other core
        parts = ["timeseries", *(["figures"] if figures else []), *(["report"] if report else [])]
        helper = OutputHelper(out_dir, parts=parts)
        try:
            from shoal.sim.cold_start import cold_start_notice

            notice = cold_start_notice(runs)
            if notice:
                # not beside a cold compile: ~1 s of overlap is not worth it there, and paired cold runs measured slower
                helper.close()
                _console().print(notice, markup=False)
            _run_and_write(
                loaded,
                runs,
                out_dir,
                helper,
                figures=figures,
                report=report,
                quiet=quiet,
                mode=mode,
                mcap=mcap,
                verbose=verbose,
                runner=runner,
            )
        finally:
            helper.close()


def _open_loop(scenario: str, out: Path | None, *, figures: bool, force: bool, mode: OutputMode, set_: list[str] | None) -> bool:
    """Run SCENARIO if it is an open-loop one (an ``[open_loop]`` table; :mod:`shoal.cli.open_loop_cmd`); else False."""
    from shoal.scenarios.open_loop_section import load_open_loop_scenario, read_open_loop_raw

    try:
        if read_open_loop_raw(scenario) is None:
            return False
        from shoal.api import set_options

        loaded = load_open_loop_scenario(scenario, set_options(set_ or []))
    except (ShoalError, ValueError) as exc:
        raise fail(str(exc)) from None
    from shoal.cli.open_loop_cmd import run_open_loop_scenario

    run_open_loop_scenario(loaded, out if out is not None else default_out(loaded.name), figures=figures, force=force, mode=mode)
    return True


def require_mcap() -> None:
    """Refuse ``--mcap`` (exit 2) before any run when the ``record`` extra is missing."""
    require_extra("record", ("mcap", "mcap_ros2"), "--mcap")


def _run_and_write(
    loaded: Any,
    runs: list[Any],
    out_dir: Path,
    helper: Any,
    *,
    figures: bool,
    report: bool,
    quiet: bool,
    mode: OutputMode,
    mcap: bool = False,
    verbose: bool = False,
    runner: Callable[[Any, Callable[[float], None]], Any] | None = None,
    after: Callable[[list[Any]], list[str]] | None = None,
) -> None:
    """Simulate ``runs``, write every output of ``shoal run`` into ``out_dir`` and print the summary.

    ``runner`` replaces :func:`shoal.study.runner.run_built` (``shoal fleet``); ``after``
    writes further files from the outcomes and returns their names.  The FDI
    detections are printed one per line with ``verbose``, else counted in one
    line after the tables (none with ``quiet``).
    """
    from shoal.api import resolved_scenario
    from shoal.io.outputs import write_resolved_scenario, write_run_tables
    from shoal.study.fdi_table import detection_lines, wants_fdi_table
    from shoal.study.runner import RunOutcome, run_built
    from shoal.study.tables import run_rows

    console = _console()
    with_fdi = wants_fdi_table(runs)
    outcomes: list[RunOutcome] = []
    written: dict[str, None] = {}  # what this command wrote, in order (the final "wrote" line lists exactly these)
    on_disk = [-1]  # how many outcomes the tables on disk hold

    detections: list[list[str]] = []  # the FDI detection lines of each run that has some

    def save() -> None:
        if on_disk[0] == len(outcomes):
            return
        on_disk[0] = -1
        written.update(dict.fromkeys(write_run_tables(out_dir, runs, outcomes)))
        on_disk[0] = len(outcomes)

    interrupted = False
    bar = progress(console, quiet or mode != "rich")
    try:
        write_resolved_scenario(out_dir / "scenario.toml", resolved_scenario(loaded))
        written["scenario.toml"] = None
        from shoal.sim.cold_start import cold_kernels, compile_status, planned_variant

        cold = cold_kernels((r.problem, r.integrator, r.engine) for r in runs)  # each named while its first run compiles it
        n_cold, started = len(cold), 0
        with bar:
            task = bar.add_task(esc(loaded.name), total=len(runs))
            for k, run in enumerate(runs):
                name = f"case {run.case} · {run.label}" if run.case else run.label
                variant = planned_variant(run.problem, run.integrator, run.engine, shared_by=len(runs)) if cold else None
                if variant in cold:
                    started += 1
                    status = compile_status(variant, started, n_cold)
                    cold = [v for v in cold if v != variant]
                    bar.update(task, description=esc(f"{loaded.name}: {name}: {status}"))
                else:
                    bar.update(task, description=esc(f"{loaded.name}: {name}"))

                def advance(f: float, k: int = k) -> None:
                    bar.update(task, completed=k + f)

                try:
                    if runner is None:  # the runs of this command share each kernel's start-up
                        outcomes.append(run_built(run, advance, shared_by=len(runs)))
                    else:
                        outcomes.append(runner(run, advance))
                except ShoalError as exc:  # an input only the engine can judge (e.g. simulation.engine)
                    raise fail(f"{loaded.source}: {name}: {exc}") from None
                bar.update(task, completed=k + 1)
                if with_fdi and mode == "rich":
                    lines = detection_lines(run, outcomes[-1])
                    if lines:
                        detections.append(lines)
                    if verbose and not quiet:
                        for line in lines:
                            console.print(line, markup=False, highlight=False)
                save()
    except KeyboardInterrupt:
        interrupted = True
    try:
        save()  # the runs that finished since the last save (none when every run was saved)
        if interrupted:
            helper.close()  # only the runs that finished: their time series, no figures, no report
        parts = ["timeseries"] if outcomes else []
        contexts: list[tuple[str, Any]] = []
        if figures and outcomes and not interrupted:
            from shoal.plots.context import CaseContext

            parts.append("figures")
            cases = dict.fromkeys(o.case for o in outcomes)
            contexts = [(c, CaseContext.from_runs([r for r in runs if r.case == c])) for c in cases]
        if report and outcomes and not interrupted:
            parts.append("report")
        # listed if they exist afterwards (figures/ with the count of PNGs, some if interrupted)
        written.update({name: None for part, name in _PART_FILES.items() if part in parts})
        if mcap and outcomes:
            _write_mcap(out_dir, outcomes)
            written["recording.mcap"] = None
        if after is not None:
            written.update(dict.fromkeys(after(outcomes)))
        helper.finish(parts, outcomes, runs[0].metrics if runs else None, contexts)
    except KeyboardInterrupt:
        interrupted = True
    files = _existing(out_dir, written)
    tables = summary_tables(loaded.name, outcomes)
    if mode == "json":
        extra = {
            "scenario": loaded.name,
            "out": str(out_dir),
            "files": files,
            "interrupted": interrupted,
            "runs_finished": len(outcomes),
            "runs_total": len(runs),
            "runs": run_rows(outcomes),
        }
        emit(console, tables, mode, extra)
    else:
        emit(console, tables, mode)
        if detections and not (verbose or quiet) and mode == "rich":
            console.print(detection_summary(detections), markup=False, highlight=False)
        where = f"{out_dir}: {', '.join(files)}" if files else f"nothing to {out_dir}"
        if mode == "plain":
            write_stdout(console, f"# wrote {where}\n")
            if interrupted:
                write_stdout(console, f"# interrupted: {len(outcomes)} of {len(runs)} runs finished\n")
        else:
            console.print(Text("\nwrote ") + Text(where, style="bold"))
    if interrupted:
        if mode == "rich":
            saved = "were saved" if "runs.csv" in files else "could not be saved"
            console.print(f"[yellow]interrupted:[/] {len(outcomes)} of {len(runs)} runs finished and {saved}")
        raise typer.Exit(EXIT_INTERRUPTED)
    if any(not o.ok for o in outcomes):
        raise typer.Exit(EXIT_DIVERGED)


def detection_summary(per_run: list[list[str]]) -> str:
    """One line for the FDI detections of the runs (per run, the lines of :func:`shoal.study.fdi_table.detection_lines`)."""
    lines = [line for run in per_run for line in run]
    false = sum(line.endswith("(false alarm)") for line in lines)
    alarms = f", {false} of them false alarms" if false else ""
    runs = "1 run" if len(per_run) == 1 else f"{len(per_run)} runs"
    return f"fdi: {len(lines)} detections in {runs}{alarms}; each is in fdi.csv (--verbose prints them)"


def _write_mcap(out_dir: Path, outcomes: list[Any]) -> None:
    """recording.mcap of every finished run (the ``record`` extra, checked by :func:`require_mcap` before the runs)."""
    from shoal.io.mcap_recording import write_mcap

    write_mcap(out_dir / "recording.mcap", outcomes)


#: the part of :func:`shoal.report.background.write_parts` that writes each listed output
_PART_FILES = {"timeseries": "timeseries.nc", "figures": "figures/", "report": "report.html"}


def _existing(out_dir: Path, written: dict[str, None]) -> list[str]:
    """The names in ``written`` that exist in ``out_dir`` (``figures/`` with its count of files)."""
    files = []
    for name in written:
        if name == "figures/":  # figures/ holds this command's figures only (earlier ones are removed first)
            n = sum(1 for p in (out_dir / "figures").rglob("*.png") if p.is_file()) if (out_dir / "figures").is_dir() else 0
            if n:
                files.append(f"figures/ ({n} PNG)")
        elif (out_dir / name).is_file():
            files.append(name)
    return files


def _with_set(loaded: Any, options: list[str]) -> Any:
    """``--set key=value`` options applied as ``shoal sweep --grid`` applies a grid point (shoal.api)."""
    from shoal.api import set_options
    from shoal.study.sweep import set_values

    changed, notes = set_values(loaded.raw, loaded.source, set_options(options), option="--set")
    for note in notes:
        _console().print(f"note: {note}", markup=False, highlight=False)
    return changed


def summary_tables(name: str, outcomes: list[Any]) -> list[TableData]:
    """The team summary of a run: one table for position (x, y; m) and one for heading (psi; rad).

    Each value is the RMS over agents (and, for position, over x and y) of
    the per-agent metric; fault metrics (error after the fault, recovery
    time) appear when a run has faults.  The control-effort columns name the
    signal they measure (``u``, ``tau`` or ``tau_eta``).
    """
    from shoal.study.tables import DOF_GROUPS, EFFORT_METRICS, EFFORT_SYMBOLS, metric_label, metric_unit, team_table

    team = team_table(outcomes)
    signals = list(dict.fromkeys(r["effort_signal"] for r in team)) or ["tau_body"]
    metrics = list(dict.fromkeys(m for o in outcomes for m in o.metrics))
    out = []
    for group, dofs in DOF_GROUPS:
        rows = [dict(r) for r in team if r["group"] == group]
        for r in rows:
            if r["status"] != "ok" and r["t_diverged"] is not None:
                r["status"] = f"{r['status']} at t = {r['t_diverged']:.2f} s"
        cols = [Column("case", "case"), Column("label", "scheme"), Column("status", "status")]
        for m in metrics:
            if m in EFFORT_METRICS and len(signals) > 1:  # cases measure different signals: say which per row
                cols.append(Column(m, metric_label(m, "").replace("|control effort|", "|effort|"), numeric=True))
                continue
            unit = metric_unit(m, dofs[0], signals[0])
            cols.append(Column(m, f"{metric_label(m, signals[0])} ({unit})", unit, numeric=True))
        if len(signals) > 1:
            for r in rows:
                sig = r["effort_signal"]
                r["effort"] = f"{EFFORT_SYMBOLS.get(sig, sig)} ({metric_unit(EFFORT_METRICS[0], dofs[0], sig)})"
            cols.append(Column("effort", "effort signal"))
        what = "position x, y" if group == "position" else "heading psi"
        over = "agents and x, y" if group == "position" else "agents"
        styles = {(i, "status"): "red" for i, r in enumerate(rows) if r["status"] != "ok"}
        undefined = any(isinstance(r.get(m), float) and r[m] != r[m] for r in rows for m in metrics)
        notes = ["— : undefined (the error never settles, or does not recover after the fault)"] if undefined else []
        if group == "heading":
            notes.append("per-agent and per-dof values: metrics.csv")
        out.append(
            TableData(
                group,
                f"{name}: {what}, team RMS over {over}",
                cols,
                rows,
                caption="; ".join(notes),
                styles=styles,
            )
        )
    return out


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "run", run_cmd)
