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
from shoal.faults.remus_faults import FdiSpec, FdiState, RemusFault, fault_numbers, numbers
from shoal.scenarios.path_section import build_path_scenario, load_path_scenario
from shoal.sim.engines import remus_control as rc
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
        fl.fdi, fl.navs, fl.fdi_numbers = [FdiState(expected=[0.0, 0.0, 0.0]) for _ in range(2)], None, None
        return fl

    a, b = fleet(), fleet()
    rows = [fault_numbers(f) for f in faults]
    fdi = FdiSpec(persistence=0.5, arm_time=0.0, speed_threshold=0.05)  # isolates within the 2 s
    sc = sc.with_changes(fdi=fdi)
    plant = pf.fleet_plant(plants, rows, fdi.params, sc.autopilot.speed.rpm_per_speed)
    new_a, new_b = [], []
    for k in range(40):
        t = k * sc.dt
        cmds = [(0.1 * math.sin(t), -0.1 * math.cos(t), 1300.0 - 50 * k), (0.2, 0.0, 1000.0)]
        pf._plant(sc, plants, rows, a, t, cmds)
        new_a += pf._fdi(sc, plants, a, t + sc.dt, cmds, faults)
        new_b += pf._plant_compiled(sc, plant, b, t, cmds)
    for x, y in ((a.eta, b.eta), (a.nu, b.nu), (a.act, b.act)):
        np.testing.assert_allclose(np.array(y), np.array(x), rtol=STEP_RTOL, atol=1e-12)
    assert new_a == new_b and [(s.isolated, s.isolated_at) for s in a.fdi] == [(s.isolated, s.isolated_at) for s in b.fdi]
    assert b.fdi_numbers is not None  # the compiled engine's FDI state
    np.testing.assert_allclose(b.fdi_numbers, np.array([numbers(st) for st in a.fdi]), rtol=STEP_RTOL, atol=1e-12)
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


def test_the_delay_model_of_fdi_isolates_at_the_same_step_on_both_engines(survey: Any) -> None:
    """The thesis' imperfect FDI (a delay after the true onset) in the compiled plant as in the numpy loop: the faulty
    vehicle isolated ``delay`` s after the onset and dropped out."""
    sc = survey.with_changes(t_final=370.0, fdi=FdiSpec(model="model", delay=2.5))
    a, b = (pf.run_path_following(sc.with_changes(engine=e)) for e in ("numpy", "numba"))
    assert a.isolated == b.isolated == ("", "", "rudder", "", "")
    assert a.isolated_at[2] == b.isolated_at[2] == pytest.approx(362.5, abs=0.051)
    np.testing.assert_array_equal(a.active, b.active)
    np.testing.assert_allclose(b.eta, a.eta, rtol=0, atol=RUN_ATOL)


def test_a_diverging_vehicle_is_named_on_both_engines(survey: Any) -> None:
    sc = survey.with_changes(vehicles=survey.vehicles[:3])
    plants = tuple(v.params for v in sc.vehicles)
    for engine in ("numpy", "numba"):
        fl = pf._Fleet.__new__(pf._Fleet)
        fl.eta = [(0.0,) * 6, (0.0, 0.0, 0.0, 0.0, 0.0, math.nan), (0.0,) * 6]
        fl.nu, fl.act, fl.stuck = [(1.0,) + (0.0,) * 5] * 3, [(0.0, 0.0, 1000.0)] * 3, [math.nan] * 3
        fl.fdi, fl.navs, fl.fdi_numbers = [FdiState(expected=[0.0, 0.0, 0.0]) for _ in range(3)], None, None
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


# ---------------------------------------------------------------- the compiled guidance and autopilots


def _random_fleet(rng: np.random.Generator, n: int, wp: np.ndarray) -> pf._Fleet:
    """A fleet strewn along the path ``wp`` (some past waypoints, some off the track), moving, with autopilot and
    guidance states part-way through a run."""
    from shoal.models import guidance as gd
    from shoal.models.autopilots import AutopilotState

    fl = pf._Fleet.__new__(pf._Fleet)
    pts = wp[rng.integers(0, len(wp) - 1, n)] + rng.normal(0, 15, (n, 3))
    fl.seen_eta = [(*p, *rng.uniform(-0.2, 0.2, 2), rng.uniform(-math.pi, math.pi)) for p in pts.tolist()]
    fl.seen_nu = [tuple(rng.uniform(-1, 1, 6) * (0.3, 0.1, 0.1, 0.02, 0.02, 0.05) + (1.5, 0, 0, 0, 0, 0)) for _ in range(n)]
    fl.eta = [tuple(np.add(e, rng.normal(0, 1, 6) * (2, 2, 1, 0, 0, 0.01))) for e in fl.seen_eta]
    fl.gst = [gd.GuidanceState(int(rng.integers(0, 2)), rng.normal(0, 0.05), rng.normal(0, 0.02)) for _ in range(n)]
    fl.ast = [AutopilotState(*rng.normal(0, 0.3, 8)) for _ in range(n)]
    fl.u_int = rng.normal(0, 1, n)
    fl.paths = [tuple(map(tuple, (wp + rng.normal(0, 5, 3)).tolist())) for _ in range(n)]
    fl.path_array, fl.navs, fl.guidance_numbers, fl.autopilot_numbers = None, None, None, None
    fl.active = np.array([True, False, True, True, False, True][:n])
    return fl


@pytest.mark.parametrize("variant", ["los-pid", "alos-smc-vertical", "navigating"])
def test_the_compiled_guidance_and_autopilots_are_the_numpy_ones(survey: Any, variant: str) -> None:
    """From the same random fleet (vehicles past waypoints, off the track, out of the formation): the same legs,
    outputs, path variables, commands and states, to rounding, over 30 steps of both engines' guidance and autopilots
    (LOS with the PID heading law; ALOS with the sliding-mode law and the vertical LOS; the guidance at the truth of a
    navigating fleet)."""
    import copy
    import dataclasses

    from shoal.formation import path_coordination as pc

    sc = survey.with_changes(engine="numpy")
    if variant == "alos-smc-vertical":
        ap = sc.autopilot
        sc = sc.with_changes(guidance=dataclasses.replace(sc.guidance, adaptive=True, adaptation_gain=0.05),
                             autopilot=dataclasses.replace(ap, heading=dataclasses.replace(ap.heading, law="smc")),
                             vertical="los")  # fmt: skip
    rng = np.random.default_rng(11)
    a = _random_fleet(rng, sc.n, sc.waypoints)
    if variant == "navigating":
        a.navs = ()  # what the guidance reads of a navigating fleet: that there is one (its truth computed apart)
    b = copy.deepcopy(a)
    starts, _ = pc.progress_starts(sc.waypoints, sc.guidance.acceptance_radius)
    d = np.diff(sc.waypoints, axis=0)
    units = d / np.linalg.norm(d, axis=1)[:, None]
    stop = [False, True, False, False, False]
    for k in range(30):
        u_d = 1.5 + 0.2 * np.sin(0.3 * k + np.arange(sc.n))
        sa = pf._guidance(sc, a, starts, units, record=True)
        sb = pf._guidance_compiled(sc, b, starts, units, record=True, packed=rc.pack_los(sc.guidance.params))
        assert b.guidance_numbers is not None  # the compiled engine's state
        assert [g.leg for g in a.gst] == b.guidance_numbers[:, 0].tolist()
        np.testing.assert_allclose(b.guidance_numbers[:, 1:], np.array(a.gst)[:, 1:], rtol=STEP_RTOL, atol=1e-12)
        for x, y in ((sa.out, sb.out), (sa.true_out, sb.true_out)):
            assert [o.finished for o in x] == [o.finished for o in y]
            np.testing.assert_allclose(np.array(y, dtype=float), np.array(x, dtype=float), rtol=STEP_RTOL, atol=1e-12)
        for x, y in ((sa.s, sb.s), (sa.s_rate, sb.s_rate), (sa.true_s, sb.true_s)):
            np.testing.assert_allclose(y, x, rtol=STEP_RTOL, atol=1e-12)
        ca, cb = (
            pf._commands(sc, a, sa, u_d, stop),
            pf._commands_compiled(sc, b, sb, u_d, stop, packed=rc.pack_autopilot(sc.autopilot.params)),
        )
        np.testing.assert_allclose(np.array(cb), np.array(ca), rtol=STEP_RTOL, atol=1e-12)
        assert b.autopilot_numbers is not None
        np.testing.assert_allclose(b.autopilot_numbers, np.array(a.ast), rtol=STEP_RTOL, atol=1e-12)
        np.testing.assert_allclose(b.u_int, a.u_int, rtol=STEP_RTOL, atol=1e-12)
        for fl in (a, b):  # move on so the next step's guidance sees new poses
            fl.seen_eta = [tuple(np.add(e, np.array(n) * 0.5)) for e, n in zip(fl.seen_eta, fl.seen_nu, strict=True)]
            fl.eta = [tuple(np.add(e, np.array(n) * 0.5)) for e, n in zip(fl.eta, fl.seen_nu, strict=True)]
    assert ca[1][2] == cb[1][2] == 0.0  # out of the formation with its stern plane failed: the propeller stopped
    assert any(g.leg > 0 for g in a.gst)  # some vehicle switched legs on the way


def test_the_gains_as_numbers_are_the_gains() -> None:
    """``params`` of the validated gains: the PID's gains placed by ``pid()``, the limits in radians, the law a flag."""
    import dataclasses

    from shoal.models import guidance as gd
    from shoal.vehicles.remus_autopilot import AutopilotGains, HeadingGains

    g = AutopilotGains(heading=HeadingGains(law="smc", rudder_limit_deg=20.0))
    h = g.params.heading
    assert h.smc and (h.kp, h.kd, h.ki) == g.heading.pid() and h.rudder_limit == math.radians(20.0)
    assert g.params.depth.stern_limit == math.radians(g.depth.stern_limit_deg) and g.params.speed == tuple(
        getattr(g.speed, f) for f in ("speed", "rpm_per_speed", "kp", "ki", "rpm_limit")
    )
    los = gd.LosGains(adaptive=True)
    assert los.params._fields == tuple(f.name for f in dataclasses.fields(los))
    assert tuple(los.params) == tuple(getattr(los, f) for f in los.params._fields)
    # what the kernels are passed, rebuilt as they rebuild it (plain Python here)
    assert rc._k_los(rc.pack_los(los.params)) == los.params and rc._k_autopilot(rc.pack_autopilot(g.params)) == g.params
    fdi = FdiSpec(model="model").params
    assert rp._k_fdi(rp.pack_fdi(fdi)) == fdi and type(rp._k_fdi(rp.pack_fdi(fdi)).model) is int
