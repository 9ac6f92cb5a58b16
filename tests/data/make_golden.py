"""Regenerate ``golden_bundled.npz`` / ``golden_bundled.json``: every bundled scenario's numbers.

Run once with the engines whose numbers are the reference (the numpy engine of the
commit that created the file); the test ``tests/test_golden.py`` compares every engine
against it.  Each run is stored with its fully resolved (case-expanded, defaults filled)
scenario spec, so a later change of a bundled file or of a schema default does not move
the comparison.  Each run is cut to its last switching event plus 1.5 s (at least 2 s),
as in ``tests/test_engines_bundled.py``.  Scenarios with a communication network are
left to ``tests/test_engines_bundled.py`` and ``tests/test_network_compiled.py``; the
earlier default reading of the thesis (``overlays/reading-2026-12``: earth-frame
uncertainty, one smoothing constant) is kept on :data:`EARLIER_READING` so that its code
paths stay pinned too.

Usage: ``python tests/data/make_golden.py`` from the repository root.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import bundled_names, load_scenario
from shoal.sim import simulate
from shoal.sim.integrators import ExplicitRK

HERE = Path(__file__).parent
FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader")
#: Scenarios also stored under the earlier reading, as ``NAME+reading-2026-12``.
EARLIER_READING = ("thesis/3.7.2", "thesis/4.3.2")
READING_OVERLAY = "overlays/reading-2026-12"
RECORD_EVERY = 100  # one sample per second at dt = 0.01: small file, every part of each run covered


def window(problem):  # type: ignore[no-untyped-def]
    """The problem cut to its last switching event plus 1.5 s (at least 2 s)."""
    last = max([problem.t0, *problem.event_times()])
    return dataclasses.replace(problem, t_final=min(problem.t_final, max(problem.t0 + 2.0, last + 1.5)))


def main() -> None:
    index: list[dict[str, object]] = []
    specs: dict[str, object] = {}
    arrays: dict[str, np.ndarray] = {}
    sources = [(name, name, ()) for name in bundled_names()]
    sources += [(f"{name}+reading-2026-12", name, (READING_OVERLAY,)) for name in EARLIER_READING]
    for name, scenario, overlays in sources:
        loaded = load_scenario(scenario, overlays)
        if any(run.problem.has_network for case in loaded.cases for run in build_runs(case.spec, loaded.source, case.label)):
            continue
        for case in loaded.cases:
            spec_key = f"{name}|{case.label}"
            specs[spec_key] = case.spec.model_dump(mode="json")
            for k, run in enumerate(build_runs(case.spec, loaded.source, case.label)):
                if not isinstance(run.integrator, ExplicitRK):
                    continue
                p = window(run.problem)
                res = simulate(p, integrator=run.integrator, record_every=RECORD_EVERY,
                               divergence_threshold=run.divergence_threshold, engine="numpy")  # fmt: skip
                key = f"r{len(index)}"
                index.append({"key": key, "scenario": name, "case": case.label, "run": k, "label": run.label,
                              "status": res.status, "t_final": p.t_final, "spec_key": spec_key})  # fmt: skip
                for f in FIELDS:
                    arrays[f"{key}/{f}"] = getattr(res, f)
    np.savez_compressed(HERE / "golden_bundled.npz", **arrays)
    index_json = {"record_every": RECORD_EVERY, "fields": FIELDS, "specs": specs, "runs": index}
    (HERE / "golden_bundled.json").write_text(json.dumps(index_json, indent=0, sort_keys=True))


if __name__ == "__main__":
    main()
