"""The cold-start notice: which kernel a run needs, and the cache check that compiles nothing."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

import pytest

from shoal.scenarios.loader import bundled_names, load_scenario
from shoal.sim import cold_start, simulate
from shoal.sim.engines import blocks, scalar, simd_driver
from shoal.study.runner import all_runs

simulate_module = importlib.import_module("shoal.sim.simulate")  # the module, not the function of that name

pytest.importorskip("numba")


class _Used(Exception):
    pass


def _engine_used(run: object, monkeypatch: pytest.MonkeyPatch) -> str | None:
    """The engine ``simulate`` picks for a built run (each path replaced by a raise: nothing is simulated)."""

    def raiser(name: str):  # type: ignore[no-untyped-def]
        def f(*args: object, **kwargs: object) -> None:
            raise _Used(name)

        return f

    monkeypatch.setattr(simd_driver, "simulate_many", raiser("simd"))
    monkeypatch.setattr(scalar, "simulate_fast", raiser("scalar"))
    monkeypatch.setattr(blocks, "simulate_compiled", raiser("scalar"))  # a block's generated kernel too
    monkeypatch.setattr(simulate_module, "_simulate_fixed", raiser("numpy"))
    monkeypatch.setattr(simulate_module, "_simulate_adaptive", raiser("numpy"))
    try:
        simulate(run.problem, integrator=run.integrator, engine=run.engine)  # type: ignore[attr-defined]
    except _Used as used:
        return None if str(used) == "numpy" else str(used)
    raise AssertionError("simulate ran no engine")


@pytest.mark.parametrize("name", bundled_names())
def test_planned_kernel_is_the_one_simulate_uses(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    for run in all_runs(load_scenario(name)):
        planned = cold_start.planned_kernel(run.problem, run.integrator, run.engine)
        with monkeypatch.context() as m:
            assert _engine_used(run, m) == planned, run.label


def test_the_cache_check_compiles_nothing() -> None:
    before = dict(scalar._build_kernel().overloads)
    assert isinstance(cold_start.is_cached("scalar"), bool)
    assert dict(scalar._build_kernel().overloads) == before


def _long(runs: list[Any], t_final: float = 3600.0) -> list[Any]:
    """``runs`` made an hour long: long enough that ``auto`` compiles whatever kernel they need."""
    return [dataclasses.replace(r, problem=dataclasses.replace(r.problem, t_final=r.problem.t0 + t_final)) for r in runs]


def test_the_notice_names_the_cold_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    runs = _long(all_runs(load_scenario("thesis/3.7.2")) + all_runs(load_scenario("thesis/3.7.3")))  # 3.7.3's MD laws: scalar
    monkeypatch.setattr(cold_start, "is_loaded", lambda k: False)
    monkeypatch.setattr(cold_start, "is_cached", lambda k: k == "simd")
    assert cold_start.cold_start_notice(runs) == ("compiling the simulation kernel (scalar; first run only, about 30 s) ...")
    monkeypatch.setattr(cold_start, "is_cached", lambda k: False)
    assert "(simd, scalar; first run only, about 60 s)" in str(cold_start.cold_start_notice(runs))
    monkeypatch.setattr(cold_start, "is_cached", lambda k: True)
    assert cold_start.cold_start_notice(runs) is None


def test_short_runs_on_a_fresh_install_announce_no_compile(monkeypatch: pytest.MonkeyPatch) -> None:
    """One short run stays on numpy rather than compile for it; a sweep of many shares the compile and announces it."""
    monkeypatch.setattr(cold_start, "is_loaded", lambda k: False)
    monkeypatch.setattr(cold_start, "is_cached", lambda k: False)
    runs = _long(all_runs(load_scenario("thesis/3.7.2"))[:1], 2.0)
    assert cold_start.cold_start_notice(runs) is None
    assert "simd" in str(cold_start.cold_start_notice(runs, shared_by=10_000))


def test_the_notice_names_the_network_and_onboard_variants_with_their_times(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cold_start, "is_loaded", lambda k: False)
    monkeypatch.setattr(cold_start, "is_cached", lambda k: False)
    runs = _long(all_runs(load_scenario("comm/delay")))
    variants = {cold_start.planned_variant(r.problem, r.integrator, r.engine) for r in runs}
    assert "scalar+network" in variants
    notice = str(cold_start.cold_start_notice(runs))
    assert "scalar with the network" in notice and "about 30 s" not in notice
    seconds = sum(
        cold_start.COMPILE_SECONDS[v] for v in cold_start.cold_kernels((r.problem, r.integrator, r.engine) for r in runs)
    )
    assert seconds >= 95
    runs = _long(all_runs(load_scenario("env/current")))
    current = {cold_start.planned_variant(r.problem, r.integrator, r.engine) for r in runs}
    assert current == {"simd"}  # the SIMD lanes run currents
    runs = _long(all_runs(load_scenario("env/sensor-faults")))
    sensing = {cold_start.planned_variant(r.problem, r.integrator, r.engine) for r in runs}
    assert sensing <= {None, "scalar+onboard", "scalar+network+onboard"} and sensing - {None}


def test_the_cache_check_tells_the_scalar_variants_apart() -> None:
    none = "none"
    plain = tuple(["array"] * 9 + [none, none])
    network = tuple(["array"] * 9 + ["Tuple(array)", none])
    assert cold_start._is_variant(plain, "scalar") and not cold_start._is_variant(plain, "scalar+network")
    assert cold_start._is_variant(network, "scalar+network") and not cold_start._is_variant(network, "scalar")
    assert not cold_start._is_variant(network, "scalar+network+onboard")
    assert cold_start._is_variant(("x",), "scalar+onboard")  # cannot tell: cached
