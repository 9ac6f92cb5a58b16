"""``shoal fleet``: every run of a scenario as one OS process per vehicle over Eclipse Zenoh (docs/fleet.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from shoal.cli.common import (
    FiguresOption,
    ForceOption,
    QuietOption,
    ReportOption,
    RunOutOption,
    ScenarioArgument,
    SetOption,
    SummaryJsonOption,
    SummaryPlainOption,
    add_command,
    default_out,
    fail,
    require_extra,
)
from shoal.cli.output import output_mode
from shoal.errors import ShoalError


def fleet_cmd(
    scenario: ScenarioArgument,
    out: RunOutOption = None,
    mode: Annotated[
        str, typer.Option("--mode", help="lockstep (a clock steps every process; reproduces shoal run) or realtime")
    ] = "lockstep",
    real_time_factor: Annotated[
        float | None,
        typer.Option("--real-time-factor", help="Simulated s per wall-clock s (realtime: default 1; lockstep: a pace)"),
    ] = None,
    link_timeout: Annotated[
        float, typer.Option("--link-timeout", help="Seconds to wait for a silent live neighbour before the link counts as lost")
    ] = 10.0,
    on_lost: Annotated[
        str,
        typer.Option(
            "--on-lost",
            help="A lost neighbour: drop (its links carry weight 0 in its receivers' control laws until it is "
            "heard again) or hold (they keep its last state in their consensus)",
        ),
    ] = "drop",
    mcap: Annotated[bool, typer.Option("--mcap/--no-mcap", help="Write recording.mcap (ROS 2 message types)")] = True,
    figures: FiguresOption = True,
    report: ReportOption = True,
    quiet: QuietOption = False,
    force: ForceOption = False,
    plain: SummaryPlainOption = False,
    as_json: SummaryJsonOption = False,
    set_: SetOption = None,
) -> None:
    """Run SCENARIO with one process per vehicle and one for the virtual leader, over Zenoh on loopback.

    Writes what shoal run writes (metrics.csv, runs.csv, timeseries.nc, figures, report.html).

    Also writes recording.mcap, links.csv (per-link latency and loss) and fleet_events.csv.

    fleet_events.csv: lost and rejoined vehicles, lost and restored links, vehicles cut off from the leader.

    The processes' own logs go to fleet/. Needs the fleet extra (pip install 'shoal[fleet]').

    Exit codes as shoal run.
    """
    from shoal.cli.run_cmd import _with_set
    from shoal.io.outputs import OutputDirError, claim_output_dir
    from shoal.scenarios.loader import load_scenario
    from shoal.study.runner import all_runs

    try:
        out_mode = output_mode(plain, as_json)
    except ValueError as exc:
        raise fail(str(exc)) from None
    if mode not in ("lockstep", "realtime"):
        raise fail(f"--mode must be 'lockstep' or 'realtime', got {mode!r}")
    if real_time_factor is not None and not (0 < real_time_factor < float("inf")):
        raise fail(f"--real-time-factor must be a positive number, got {real_time_factor}")
    if on_lost not in ("hold", "drop"):
        raise fail(f"--on-lost must be 'hold' or 'drop', got {on_lost!r}")
    if not link_timeout > 0:
        raise fail(f"--link-timeout must be a positive number of seconds, got {link_timeout}")
    require_extra("fleet", ("zenoh",), "shoal fleet")
    if mcap:
        require_extra("fleet", ("mcap", "mcap_ros2"), "shoal fleet --mcap")
    try:
        loaded = load_scenario(scenario)
        if set_:
            loaded = _with_set(loaded, set_)
        runs = all_runs(loaded)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    from shoal.fleet.launch import fleet_unsupported_reason

    for run in runs:
        why = fleet_unsupported_reason(run)
        if why is not None:
            raise fail(f"{loaded.source}: {run.label}: {why}")
    out_dir = out if out is not None else default_out(loaded.name)
    try:
        lock = claim_output_dir(out_dir, force=force)
    except OutputDirError as exc:
        raise fail(str(exc)) from None
    with lock:
        _fleet_run(loaded, runs, out_dir, mode, real_time_factor, link_timeout, on_lost, figures=figures, report=report,
                   quiet=quiet, out_mode=out_mode, mcap=mcap)  # fmt: skip


def _fleet_run(
    loaded: Any,
    runs: list[Any],
    out_dir: Path,
    mode: str,
    real_time_factor: float | None,
    link_timeout: float,
    on_lost: str,
    *,
    figures: bool,
    report: bool,
    quiet: bool,
    out_mode: Any,
    mcap: bool,
) -> None:
    """The runs of ``shoal fleet`` into the (locked) ``out_dir``, written as ``shoal run`` writes them."""
    from shoal.cli.run_cmd import _run_and_write
    from shoal.fleet.launch import FleetError
    from shoal.report.background import OutputHelper

    parts = ["timeseries", *(["figures"] if figures else []), *(["report"] if report else [])]
    helper = OutputHelper(out_dir, enabled=True, parts=parts)
    fleet_runs: list[Any] = []

    def runner(run: Any, advance: Any) -> Any:
        from shoal.fleet.launch import run_fleet
        from shoal.io.outputs import safe_name

        name = safe_name(f"{run.case}-{run.label}" if run.case else run.label)
        try:
            fr = run_fleet(run, out_dir / "fleet" / name, mode=mode, real_time_factor=real_time_factor,  # type: ignore[arg-type]
                           link_timeout=link_timeout, on_lost=on_lost, progress=advance)  # type: ignore[arg-type]  # fmt: skip
        except FleetError as exc:
            raise fail(f"{loaded.source}: {run.label}: {exc}") from None
        for line in fr.events:
            f = line.split(",")
            if len(f) >= 5 and f[2] == "unreachable_from_leader":
                typer.echo(f"warning: {run.label}: vehicle {f[4]} has no path from the leader from step {f[3]} "
                           "(a vehicle it depended on was lost); the run goes on", err=True)  # fmt: skip
        fleet_runs.append((run, fr))
        return fr.outcome

    def after(outcomes: list[Any]) -> list[str]:
        from shoal.fleet.outputs import write_fleet_tables

        return write_fleet_tables(out_dir, fleet_runs)

    try:
        _run_and_write(loaded, runs, out_dir, helper, figures=figures, report=report, quiet=quiet, mode=out_mode,
                       mcap=mcap, runner=runner, after=after)  # fmt: skip
    finally:
        helper.close()


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "fleet", fleet_cmd)
