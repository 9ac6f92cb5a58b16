"""Cross-validate the candidate readings of the thesis (docs/thesis-notes.md, section 1).

Run ``python tools/compare_readings.py [--out DIR] [--quick]``.  Each candidate
fixes the discrete open choices (uncertainty frame, steady-state statistic and
run length, error reference) and fits the consensus smoothing constant (one
for every scheme, or one more for the centralized scheme) with ``shoal
calibrate``'s optimiser on the fault-free steady-state errors of chapter 3 and
the maximum errors after the fault of chapter 4, with 3-fold cross-validation
over the tables.  It prints, per candidate, the number of knobs, the fitted
values, the in-sample and out-of-sample match rate and median |relative
error| on the fitted metrics, and the match rate over *every* published number
of chapters 3 and 4 at the in-sample fit; ``readings.md`` and ``readings.csv``
in ``--out`` hold the same.  Evaluated points are cached in ``--out``/cache,
so a rerun is fast.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from functools import partial
from pathlib import Path
from typing import Any

from shoal.reproduce.compare import compare_scenario, load_thesis_tables
from shoal.study.calibrate import Evaluator, calibrate, load_sources, parse_parameter, score, select_targets

#: The steady-state-like metrics the readings are fitted on.
FIT_METRICS = "steady_state_error,max_error_after_fault"
OLD = {
    "uncertainty.frame": "earth_acceleration",
    "metrics.steady_statistic": "rms",
    "metrics.steady_window": 10.0,
    "simulation.t_final": 60.0,
}
NEW = {
    "uncertainty.frame": "body_force",
    "metrics.steady_statistic": "max",
    "metrics.steady_window": 25.0,
    "simulation.t_final": 100.0,
}
SMOOTH = "controller.consensus_smoothing=0.2:2:log"
SMOOTH_CEN = "schemes.centralized.controller.consensus_smoothing=0.1:2:log"

CANDIDATES: list[tuple[str, dict[str, Any], list[str]]] = [
    ("A earth accel., RMS last 10 s of 60 s, one smoothing (2026-12 reading)", OLD, [SMOOTH]),
    ("B body force, max last 25 s of 100 s, one smoothing", NEW, [SMOOTH]),
    ("C body force, max last 25 s of 100 s, smoothing per scheme", NEW, [SMOOTH, SMOOTH_CEN]),
    ("D earth accel., RMS last 10 s of 60 s, smoothing per scheme", OLD, [SMOOTH, SMOOTH_CEN]),
    ("E body force, max last 25 s of 100 s, error vs own desired trajectory", {**NEW, "metrics.error_reference": "desired"}, []),
    ("F earth accel., RMS last 10 s of 60 s, error vs own desired trajectory", {**OLD, "metrics.error_reference": "desired"}, []),
]


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:.1%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/readings"))
    ap.add_argument("--quick", action="store_true", help="fit on Tables 3.16-3.25 only (about a minute per candidate)")
    ap.add_argument("--only", default="", help="candidate letters to run, e.g. AC")
    args = ap.parse_args()
    values = load_thesis_tables()
    tables = "3.16-3.25" if args.quick else "3,4"
    targets = select_targets(values, tables, FIT_METRICS)
    every = select_targets(values, "3,4")
    every = [t for t in every if t.metric != "max_detection_delay"]  # a tolerance search, not a simulated metric
    sources = load_sources(sorted({t.scenario for t in every}))
    compare = partial(compare_scenario, reference=values)
    rows_out: list[dict[str, Any]] = []
    for name, fixed, params in CANDIDATES:
        if args.only and name[0] not in args.only:
            continue
        t0 = time.perf_counter()
        c = calibrate(
            sources,
            targets,
            [parse_parameter(p) for p in params],
            compare,
            fixed=fixed,
            cv="tables",
            folds=3,
            cache_dir=args.out / "cache",
            max_iterations=15,
        )
        ev = Evaluator(sources, compare, args.out / "cache")
        all_rows = ev.rows([c.fit.values], every)[0]
        m_all, med_all, n_all = score(all_rows)
        groups: dict[str, list[Any]] = {}
        for t, r in zip(every, all_rows, strict=True):
            groups.setdefault(f"ch{t.table.split('.')[0]} {t.metric}", []).append(r)
        by_group = {g: score(rs) for g, rs in sorted(groups.items())}
        fitted = {k: v for k, v in c.fit.values.items() if k not in fixed}
        row = {
            "candidate": name,
            "knobs": len(params),
            "fitted": "; ".join(f"{k} = {v:.3f}" for k, v in fitted.items()),
            "in_match": c.in_sample[0],
            "in_median": c.in_sample[1],
            "out_match": c.out_of_sample[0],
            "out_median": c.out_of_sample[1],
            "numbers": c.in_sample[2],
            "all_match": m_all,
            "all_median": med_all,
            "all_numbers": n_all,
            "wall_s": time.perf_counter() - t0,
            **{f"{g} match": v[0] for g, v in by_group.items()},
            **{f"{g} median": v[1] for g, v in by_group.items()},
        }
        rows_out.append(row)
        print(
            f"{name}: knobs {row['knobs']} [{row['fitted']}] in {_pct(row['in_match'])} / {_pct(row['in_median'])}, "
            f"out {_pct(row['out_match'])} / {_pct(row['out_median'])} of {row['numbers']}; every number "
            f"{_pct(m_all)} / {_pct(med_all)} of {n_all} ({row['wall_s']:.0f} s)",
            flush=True,
        )
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "readings.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows_out[0]))
        w.writeheader()
        w.writerows(rows_out)
    lines = [
        f"Fitted on {FIT_METRICS} of tables {tables} ({rows_out[0]['numbers']} numbers), 3-fold CV over tables.",
        "",
        "| candidate | knobs | fitted | match in | median in | match out | median out | every number: match | median |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    lines += [
        f"| {r['candidate']} | {r['knobs']} | {r['fitted']} | {_pct(r['in_match'])} | {_pct(r['in_median'])} | "
        f"{_pct(r['out_match'])} | {_pct(r['out_median'])} | {_pct(r['all_match'])} | {_pct(r['all_median'])} |"
        for r in rows_out
    ]
    groups = [k.removesuffix(" match") for k in rows_out[0] if k.endswith(" match") and k.startswith("ch")]
    lines += [
        "",
        "Every published number at the in-sample fit, per chapter and metric (match rate / median |rel|):",
        "",
        "| candidate | " + " | ".join(groups) + " |",
        "| --- |" + " ---: |" * len(groups),
    ]
    lines += [
        f"| {r['candidate'][:1]} | " + " | ".join(f"{_pct(r[g + ' match'])} / {_pct(r[g + ' median'])}" for g in groups) + " |"
        for r in rows_out
    ]
    (args.out / "readings.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
