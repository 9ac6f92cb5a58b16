"""Actuator faults, the FDI model's reports and the fault-tolerant compensation in the SIMD lane kernel.

Every fault mode of Table 2.2 (loss of effectiveness in the body and the earth frame, float,
lock-in-place, hard-over with saturation) and every kind of FDI report (perfect, delayed, wrong
severity, wrong isolation, none) under the three FTC schemes (per agent, and the stacked centralized
one) agrees with the numpy reference to 1e-9; a problem's numbers do not depend on its batch mates
(faulty and healthy problems mixed, vs each alone); a stepped faulty batch is the whole run to the bit;
what the lanes cannot hold is refused with its reason.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from shoal import sim
from shoal.api import Scenario
from shoal.faults import ActuatorFault, FaultyActuators
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim import simulate

pytest.importorskip("numba")

from shoal.sim.batch import simulate_batch
from shoal.sim.engines import simd_driver
from shoal.sim.stepping import SimdRuns

FIELDS = ("eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader", "t")
SIGNALS = ("eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u")
LIMITS = [[-400.0, 400.0], [-400.0, 400.0], [-150.0, 150.0]]

#: name -> the values set on thesis/4.3.2 (faults at 1 s, reports from 1.5 s, runs of 2.5 s)
VARIANTS: dict[str, dict[str, Any]] = {
    "loe, perfect FDI, delayed": {
        "faults": [{"agent": 1, "kind": "loe", "severity": 0.6, "onset": 1.0},
                   {"agent": 4, "actuator": ["surge", "yaw"], "kind": "loe", "severity": 0.65, "onset": 1.0},
                   {"agent": 4, "actuator": "surge", "kind": "loe", "severity": 0.3, "onset": 1.0}],
        "fdi.delay": 0.5,
    },
    "loe in the earth frame": {
        "faults": [{"agent": 2, "kind": "loe", "severity": 0.5, "onset": 1.0}],
        "fault_model.frame": "earth",
        "fdi.delay": 0.5,
    },
    "float, lock-in-place, hard-over, saturation": {
        "faults": [{"agent": 1, "kind": "loe", "severity": 0.6, "onset": 1.0},
                   {"agent": 2, "actuator": "sway", "kind": "float", "onset": 1.0},
                   {"agent": 3, "actuator": ["surge", "yaw"], "kind": "lock", "onset": 1.2},
                   {"agent": 5, "actuator": "yaw", "kind": "hard_over", "hard_over": "min", "onset": 1.5}],
        "fault_model.limits": LIMITS,
        "fdi.delay": 0.5,
    },
    "wrong severity, wrong isolation": {
        "faults": [{"agent": 1, "kind": "loe", "severity": 0.6, "onset": 1.0}],
        "fdi.mode": "reports",
        "fdi.reports": [{"agent": 1, "detected_at": 1.5, "severity": [0.3, 0.0, 0.8]},
                        {"agent": 3, "detected_at": 1.7, "severity": 0.4}],
    },
    "no report": {
        "faults": [{"agent": 1, "kind": "loe", "severity": 0.6, "onset": 1.0}],
        "fdi.mode": "none",
    },
}  # fmt: skip


def _problems(values: dict[str, Any], t_final: float = 2.5) -> list[Any]:
    """The three schemes' problems of thesis/4.3.2 with ``values`` (dotted keys into the scenario) set."""
    raw = copy.deepcopy(load_scenario("thesis/4.3.2").raw)
    for key, v in {"simulation.t_final": t_final, "metrics.steady_window": t_final / 4, **values}.items():
        *path, last = key.split(".")
        node = raw
        for part in path:
            node = node.setdefault(part, {})
        node[last] = v
    s = Scenario(load_raw(raw, "thesis/4.3.2"))
    return [s.problem(case=s.cases[0], scheme=k) for k in ("semi_desired", "centralized", "decentralized")]


def _close(a: Any, b: Any, label: str) -> None:
    for f in FIELDS:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=1e-9, atol=1e-9, err_msg=f"{label}: {f}")


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_the_lanes_agree_with_numpy_on_every_fault_mode_and_report(variant: str) -> None:
    for p in _problems(VARIANTS[variant]):
        assert simd_driver.unsupported_reason_many([p]) is None
        ref = simulate(p, record_every=5, engine="numpy")
        got = simulate(p, record_every=5, engine="simd")
        # the stacked compensation switched on during the start's transients may diverge: then both at one step
        assert got.metadata["engine"] == "simd" and ref.status == got.status and ref.t_diverged == got.t_diverged
        _close(got, ref, f"{variant} {p.controller.scheme}")
        assert not np.array_equal(got.tau, got.tau_applied)  # the actuator stage is in the loop


def test_a_problems_numbers_do_not_depend_on_its_batch_mates(batch_mates_do_not_matter: Callable[..., Any]) -> None:
    faulty = _problems(VARIANTS["float, lock-in-place, hard-over, saturation"]) + _problems(
        VARIANTS["wrong severity, wrong isolation"]
    )
    healthy = _problems({"faults": [], "ftc.enabled": False})
    mixed = [faulty[0], healthy[0], faulty[1], faulty[2], healthy[1], faulty[3], healthy[2], faulty[4], faulty[5]]
    mixed = mixed + [sim.with_values(p, {"eta0": np.asarray(p.eta0) + 0.3}) for p in mixed]  # two lanes groups
    batch_mates_do_not_matter(mixed, FIELDS)


def test_a_stepped_faulty_batch_is_the_whole_run_to_the_bit() -> None:
    probs = _problems(VARIANTS["float, lock-in-place, hard-over, saturation"], t_final=2.0)
    probs = probs + [sim.with_values(p, {"eta0": np.asarray(p.eta0) - 0.2}) for p in probs]
    whole = simd_driver.simulate_many(probs)
    assert whole is not None
    state = sim.init(probs, engine="simd")
    assert {type(g) for g in state.stacks} == {SimdRuns} and not state.singles  # a group per scheme structure
    k = 0
    for steps in (1, 99, 20, 1, 50, 29):  # windows across the onsets (1.0, 1.2, 1.5 s) and the reports
        state, out = sim.advance(probs, state, steps=steps)
        k += steps
        for name in SIGNALS:
            assert np.array_equal(getattr(out, name), np.stack([getattr(r, name)[k] for r in whole])), (name, k)


def test_a_sweep_batch_of_the_faulty_scenario_runs_in_the_lanes() -> None:
    probs = [dataclasses.replace(p, t_final=1.0) for p in _problems({}, t_final=100.0)]  # as bundled, cut short
    out = simulate_batch(probs * 3, signals=["eta", "tau_applied"])
    assert {r.metadata["engine"] for r in out} == {"simd"}


def test_what_the_lanes_cannot_hold_is_refused_with_its_reason() -> None:
    p = _problems(VARIANTS["no report"], t_final=2.0)[0]
    two = FaultyActuators(6, (ActuatorFault(1, (0,), "loe", 2.0, 0.5), ActuatorFault(1, (0, 1), "loe", 3.0, 0.3)))
    why = simd_driver.unsupported_reason_many([dataclasses.replace(p, actuator=two)])
    assert why is not None and "different onsets on one actuator" in why
    forced = FaultyActuators(6, (ActuatorFault(2, (2,), "float", 2.0), ActuatorFault(2, (2,), "lock", 3.0)))
    why = simd_driver.unsupported_reason_many([dataclasses.replace(p, actuator=forced)])
    assert why is not None and "two float / lock-in-place / hard-over faults on one actuator" in why
