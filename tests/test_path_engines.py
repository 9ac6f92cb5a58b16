"""The compiled REMUS 100 fleet plant (``path_following.engine = "numba"``) against the numpy loop: the packed
model, one step with every fault kind across its onset, whole runs (the same isolation, the poses to rounding),
divergence and the key's bad values."""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shoal.errors import SimulationError
from shoal.faults.remus_faults import RemusFault, fault_numbers
from shoal.scenarios.path_section import build_path_scenario, load_path_scenario
from shoal.sim.engines import remus_plant as rp
from shoal.study import path_following as pf

#: Agreement of the two engines: numba's libm sin/cos/exp and integer powers against numpy's own loops on floats
#: differ in the last bits; over a step that is 1e-15 relative, over a 200 s run of the survey 1e-12 m (1e-9 taken).
STEP_RTOL, RUN_ATOL = 1e-12, 1e-9


@pytest.fixture(scope="module")
def survey() -> Any:
    return load_path_scenario("remus/survey")


def test_a_packed_vehicle_rebuilds_the_model(survey: Any) -> None:
    p = survey.vehicles[0].with_current(*survey.current).params
    row = rp.pack_remus(p)
    assert row.shape == (rp.N_REMUS,) and rp._k_remus(row) == p
    other = survey.vehicles[0].params  # no current: the rows differ where the model does
    assert rp._k_remus(rp.pack_remus(other)) == other and not np.array_equal(rp.pack_remus(other), row)


FAULTS = [
    RemusFault(0, "rudder", "stuck", onset=1.02),
    RemusFault(0, "rudder", "stuck", onset=0.0, angle_deg=6.0),
    RemusFault(0, "stern_plane", "hard_over", onset=1.0, angle_deg=-2.0),
    RemusFault(0, "stern_plane", "hard_over", onset=0.5),
    RemusFault(0, "propeller", "loe", onset=1.0, severity=0.6),
]


@pytest.mark.parametrize("fault", [None, *FAULTS], ids=lambda f: "healthy" if f is None else f"{f.actuator}-{f.kind}")
def test_the_compiled_step_is_the_numpy_step_with_every_fault(survey: Any, fault: RemusFault | None) -> None:
    """Both plants from the same state over 40 steps of 0.05 s across the fault's onset: the same actuator that
    sticks at the same angle, the states to rounding."""
    sc = survey.with_changes(vehicles=survey.vehicles[:2], engine="numpy")
    plants = tuple(v.with_current(*sc.current).params for v in sc.vehicles)
    faults = [fault, None]
    rng = np.random.default_rng(3)
    state = {
        "eta": [tuple(rng.uniform(-1, 1, 6) * (5, 5, 5, 0.1, 0.1, 1)) for _ in range(2)],
        "nu": [tuple(rng.uniform(-1, 1, 6) * (1.5, 0.2, 0.2, 0.05, 0.05, 0.1) + (1.5, 0, 0, 0, 0, 0)) for _ in range(2)],
        "act": [(0.05, -0.03, 1000.0), (-0.02, 0.01, 1200.0)],
    }

    def fleet() -> pf._Fleet:
        fl = pf._Fleet.__new__(pf._Fleet)
        fl.eta, fl.nu, fl.act, fl.stuck = list(state["eta"]), list(state["nu"]), list(state["act"]), [math.nan] * 2
        return fl

    a, b = fleet(), fleet()
    rows = [fault_numbers(f) for f in faults]
    plant = pf.fleet_plant(plants, rows)
    for k in range(40):
        t = k * sc.dt
        cmds = [(0.1 * math.sin(t), -0.1 * math.cos(t), 1300.0 - 50 * k), (0.2, 0.0, 1000.0)]
        pf._plant(sc, plants, rows, a, t, cmds)
        pf._plant_compiled(sc, plant, b, t, cmds)
    for x, y in ((a.eta, b.eta), (a.nu, b.nu), (a.act, b.act)):
        np.testing.assert_allclose(np.array(y), np.array(x), rtol=STEP_RTOL, atol=1e-12)
    assert math.isnan(a.stuck[0]) == math.isnan(b.stuck[0]) == (fault is None or fault.actuator == "propeller")
    if fault is not None and fault.actuator != "propeller":
        j = fault.index
        assert b.act[0][j] == a.act[0][j] and b.stuck[0] == a.stuck[0]  # the held fin, to the bit: copied, not computed


def test_a_run_on_either_engine_isolates_the_same_fault_and_agrees(survey: Any) -> None:
    short = survey.with_changes(t_final=400.0)
    a = pf.run_path_following(short.with_changes(engine="numpy"))
    b = pf.run_path_following(short.with_changes(engine="numba"))
    assert a.isolated == b.isolated == ("", "", "rudder", "", "")
    np.testing.assert_array_equal(a.isolated_at, b.isolated_at)
    np.testing.assert_array_equal(a.active, b.active)
    np.testing.assert_allclose(b.eta, a.eta, rtol=0, atol=RUN_ATOL)
    np.testing.assert_allclose(b.actual, a.actual, rtol=1e-9, atol=RUN_ATOL)
    c = pf.run_path_following(short.with_changes(engine="auto"))
    np.testing.assert_array_equal(c.eta, b.eta)  # auto is numba, and a run repeats to the bit


def test_a_diverging_vehicle_is_named_on_both_engines(survey: Any) -> None:
    sc = survey.with_changes(vehicles=survey.vehicles[:3])
    plants = tuple(v.params for v in sc.vehicles)
    for engine in ("numpy", "numba"):
        fl = pf._Fleet.__new__(pf._Fleet)
        fl.eta = [(0.0,) * 6, (0.0, 0.0, 0.0, 0.0, 0.0, math.nan), (0.0,) * 6]
        fl.nu, fl.act, fl.stuck = [(1.0,) + (0.0,) * 5] * 3, [(0.0, 0.0, 1000.0)] * 3, [math.nan] * 3
        cmds = [(0.0, 0.0, 1000.0)] * 3
        with pytest.raises(SimulationError, match=r"vehicle 2 diverged at t = 0\.05 s; reduce path_following\.dt"):
            if engine == "numpy":
                pf._plant(sc, plants, [fault_numbers(None)] * 3, fl, 0.0, cmds)
            else:
                pf._plant_compiled(sc, pf.fleet_plant(plants, [fault_numbers(None)] * 3), fl, 0.0, cmds)


def test_the_engine_key_is_read_and_a_bad_one_is_named(
    path_scenario_raw: Callable[..., dict[str, Any]], refuses_path_input: Callable[..., None], tmp_path: Path
) -> None:
    raw = partial(path_scenario_raw, depth=2)
    assert build_path_scenario(raw(), "t").engine == "auto"
    assert build_path_scenario(raw(engine="numpy"), "t").engine == "numpy"
    run = pf.PathStepper(build_path_scenario(raw(engine="numpy"), "t"))
    assert run.compiled is None and pf.PathStepper(build_path_scenario(raw(), "t")).compiled is not None
    refuses_path_input(raw(engine="fortran"), "path_following.engine", tmp_path)


def test_a_module_compiled_apart_computes_what_it_does_and_leaves_it_as_it_is() -> None:
    import inspect

    from shoal.models import fossen6 as f6
    from shoal.models.compiled import separately_compiled

    f6c = separately_compiled("shoal.models.fossen6")
    eta, nu = (1.0, 2.0, 3.0, 0.1, -0.2, 2.5), (1.5, 0.1, -0.05, 0.01, 0.02, -0.03)
    np.testing.assert_allclose(f6c.euler_kinematics(eta, nu), f6.euler_kinematics(eta, nu), rtol=1e-14, atol=1e-15)
    assert f6c.euler_kinematics.py_func.__code__ is f6.euler_kinematics.__code__  # the same source, compiled
    assert inspect.isfunction(f6.euler_kinematics) and f6c.Hull6 is f6.Hull6  # the module and its classes untouched
