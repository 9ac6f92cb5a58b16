"""``shoal path-follow``: cooperative path following of a REMUS 100 fleet (a ``[path_following]`` scenario)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from shoal.cli.common import SetOption, add_command, default_out, esc, fail, out_path, progress, write_failed
from shoal.cli.common import console as _console
from shoal.cli.output import Column, OutputMode, TableData, emit, output_mode

PathScenarioArgument = Annotated[
    str,
    typer.Argument(
        help="A path-following scenario: a .toml file with a [path_following] section, or a bundled name (remus/survey)"
    ),
]


def _table(result: Any) -> TableData:
    from shoal.study.path_outputs import metric_rows

    by: dict[str, dict[str, Any]] = {}
    for row in metric_rows(result):
        by.setdefault(row["agent"], {"vehicle": row["agent"]})[row["metric"]] = row["value"]
    for i, name in enumerate(result.isolated):
        by[str(i + 1)]["fault"] = f"{name} at {result.isolated_at[i]:.1f} s" if name else ""
    cols = [
        Column("vehicle", "vehicle"),
        Column("cross_track_max", "max |y_e| (m)", "m", numeric=True),
        Column("depth_error_max", "max |z err| (m)", "m", numeric=True),
        Column("coordination_max", "max |s - mean s| (m)", "m", numeric=True),
        Column("coordination_rms", "rms s - mean s (m)", "m", numeric=True),
        Column("fault", "isolated"),
    ]
    if result.navigation is not None:  # each vehicle on its own sensors: how well it knew where it was
        for i, rec in enumerate(result.navigation):
            by[str(i + 1)]["alarms"] = ", ".join(f"{s} at {a[0]:.1f} s" for s, a in rec.alarms.items())
        cols[-1:-1] = [Column("position_estimation_rms", "rms nav err (m)", "m", numeric=True)]
        cols.append(Column("alarms", "sensor alarms"))
    sc = result.scenario
    title = (
        f"Path following {sc.name} ({sc.scheme}, {sc.n} vehicles, {result.t[-1]:.0f} s; "
        f"errors from {sc.metrics_from:g} s, while in formation)"
    )
    return TableData("path_following", title, cols, list(by.values()))


def load_with_settings(scenario: str, settings: list[str] | None, overrides: dict[str, Any] | None = None) -> Any:
    """The path-following scenario ``scenario`` with ``--set KEY=VALUE`` settings applied as ``shoal run --set``
    applies them (dotted keys of the file, ``path_following.speed=2``, ``network.loss=0.2``,
    ``path_following.faults[0].onset=300``; TOML values), then the dotted ``overrides`` (``--scheme``,
    ``--t-final``), validated once."""
    from shoal.api import set_options
    from shoal.scenarios.path_section import load_path_scenario
    from shoal.study.path_sweep import with_values

    return with_values(load_path_scenario(scenario), {**set_options(settings or []), **(overrides or {})})


def run_path_scenario(
    scenario: str,
    out: Path | None,
    *,
    figures: bool,
    force: bool,
    mode: OutputMode,
    scheme: str | None = None,
    t_final: float | None = None,
    mcap: bool = False,
    settings: list[str] | None = None,
    actions: str | None = None,
) -> None:
    """Load, run and write a path-following scenario (shared by ``shoal path-follow`` and ``shoal run``); with
    ``actions`` (a recorded ``shoal.rl`` episode, JSON) the episode's run (its draws and corrections:
    :func:`shoal.rl.replay_path`)."""
    from shoal.errors import ShoalError
    from shoal.io.outputs import OutputDirError, claim_output_dir
    from shoal.sim.engines import remus_control, remus_navigation, remus_network, remus_plant
    from shoal.study.path_following import run_path_following
    from shoal.study.path_outputs import summary, write_path_outputs

    overrides = {f"path_following.{k}": v for k, v in (("scheme", scheme), ("t_final", t_final)) if v is not None}
    try:
        sc = load_with_settings(scenario, settings, overrides)
        bar = progress(_console(), mode != "rich")
        with bar:
            what = f"{sc.name} ({sc.scheme}, {sc.n} vehicles{', a recorded episode' if actions is not None else ''})"
            navigating = sc.navigation is not None
            kernels = (remus_plant, remus_control, remus_network) + ((remus_navigation,) if navigating else ())
            if sc.resolved_engine == "numba" and not all(m.is_cached() for m in kernels):
                # measured cold on 2 cores (AMD EPYC): 36 s for remus/survey, 52 s with the navigation's kernels
                what += f"; compiling the fleet's kernels first (once, about {50 if navigating else 35} s)"
            task = bar.add_task(esc(what), total=round(sc.t_final / sc.dt))

            def step(k: int, steps: int) -> None:
                bar.update(task, completed=k, total=steps)

            result = run_path_following(sc, step) if actions is None else _replayed(sc, actions, step)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    out_dir = out if out is not None else default_out(sc.name)
    try:
        lock = claim_output_dir(out_dir, force=force)
    except OutputDirError as exc:
        raise fail(str(exc)) from None
    with lock:
        try:
            write_path_outputs(result, out_dir, figures=figures, mcap=mcap)
        except OSError as exc:
            raise write_failed(exc) from None
    emit(_console(), [_table(result)], mode, {"out": str(out_dir), **summary(result)})


def _replayed(sc: Any, path: str, step: Any) -> Any:
    """The run of the recorded episode at ``path`` on the scenario ``sc`` (a :class:`ShoalError` if it cannot be read),
    its progress through ``step``."""
    from shoal.rl.replay import episode_file, replay_path

    return replay_path(sc, episode_file(path), step)[1]


def path_follow_cmd(
    scenario: PathScenarioArgument,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", parser=out_path, help="Output directory (default runs/NAME-TIME)")
    ] = None,
    scheme: Annotated[
        str | None, typer.Option("--scheme", help="centralized, decentralized, semi_state or semi_desired (default: the file's)")
    ] = None,
    t_final: Annotated[float | None, typer.Option("--t-final", help="End time (s) (default: the file's)")] = None,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Draw the figures")] = True,
    force: Annotated[bool, typer.Option("--force", help="Write into an --out directory that holds results")] = False,
    plain: Annotated[bool, typer.Option("--plain", help="Tab-separated text for scripts")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout")] = False,
    mcap: Annotated[bool, typer.Option("--mcap", help="Also write recording.mcap (full 6-DOF poses, /tf)")] = False,
    set_: SetOption = None,
) -> None:
    """Fly a REMUS 100 fleet along offset copies of a path, coordinated on the path variable; write the outputs.

    Writes timeseries.nc (full pose, velocities, fin and propeller commands, saturation),
    metrics.csv (cross-track, depth and coordination errors, saturation, detection), summary.json
    and figures/ (3-D paths and projections, depth and attitude, actuators, coordination).
    Exit codes: 0 done, 2 invalid input.
    """
    try:
        mode = output_mode(plain, as_json)
    except ValueError as exc:
        raise fail(str(exc)) from None
    if t_final is not None and not t_final > 0:
        raise fail(f"--t-final must be positive, got {t_final}")
    if mcap:
        from shoal.cli.run_cmd import require_mcap

        require_mcap()
    run_path_scenario(
        scenario, out, figures=figures, force=force, mode=mode, scheme=scheme, t_final=t_final, mcap=mcap, settings=set_
    )


def register(app: typer.Typer) -> None:
    """Add the command(s) of this module to ``app``."""
    add_command(app, "path-follow", path_follow_cmd)
