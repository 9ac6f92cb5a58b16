"""Every bundled scenario in every engine against the stored numbers (1e-9).

``tests/data/golden_bundled.{json,npz}`` hold, for every fixed-step run of every bundled
scenario, the fully resolved scenario spec and the recorded arrays of the numpy engine
at the commit that created them (see ``tests/data/make_golden.py``).  The runs are
rebuilt from the stored specs, so a later change of a bundled file or a schema default
does not move the comparison; each run is cut to its last switching event plus 1.5 s.
The compiled engines are compared on every stored run, the numpy engine (seconds per run)
on one diagonal of each scenario's cases and schemes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import validate
from shoal.sim import simulate

DATA = Path(__file__).parent / "data"
RTOL = 1e-9


@cache
def golden() -> tuple[dict[str, Any], Any]:
    return json.loads((DATA / "golden_bundled.json").read_text()), np.load(DATA / "golden_bundled.npz")


def _scenarios() -> list[str]:
    index, _ = golden()
    return sorted({r["scenario"] for r in index["runs"]})


def _unsupported(problem: Any, integrator: Any, engine: str) -> str | None:
    from shoal.sim.engines import scalar, simd_driver

    if engine == "numba":
        return scalar.unsupported_reason(problem, integrator)
    return simd_driver.unsupported_reason_many([problem], integrator)


def _compare(name: str, engines: tuple[str, ...], pick: Callable[[list[Any]], list[Any]] | None = None) -> int:
    import dataclasses

    index, arrays = golden()
    compared = 0
    entries = [r for r in index["runs"] if r["scenario"] == name]
    for entry in entries if pick is None else pick(entries):
        spec = validate(index["specs"][entry["spec_key"]], "golden")
        run = build_runs(spec, "golden", entry["case"])[entry["run"]]
        assert run.label == entry["label"]
        p = dataclasses.replace(run.problem, t_final=entry["t_final"])
        for engine in engines:
            if engine != "numpy" and _unsupported(p, run.integrator, engine) is not None:
                continue
            got = simulate(p, integrator=run.integrator, record_every=index["record_every"],
                           divergence_threshold=run.divergence_threshold, engine=engine)  # type: ignore[arg-type]  # fmt: skip
            assert got.status == entry["status"], (entry["label"], engine)
            for f in index["fields"]:
                a, b = arrays[f"{entry['key']}/{f}"], getattr(got, f)
                assert a.shape == b.shape, f"{name} {entry['label']} {engine} {f}: shape {b.shape} != {a.shape}"
                scale = 1.0 + float(np.max(np.abs(a))) if a.size else 1.0
                err = float(np.max(np.abs(a - b))) if a.size else 0.0
                assert err <= RTOL * scale, f"{name} {entry['case']} {entry['label']} {engine} {f}: max |d| = {err:.2e}"
            compared += 1
    return compared


@pytest.mark.parametrize("name", _scenarios())
def test_compiled_engines_give_the_stored_numbers(name: str) -> None:
    pytest.importorskip("numba")
    if _compare(name, ("numba", "simd")) == 0:
        pytest.skip(f"{name}: no compiled engine supports its runs")


@pytest.mark.slow
@pytest.mark.parametrize("name", _scenarios())
def test_numpy_engine_gives_the_stored_numbers(name: str, one_diagonal: Callable[..., list[Any]]) -> None:
    """The numpy engine on one diagonal of the scenario's (case x scheme) runs: every scheme and every
    case at least once (the cases of a scenario differ in numbers, not in code paths).  The compiled
    engines above compare every run, and they agree with numpy to 1e-9 (tests/test_engines_bundled.py)."""
    assert _compare(name, ("numpy",), lambda es: one_diagonal(es, lambda e: e["case"], lambda e: e["run"])) > 0
