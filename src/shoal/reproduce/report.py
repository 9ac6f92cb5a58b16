"""The REPRODUCTION.md report of ``shoal reproduce``: per thesis section, numbers and claims."""

from __future__ import annotations

import math
from collections.abc import Sequence

from shoal.reproduce.claims import ClaimResult
from shoal.reproduce.compare import TOLERANCE, ComparisonRow

#: Which thesis section each table belongs to (its first number: 3.x -> 3.7.*, 4.x -> 4.3.*).
SECTION_TITLES = {
    "3.7.1": "3.7.1 Consensus on actual states vs desired trajectories",
    "3.7.2": "3.7.2 Centralized vs decentralized vs semi-decentralized DSC",
    "3.7.3": "3.7.3 DSC vs model-dependent coordinated tracking",
    "3.7.4.1": "3.7.4.1 Scenario 3.1: group size",
    "3.7.4.2": "3.7.4.2 Scenario 3.2: network topology",
    "4.3.1": "4.3.1 Faults without compensation",
    "4.3.2": "4.3.2 Fault-tolerant schemes compared",
    "4.3.3.1": "4.3.3.1 Scenario 4.1: number of faulty agents",
    "4.3.3.2": "4.3.3.2 Scenario 4.2: detection delay",
    "3.7.4.3": "3.7.4.3 Scenario 3.3: reference trajectories",
    "3.7.4.4": "3.7.4.4 Scenario 3.4: initial values",
    "4.3.3.3": "4.3.3.3 Scenario 4.3: error in the estimated severity",
    "4.3.3.4": "4.3.3.4 Scenario 4.4: error in the isolation",
}


#: What no reading of the thesis can reproduce, each with the reason (proofs in docs/thesis-notes.md, section 1).
IMPOSSIBLE = (
    "**Chapter 3's y steady state together with Table 3.4**: the y lag of Tables 3.17-3.21 (0.030 m, psi_ref = pi/6) "
    "is 0.018 m below chapter 4's lag for the same leader (0.0479 m, Table 4.12, psi_ref = 0); only the uncertainty "
    "as an earth-frame acceleration offsets it, and that form makes Table 3.4's steady states 0.06 instead of 1e-3.",
    "**Table 3.4's ordering** (centralized < decentralized < semi-decentralized): with a constant leader the "
    "consensus converges exactly and what remains is the DSC offset of the shared inner loop, the same for every scheme.",
    "**Table 3.20 vs Table 3.25**: the same simulation (scenario 3.1 case 4 = scenario 3.2 case 1) is printed "
    "with centralized x steady state 0.1259 for every agent (3.20) and 0.1259 / 0.2347 (3.25): no single run gives both.",
    "**Table 3.25's pattern**: agent 1 at half the error of agents 2-6, which are equal; a steady consensus lag is "
    "uniform exactly when every agent has the same leader weight and grows along the graph otherwise.",
    "**Maxima below the error at t = 0** (decentralized psi, Tables 3.5-3.10: 0.48-0.49 < pi/6, the error at t = 0): "
    "the tables' maximum is not the maximum of the error they tabulate.",
    "**Table 4.18's delay limits**: the control law recovers from every delay searched; only a coarse integration "
    "step with the earth-frame reading diverges.",
    "**Misprints**: Table 3.21 (agent 2 psi 5.178 > pi; agents 6, 7 y 3x and 10x their neighbours) and Table 3.23's "
    "case-3 RMS (not the RMS of Table 3.25's column).",
)
#: What depends on the reading of the unstated choices (evaluated by tools/compare_readings.py).
READING_DEPENDENT = (
    "the centralized steady states (0.89x the semi-decentralized ones): by the K3 argument (scenario 3.1 case 1's "
    "ring of three is the complete graph K3) they need a smoothing constant of their own; the default reading has one",
    "the fault-free steady-state errors of chapter 3 (smoothing constant, steady-state statistic and run length, "
    "error reference)",
    "Table 3.4's steady-state errors (about 1e-3 with the uncertainty as a body-frame force, 0.06 as an earth-frame "
    "acceleration)",
    "chapter 4's fault-free agents' errors after t_f (a pure consensus lag: the smoothing constant alone)",
    "the control efforts (which signal each chapter tabulates)",
)


def verdict_lines(
    rows: Sequence[ComparisonRow], summary: Sequence[dict[str, object]], claims: Sequence[ClaimResult]
) -> list[str]:
    """The one-screen verdict that opens REPRODUCTION.md."""
    good = [s for s in summary if int(str(s["numbers"])) and int(str(s["match"])) >= 0.8 * int(str(s["numbers"]))]
    by_metric: dict[str, list[str]] = {}
    for s in good:
        by_metric.setdefault(str(s["metric"]), []).append(str(s["table"]))
    held = [c for c in claims if c.holds is True]
    half: dict[str, list[str]] = {}
    for s in summary:
        n, m = int(str(s["numbers"])), int(str(s["match"]))
        if n and 0.5 * n <= m < 0.8 * n:
            half.setdefault(str(s["metric"]), []).append(str(s["table"]))
    lines = ["## Verdict", "", "**Reproduces** (at least 80 % of a table's numbers within tolerance):"]
    if by_metric:
        lines += [f"- {m}: Tables {', '.join(t)}" for m, t in sorted(by_metric.items())]
    else:
        lines.append("- no table as a whole")
    if half:
        lines.append("- half to 80 % of the numbers: " + "; ".join(f"{m}: {', '.join(t)}" for m, t in sorted(half.items())))
    lines.append(f"- {len(held)} of {len(claims)} qualitative claims, each by more than its 1 % margin")
    lines += ["", "**Cannot be reproduced by any reading**, and why:"]
    lines += [f"- {x}" for x in IMPOSSIBLE]
    lines += ["", "**Depends on the reading** (docs/thesis-notes.md, section 1; `python tools/compare_readings.py`):"]
    lines += [f"- {x}" for x in READING_DEPENDENT]
    return lines


def _fmt(x: object) -> str:
    return f"{x:.1%}" if isinstance(x, float) and math.isfinite(x) else "—"


def reproduction_markdown(
    rows: Sequence[ComparisonRow],
    summary: Sequence[dict[str, object]],
    claims: Sequence[ClaimResult] = (),
    table_sections: dict[str, str] | None = None,
) -> str:
    """The report: headline counts, then per section its tables' match counts and its claims.

    ``table_sections`` maps a table number to its section (``"3.5" -> "3.7.2"``);
    tables without a known section are listed under "Other tables".
    """
    sections = table_sections or {}
    n = len(rows)
    n_match = sum(r.status == "match" for r in rows)
    n_nc = sum(r.status == "not_comparable" for r in rows)
    n_hold = sum(c.holds is True for c in claims)
    lines = [
        "# Reproduction of the thesis",
        "",
        f"**{n_match} of {n} published numbers match** ({n_nc} not comparable) and **{n_hold} of {len(claims)} "
        "qualitative claims hold**. Tolerances per metric: " + ", ".join(f"{k} {v:.0%}" for k, v in TOLERANCE.items()) + ".",
        "",
        "Every number is in `comparison.csv` (thesis value, shoal value, relative difference, status, the transcriber's "
        "note). Why numbers differ — several thesis tables contradict each other or its stated set-up — is explained in "
        "docs/thesis-notes.md. The redrawn thesis figures are in `figures/figure-N.png`.",
        "",
        *verdict_lines(rows, summary, claims),
    ]
    order = list(SECTION_TITLES) + sorted({sections.get(str(s["table"]), "other") for s in summary} - set(SECTION_TITLES))
    for sec in order:
        sec_rows = [s for s in summary if sections.get(str(s["table"]), "other") == sec]
        sec_claims = [c for c in claims if c.section == sec]
        if not sec_rows and not sec_claims:
            continue
        lines += ["", f"## {SECTION_TITLES.get(sec, 'Other tables' if sec == 'other' else sec)}", ""]
        if sec_rows:
            m = sum(int(str(s["match"])) for s in sec_rows)
            tot = sum(int(str(s["numbers"])) for s in sec_rows)
            lines += [
                f"{m} of {tot} numbers match.",
                "",
                "| table | metric | numbers | match | differs | not comparable | median abs rel diff |",
                "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
            ]
            lines += [
                f"| {s['table']} | {s['metric']} | {s['numbers']} | {s['match']} | {s['differs']} | {s['not_comparable']} "
                f"| {_fmt(s['median_abs_rel_diff'])} |"
                for s in sec_rows
            ]
        if sec_claims:
            lines += ["", "| claim | verdict | evidence |", "| --- | --- | --- |"]
            for c in sec_claims:
                verdict = "**holds**" if c.holds else ("not evaluated" if c.holds is None else "**does not hold**")
                lines.append(f"| {c.claim} | {verdict} | {c.evidence} |")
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
