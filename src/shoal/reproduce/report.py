"""The REPRODUCTION.md report of ``shoal reproduce``."""

from __future__ import annotations

import math
from collections.abc import Sequence

from shoal.reproduce.claims import ClaimResult
from shoal.reproduce.compare import TOLERANCE, ComparisonRow


def reproduction_markdown(
    rows: Sequence[ComparisonRow], summary: Sequence[dict[str, object]], claims: Sequence[ClaimResult] = ()
) -> str:
    """Summary per table, then the numbers that differ the most, with the notes."""
    n = len(rows)
    n_match = sum(r.status == "match" for r in rows)
    n_nc = sum(r.status == "not_comparable" for r in rows)
    lines = [
        "# Reproduction of the thesis' published tables",
        "",
        f"{n_match} of {n} published numbers match ({n_nc} not comparable). Tolerances per metric: "
        + ", ".join(f"{k} {v:.0%}" for k, v in TOLERANCE.items())
        + ". Every number is in `comparison.csv`; the reasons for what differs are in docs/thesis-notes.md.",
        "",
        "| table | metric | numbers | match | differs | not comparable | median abs rel diff |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for s in summary:
        med = s["median_abs_rel_diff"]
        med_s = f"{med:.1%}" if isinstance(med, float) and math.isfinite(med) else "—"
        lines.append(
            f"| {s['table']} | {s['metric']} | {s['numbers']} | {s['match']} | {s['differs']} | {s['not_comparable']} | {med_s} |"
        )
    if claims:
        n_hold = sum(c.holds is True for c in claims)
        lines += [
            "",
            "## Qualitative claims",
            "",
            f"{n_hold} of {len(claims)} claims hold.",
            "",
            "| section | claim | verdict | evidence |",
            "| --- | --- | --- | --- |",
        ]
        for c in claims:
            verdict = "holds" if c.holds else ("not evaluated" if c.holds is None else "does not hold")
            lines.append(f"| {c.section} | {c.claim} | {verdict} | {c.evidence} |")
    worst = sorted((r for r in rows if r.status == "differs"), key=lambda r: -abs(r.rel_diff))[:25]
    if worst:
        lines += [
            "",
            "## Largest differences",
            "",
            "| table | row | column | thesis | shoal | rel diff | note |",
            "| --- | --- | --- | ---: | ---: | ---: | --- |",
        ]
        lines += [
            f"| {r.table} | {r.row} | {r.column} | {r.thesis:.4g} | {r.shoal:.4g} | {r.rel_diff:+.1%} | {r.note} |" for r in worst
        ]
    return "\n".join(lines) + "\n"
