"""The fleet's own tables: links.csv (per-link latency and loss) and fleet_events.csv (lost, rejoined)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shoal.fleet.launch import EVENT_COLUMNS, LINK_COLUMNS
from shoal.io.atomic import atomic_write_text


def write_fleet_tables(out_dir: Path, fleet_runs: Sequence[tuple[Any, Any]]) -> list[str]:
    """Write links.csv and fleet_events.csv for ``(run, FleetRun)`` pairs; return the names written.

    Every row starts with the run's case and scheme label.  links.csv: one row per
    (receiver, sender) link, both 1-based vehicle numbers; latency is arrival minus send time
    on the wall clock (same host), loss the steps a receiver never got from a sender while
    both were running.  fleet_events.csv: a vehicle lost or rejoined (process 0: as the
    clock saw it), a link lost (as the receiver saw it), a restart.
    """
    links = [f"case,label,{LINK_COLUMNS}"]
    events = [f"case,label,{EVENT_COLUMNS}"]
    for run, fr in fleet_runs:
        pre = f"{_csv(run.case)},{_csv(run.label)}"
        links.extend(f"{pre},{row}" for row in fr.links)
        events.extend(f"{pre},{row}" for row in sorted(fr.events))
    atomic_write_text(out_dir / "links.csv", "\n".join(links) + "\n")
    atomic_write_text(out_dir / "fleet_events.csv", "\n".join(events) + "\n")
    return ["links.csv", "fleet_events.csv"]


def _csv(value: object) -> str:
    s = str(value)
    return f'"{s.replace(chr(34), chr(34) * 2)}"' if any(c in s for c in ',"\n') else s
