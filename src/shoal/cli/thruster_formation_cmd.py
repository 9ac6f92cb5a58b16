"""``shoal run`` of a ``[thruster_formation]`` scenario: 6-DOF thruster vehicles in a 3-D formation (numpy)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from shoal.cli.common import EXIT_DIVERGED, default_out, fail
from shoal.cli.common import console as _console
from shoal.errors import ShoalError, SimulationError


def run_thruster_formation(
    found: tuple[dict[str, Any], str, Path | None],
    out: Path | None,
    *,
    figures: bool,
    quiet: bool,
    force: bool,
    settings: list[str],
    actions: str | None = None,
) -> None:
    """Load, run every scheme and case, write the results into ``out`` and print the summary table.

    ``actions``: a recorded ``shoal.rl`` episode (JSON) whose run alone is written (its task's case and scheme, its
    draws and its actions: :func:`shoal.rl.replay_formation`)."""
    from shoal.io.outputs import OutputDirError, claim_output_dir
    from shoal.study.thruster_formation_scenario import load_thruster_formation, summary_rows, with_settings, write_results

    raw, origin, base = found
    try:
        scenario = load_thruster_formation(with_settings(raw, settings, origin), origin, base)
    except ShoalError as exc:
        raise fail(str(exc)) from None
    out_dir = out if out is not None else default_out(scenario.name)
    try:
        lock = claim_output_dir(out_dir, force=force)
    except OutputDirError as exc:
        raise fail(str(exc)) from None
    console = _console()
    with lock:
        try:
            if actions is not None:
                runs = [_replayed(scenario, actions)]
            else:
                runs = scenario.run(None if quiet else lambda what: console.print(f"{scenario.name}: {what}", markup=False))
        except SimulationError as exc:
            raise fail(str(exc), EXIT_DIVERGED) from None
        except ShoalError as exc:
            raise fail(str(exc)) from None
        names = write_results(scenario, runs, out_dir, figures=figures)
    if quiet:
        return
    console.print("scheme  case  formation error final (m)  RMS last window (m)  faulty agent final (m)  isolated at (s)",
                  markup=False)  # fmt: skip
    for r in summary_rows(scenario, runs):
        iso = "-" if math.isnan(r["isolated_at"]) else f"{r['isolated_at']:.2f}"
        console.print(f"{r['scheme']}  {r['case']}  {r['formation_error_final']:.4f}  {r['formation_error_rms_end']:.4f}  "
                      f"{r['faulty_agent_error_final']:.4f}  {iso}", markup=False)  # fmt: skip
    console.print(f"wrote {', '.join(names[:4])} and {len(names) - 4} figures into {out_dir}", markup=False)


def _replayed(scenario: Any, path: str) -> tuple[str, Any]:
    """``(case, run)`` of the recorded episode at ``path`` on ``scenario`` (a :class:`ShoalError` if it cannot be read)."""
    from shoal.rl.replay import episode_file, replay_formation

    episode = episode_file(path)
    task, run = replay_formation(scenario, episode, scenario.record_every)
    return task.case, run
