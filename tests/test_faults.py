"""Actuator faults (Table 2.2), the FDI model and the fault-tolerant compensation (4.1-4.2)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.errors import ScenarioError
from shoal.faults.actuator import ActuatorFault, ActuatorLimits, FaultyActuators
from shoal.faults.fdi import FDIModel, FDIReport
from shoal.math.expr import Expression
from shoal.math.rotation import body_to_earth
from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim.simulate import simulate

TAU = np.array([[10.0, -4.0, 2.0], [5.0, 3.0, -1.0]])
ETA = np.array([[0.0, 0.0, 0.7], [1.0, 2.0, -1.2]])


def _stage(*faults: ActuatorFault, **kw: Any) -> FaultyActuators:
    return FaultyActuators(2, tuple(faults), **kw)


def test_loss_of_effectiveness_scales_only_after_onset() -> None:
    st = _stage(ActuatorFault(1, (0, 1, 2), "loe", onset=5.0, severity=0.6))
    assert np.array_equal(st(4.999, TAU, ETA), TAU)
    out = st(5.0, TAU, ETA)
    assert np.allclose(out[0], 0.4 * TAU[0])
    assert np.array_equal(out[1], TAU[1])  # the other agent is untouched


def test_time_varying_effectiveness_is_clipped_to_its_floor() -> None:
    st = _stage(ActuatorFault(2, (0,), "loe", onset=1.0, effectiveness=Expression("1 - 0.5*(t - 1)"), min_effectiveness=0.2))
    assert st(2.0, TAU, ETA)[1, 0] == pytest.approx(0.5 * TAU[1, 0])
    assert st(10.0, TAU, ETA)[1, 0] == pytest.approx(0.2 * TAU[1, 0])
    assert st(10.0, TAU, ETA)[1, 1] == TAU[1, 1]


def test_float_lock_and_hard_over() -> None:
    lim = ActuatorLimits(np.full((2, 3), -50.0), np.full((2, 3), 80.0))
    st = _stage(
        ActuatorFault(1, (0,), "float", onset=1.0),
        ActuatorFault(1, (1,), "lock", onset=1.0),
        ActuatorFault(2, (2,), "hard_over", onset=1.0, hard_over="min"),
        limits=lim,
    )
    st = st.at_event(1.0, TAU)  # the lock captures the commanded value at t_F
    later = TAU * 3.0
    out = st(2.0, later, ETA)
    assert out[0, 0] == 0.0
    assert out[0, 1] == TAU[0, 1]
    assert out[1, 2] == -50.0
    assert out[0, 2] == later[0, 2]  # healthy actuator, inside the limits
    assert out[1, 0] == 15.0  # healthy, commanded 15 < 80


def test_limits_saturate_healthy_commands() -> None:
    lim = ActuatorLimits(np.full((2, 3), -1.0), np.full((2, 3), 1.0))
    out = _stage(limits=lim)(0.0, TAU, ETA)
    assert np.all(np.abs(out) <= 1.0)


def test_earth_frame_equals_body_frame_for_uniform_severity_only() -> None:
    uni = ActuatorFault(1, (0, 1, 2), "loe", onset=0.0, severity=0.5)
    assert np.allclose(_stage(uni, frame="earth")(1.0, TAU, ETA), _stage(uni, frame="body")(1.0, TAU, ETA))
    surge = ActuatorFault(1, (0,), "loe", onset=0.0, severity=0.5)
    e = _stage(surge, frame="earth")(1.0, TAU, ETA)
    b = _stage(surge, frame="body")(1.0, TAU, ETA)
    assert not np.allclose(e[0], b[0])
    # the earth frame applies (I - F) to tau_eta = R tau (eq. 4.1.1)
    te = body_to_earth(ETA[:1, 2], TAU[:1])
    assert np.allclose(body_to_earth(ETA[:1, 2], e[:1])[0], te[0] * np.array([0.5, 1.0, 1.0]))


@pytest.mark.parametrize("sev", [-0.1, 1.0, 1.5])
def test_bad_severity_rejected(sev: float) -> None:
    with pytest.raises(ScenarioError, match="severity"):
        ActuatorFault(1, (0,), "loe", onset=1.0, severity=sev)


def test_fdi_reports_and_rejects_a_100_percent_estimate() -> None:
    fdi = FDIModel(3, (FDIReport(2, 25.0, (0.6, 0.6, 0.6)),))
    active, f = fdi.status(24.9)
    assert not active.any() and not f.any()
    active, f = fdi.status(25.0)
    assert active.tolist() == [False, True, False]
    assert f[1].tolist() == [0.6, 0.6, 0.6]
    with pytest.raises(ScenarioError, match="100%"):
        FDIReport(1, 1.0, (1.0, 0.0, 0.0))
    with pytest.raises(ScenarioError, match=r"agents are 1\.\.3"):
        FDIModel(3, (FDIReport(4, 1.0, (0.1, 0.1, 0.1)),))


def _ftc_raw(**over: Any) -> dict[str, Any]:
    raw: dict[str, Any] = {
        "scenario": {"name": "t/faults"},
        "simulation": {"t_final": 12.0, "dt": 0.02, "engine": "numpy"},
        "fleet": {"vehicles": ["thesis-model-1", "thesis-model-2", "thesis-model-2"], "initial_eta": "zero"},
        "graph": {"thesis": "G1", "pinned": "all"},
        "reference": {"x": "15*sin(t/8)", "y": "t/3", "psi": "0"},
        "faults": [{"agent": 2, "severity": 0.8, "onset": 4.0}],
        "fdi": {"mode": "perfect", "delay": 2.0},
        "ftc": {"enabled": True},
        "schemes": [{"id": "semi_desired"}],
    }
    raw.update(over)
    return raw


def _run(raw: dict[str, Any]):  # type: ignore[no-untyped-def]
    run = build_runs(load_raw(raw, "t").cases[0].spec, "t")[0]
    return run, simulate(run.problem, integrator=run.integrator, record_every=1, engine="numpy")


def test_compensation_is_zero_before_detection_and_only_on_reported_agents() -> None:
    run, res = _run(_ftc_raw())
    ctrl = run.problem.controller
    assert isinstance(ctrl, FaultTolerantDSC)
    k = 50  # t = 1 s, before t_c = 6 s
    comp = ctrl.compensation(float(res.t[k]), res.tau[k], res.eta[k] * 0 + 1.0, res.eta[k, :, 2])
    assert not comp.any()
    comp = ctrl.compensation(6.5, np.ones((3, 3)), np.ones((3, 3)), np.zeros(3))
    assert not comp[[0, 2]].any() and comp[1].any()


def test_faults_act_only_on_the_plant() -> None:
    _, res = _run(_ftc_raw())
    before = res.t < 4.0
    assert np.allclose(res.tau_applied[before], res.tau[before])
    after = res.t > 4.0  # a sample at t_F itself records the left limit (healthy)
    assert np.allclose(res.tau_applied[after][:, 1], 0.2 * res.tau[after][:, 1])
    assert np.allclose(res.tau_applied[after][:, [0, 2]], res.tau[after][:, [0, 2]])


def _reachable_types(obj: object, seen: set[int] | None = None) -> set[type]:
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return set()
    seen.add(id(obj))
    out: set[type] = {type(obj)}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            out |= _reachable_types(getattr(obj, f.name), seen)
    elif isinstance(obj, tuple | list):
        for x in obj:
            out |= _reachable_types(x, seen)
    return out


def test_the_controller_never_holds_the_true_fault() -> None:
    run, _ = _run(_ftc_raw(fdi={"mode": "reports", "reports": [{"agent": 3, "severity": 0.3}]}))
    types = _reachable_types(run.problem.controller)
    assert FDIModel in types
    assert not types & {FaultyActuators, ActuatorFault}
    assert FaultyActuators in _reachable_types(run.problem.actuator)


def test_fault_tolerant_control_reduces_the_error_of_the_faulty_agent() -> None:
    raw = _ftc_raw(
        simulation={"t_final": 30.0, "dt": 0.02, "engine": "numpy"}, faults=[{"agent": 2, "severity": 0.9, "onset": 4.0}]
    )
    _, with_ftc = _run(raw)
    _, without = _run({**raw, "ftc": {"enabled": False}})
    late = with_ftc.t >= 20.0
    e_ftc = np.abs(with_ftc.error("formation")[late, 1]).max()
    e_no = np.abs(without.error("formation")[late, 1]).max()
    assert e_ftc < e_no


def _bad(tmp_path: Path, text_over: dict[str, Any], match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as info:
        load_raw(_ftc_raw(**text_over), "bad.toml")
    assert "bad.toml" in str(info.value)


def test_bad_fault_specifications(tmp_path: Path) -> None:
    _bad(tmp_path, {"faults": [{"agent": 2, "severity": 1.2, "onset": 4.0}]}, r"faults\[0\]\.severity")
    _bad(tmp_path, {"faults": [{"agent": 9, "severity": 0.2, "onset": 4.0}]}, "agent 9 does not exist")
    _bad(tmp_path, {"fdi": {"mode": "reports", "reports": [{"agent": 2, "severity": 1.0}]}}, "100%")
    _bad(tmp_path, {"faults": [{"agent": 2, "kind": "hard_over", "onset": 4.0}]}, "limits")
    _bad(tmp_path, {"schemes": [{"id": "md_semi"}]}, "needs a built-in DSC scheme")


def test_every_chapter_4_scenario_loads_with_its_faults() -> None:
    for name, n_cases in [
        ("thesis/4.3.1", 6),
        ("thesis/4.3.2", 1),
        ("thesis/4.3.3.1", 6),
        ("thesis/4.3.3.2", 4),
        ("thesis/4.3.3.3", 6),
        ("thesis/4.3.3.4", 5),
    ]:
        loaded = load_scenario(name)
        assert len(loaded.cases) == n_cases
        assert all(c.spec.faults for c in loaded.cases)
