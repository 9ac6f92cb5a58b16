"""Every bundled scenario: the compiled engines reproduce the numpy reference (1e-9).

Each run is cut to its last switching event (fault onset, FDI report) plus 1.5 s, at least
2 s, so that faults and fault-tolerant switching are inside the compared window while the
numpy reference stays affordable.  A case whose resolved spec is the one stored in
``tests/data/golden_bundled.json`` is left to ``tests/test_golden.py``, which compares the
numpy engine and every compiled engine against the same stored numbers: running the numpy
reference here again would double the most expensive tests of the suite.  A scenario
with a communication network (``comm/*``: cases x schemes with the same code path) is
compared on one diagonal of its runs, every scheme once and every case at least once where
there are as many schemes; the network's features one by one are in
``tests/test_network_compiled.py``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shoal.scenarios.loader import bundled_names, load_scenario, validate
from shoal.sim import simulate
from shoal.sim.integrators import ExplicitRK
from shoal.study.runner import all_runs

pytest.importorskip("numba")

from shoal.sim.engines import scalar, simd_driver

FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader")


@cache
def _golden_specs() -> dict[str, object]:
    specs: dict[str, object] = json.loads((Path(__file__).parent / "data" / "golden_bundled.json").read_text())["specs"]
    return specs


def _covered_by_golden(name: str, case_label: str, spec: object) -> bool:
    stored = _golden_specs().get(f"{name}|{case_label}")
    return stored is not None and validate(stored, "golden").model_dump(mode="json") == spec.model_dump(mode="json")  # type: ignore[attr-defined]


def test_the_golden_file_covers_the_thesis_scenarios_as_bundled_today() -> None:
    """The dedupe below must not silently drop coverage: every thesis case is in the golden file as it is today."""
    for name in (n for n in bundled_names() if n.startswith("thesis/")):
        for case in load_scenario(name).cases:
            assert _covered_by_golden(name, case.label, case.spec), f"{name} {case.label!r}: run tests/data/make_golden.py"


@pytest.mark.parametrize("name", bundled_names())
def test_engines_agree_on_bundled_scenario(name: str, one_diagonal: Callable[..., list[Any]]) -> None:
    compared = 0
    loaded = load_scenario(name)
    covered = {c.label for c in loaded.cases if _covered_by_golden(name, c.label, c.spec)}
    runs = [r for r in all_runs(loaded) if r.case not in covered]  # the rest: tests/test_golden.py
    if any(r.problem.has_network or r.problem.has_onboard for r in runs):  # the numpy reference is slow there: a diagonal
        runs = one_diagonal(runs, lambda r: r.case, lambda r: r.scheme)
    for run in runs:
        p = run.problem
        if not isinstance(run.integrator, ExplicitRK):
            continue  # adaptive runs: numpy only
        last = max([p.t0, *p.event_times()])
        p = dataclasses.replace(p, t_final=min(p.t_final, max(p.t0 + 2.0, last + 1.5)))
        ref = simulate(p, integrator=run.integrator, record_every=10, divergence_threshold=run.divergence_threshold,
                       engine="numpy")  # fmt: skip
        engines = []
        if scalar.unsupported_reason(p, run.integrator) is None:
            engines.append("numba")
        if simd_driver.unsupported_reason_many([p], run.integrator) is None:
            engines.append("simd")
        for engine in engines:
            got = simulate(p, integrator=run.integrator, record_every=10, divergence_threshold=run.divergence_threshold,
                           engine=engine)  # type: ignore[arg-type]  # fmt: skip
            assert got.status == ref.status, (run.label, engine)
            for f in FIELDS:
                a, b = getattr(ref, f), getattr(got, f)
                scale = 1.0 + float(np.max(np.abs(a))) if a.size else 1.0
                err = float(np.max(np.abs(a - b))) if a.size else 0.0
                assert err <= 1e-9 * scale, f"{name} {run.label} {engine} {f}: max |d| = {err:.2e}"
            compared += 1
    if compared == 0:
        why = "every case is compared in tests/test_golden.py" if covered else "no compiled engine supports its runs (numpy only)"
        pytest.skip(f"{name}: {why}")
