"""Every bundled scenario: the compiled engines reproduce the numpy reference (1e-9).

Each run is cut to its last switching event (fault onset, FDI report) plus 1.5 s, at least
2 s, so that faults and fault-tolerant switching are inside the compared window while the
numpy reference stays affordable.  A scenario with a communication network (``comm/*``:
cases x schemes with the same code path) is compared on one diagonal of its runs, every
scheme once and every case at least once where there are as many schemes; the network's
features one by one are in ``tests/test_network_compiled.py``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shoal.scenarios.loader import bundled_names, load_scenario
from shoal.sim import simulate
from shoal.sim.integrators import ExplicitRK
from shoal.study.runner import all_runs

pytest.importorskip("numba")

from shoal.sim import fast, throughput

FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader")


@pytest.mark.parametrize("name", bundled_names())
def test_engines_agree_on_bundled_scenario(name: str) -> None:
    compared = 0
    runs = all_runs(load_scenario(name))
    if any(r.problem.has_network for r in runs):
        schemes = sorted({r.scheme for r in runs}, key=[r.scheme for r in runs].index)
        cases = sorted({r.case for r in runs}, key=[r.case for r in runs].index)
        runs = [r for r in runs if cases.index(r.case) % len(schemes) == schemes.index(r.scheme) % len(cases)]
    for run in runs:
        p = run.problem
        if not isinstance(run.integrator, ExplicitRK):
            continue  # adaptive runs: numpy only
        last = max([p.t0, *p.event_times()])
        p = dataclasses.replace(p, t_final=min(p.t_final, max(p.t0 + 2.0, last + 1.5)))
        ref = simulate(p, integrator=run.integrator, record_every=10, divergence_threshold=run.divergence_threshold,
                       engine="numpy")  # fmt: skip
        engines = []
        if fast.unsupported_reason(p, run.integrator) is None:
            engines.append("numba")
        if throughput.unsupported_reason_many([p], run.integrator) is None:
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
        pytest.skip(f"{name}: no compiled engine supports its runs (numpy only)")
