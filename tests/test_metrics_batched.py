"""The stacked metrics of shoal.metrics.batched against the per-run reference of shoal.metrics.definitions."""

from __future__ import annotations

import dataclasses
import textwrap
from typing import Any

import numpy as np
import pytest

from shoal.metrics.batched import batched_metrics, max_after, settling_time, steady_state_error, team_rms_stacked
from shoal.metrics.definitions import MetricSpec, compute_metrics, team_rms
from shoal.scenarios.loader import load_raw, parse_toml
from shoal.sim.result import Result
from shoal.sim.simulate import simulate
from shoal.study.runner import all_runs

FAULTY = """
[scenario]
name = "test/batched-metrics"

[simulation]
t_final = 24.0
dt = 0.02
record_every = {record_every}

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]

[graph]
thesis = "G1"

[formation]
shape = "polygon"

[reference]
x = "9*cos(t/9)"
y = "t/3"

[fdi]
mode = "perfect"
delay = 1.5

[ftc]
enabled = true

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "decentralized"
ftc = {{ enabled = false }}

[[cases]]
label = "early"
[cases.set]
faults = [{{ agent = 1, kind = "loe", severity = 0.5, onset = 6.0 }}]

[[cases]]
label = "late"
[cases.set]
faults = [{{ agent = 2, kind = "loe", severity = 0.6, onset = 13.3 }},
          {{ agent = 3, kind = "loe", severity = 0.3, onset = 15.0 }}]
"""

HEALTHY_AND_DIVERGED = """
[scenario]
name = "test/batched-metrics-healthy"

[simulation]
t_final = 20.0
dt = 0.02
record_every = {record_every}
divergence_threshold = {threshold}

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]

[graph]
thesis = "G1"

[formation]
shape = "polygon"

[reference]
x = "9*cos(t/9)"
y = "t/3"

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "centralized"

[[schemes]]
id = "decentralized"
controller = {{ lambda1 = 3.0 }}
"""


def _results(text: str, **fmt: Any) -> list[Result]:
    loaded = load_raw(parse_toml(textwrap.dedent(text.format(**fmt)), "batched.toml"), "batched.toml")
    out = []
    for run in all_runs(loaded):
        out.append(
            simulate(
                run.problem,
                integrator=run.integrator,
                record_every=run.record_every,
                divergence_threshold=run.divergence_threshold,
                engine="numba",  # equal to numpy to the bit (test_engines_bundled), and ~20x faster on these short runs
            )
        )
    return out


@pytest.fixture(scope="module")
def results() -> list[Result]:
    """Fault runs (two onsets, with and without FDI/FTC), healthy runs, one diverged run; full and decimated recording."""
    out = _results(FAULTY, record_every=1) + _results(FAULTY, record_every=4)
    out += _results(HEALTHY_AND_DIVERGED, record_every=1, threshold=1e6) + _results(
        HEALTHY_AND_DIVERGED, record_every=3, threshold=1e6
    )
    diverged = _results(HEALTHY_AND_DIVERGED, record_every=1, threshold=1.5)
    assert any(r.status == "diverged" for r in diverged)
    return out + diverged


SPECS = [
    MetricSpec(),
    MetricSpec(settling_reference="final", steady_statistic="max", effort_signal="tau_earth"),
    MetricSpec(settling_reference="zero", steady_statistic="mean", effort_signal="u", error_reference="desired"),
    MetricSpec(steady_statistic="final", settling_band_absolute=0.05, recovery_band_absolute=0.0, steady_window=3.0),
]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"{s.settling_reference}-{s.steady_statistic}-{s.effort_signal}")
def test_batched_metrics_equal_the_per_run_reference(results: list[Result], spec: MetricSpec) -> None:
    kinds = {(r.status, r.metadata.get("t_fault") is not None, r.t.shape[0]) for r in results}
    assert any(k[0] == "diverged" for k in kinds) and any(k[1] for k in kinds) and len({k[2] for k in kinds}) >= 4
    batched = batched_metrics(results, spec, block=3)
    assert len(batched) == len(results)
    for k, r in enumerate(results):
        ref = compute_metrics(r, spec)
        got = batched[k]
        assert list(got) == list(ref), f"run {k}: metric names/order differ"
        for name, want in ref.items():
            assert got[name].shape == want.shape
            np.testing.assert_allclose(got[name], want, rtol=0, atol=1e-12, equal_nan=True, err_msg=f"run {k} {name}")
    # a fault run's recovery time is defined somewhere (the comparison is not only of NaNs)
    fault = [k for k, r in enumerate(results) if "recovery_time" in batched[k]]
    assert fault and any(np.isfinite(batched[k]["recovery_time"]).any() for k in fault)


def test_blocks_and_threads_do_not_change_the_numbers(results: list[Result]) -> None:
    spec = MetricSpec()
    one = batched_metrics(results, spec, block=1)
    many = batched_metrics(results, spec, block=64, threads=3)
    for a, b in zip(one, many, strict=True):
        for name in a:
            np.testing.assert_array_equal(a[name], b[name])


def test_per_run_fault_windows(results: list[Result]) -> None:
    """Runs with different fault onsets in one block: each uses its own window t >= t_fault."""
    spec = MetricSpec()
    fault = [r for r in results if r.metadata.get("t_fault") is not None and r.t.shape == results[0].t.shape]
    assert len({r.metadata["t_fault"] for r in fault}) >= 2
    moved = [dataclasses.replace(r, metadata={**r.metadata, "t_fault": 0.0}) for r in fault]
    a = batched_metrics(fault, spec)
    b = batched_metrics(moved, spec)
    assert any(not np.array_equal(x["max_error_after_fault"], y["max_error_after_fault"]) for x, y in zip(a, b, strict=True))
    for x, r in zip(b, moved, strict=True):
        np.testing.assert_array_equal(x["max_error_after_fault"], compute_metrics(r, spec)["max_error_after_fault"])


def test_team_rms_stacked_equals_team_rms() -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(size=(5, 4, 3))
    v[1, 2, 0] = np.nan
    v[2, :, 1] = np.nan
    got = team_rms_stacked(v)
    for m in range(v.shape[0]):
        np.testing.assert_array_equal(got[m], team_rms(v[m], axis=0))


def test_empty_result_is_refused(results: list[Result]) -> None:
    r = results[0]
    empty = dataclasses.replace(r, t=r.t[:0], eta=r.eta[:0])
    with pytest.raises(ValueError, match="no recorded samples"):
        batched_metrics([empty], MetricSpec())
    with pytest.raises(ValueError, match="block"):
        batched_metrics([r], MetricSpec(), block=0)


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"{s.settling_reference}-{s.steady_statistic}-{s.effort_signal}")
def test_one_pass_maxima_equal_the_stacked_reductions(results: list[Result], spec: MetricSpec) -> None:
    """The block's shared maxima (peak, envelope, steady window) are the stacked reductions to the bit."""
    same = [r for r in results if r.t.shape == results[0].t.shape and r.metadata.get("t_fault") is None]
    same = same or [r for r in results if r.t.shape == results[-1].t.shape]
    t = same[0].t
    err = np.stack([r.error(spec.error_reference) for r in same])
    dev = np.abs(err - err[:, -1:]) if spec.settling_reference == "final" else np.abs(err)
    want = {
        "settling_time": settling_time(t, dev, spec),
        "steady_state_error": steady_state_error(t, np.abs(err), spec),
        "max_error": max_after(t, np.abs(err)),
    }
    got = batched_metrics(same, spec, block=len(same))
    for name, value in want.items():
        for k in range(len(same)):
            np.testing.assert_array_equal(got[k][name], value[k], err_msg=f"run {k} {name}")
