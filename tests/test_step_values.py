"""Per-episode / per-draw values given to ``init`` (``values=``) without rebuilding a problem.

A value set by dotted path at ``init`` gives the run that the scenario with the same value
gives (the same numbers as building the problem from the changed scenario), on both engines;
a batch takes one mapping for all or one per problem; bad paths and refused values name the
path and say what exists.
"""

from __future__ import annotations

import numpy as np
import pytest

import shoal
from shoal import sim
from shoal.errors import SimulationError

#: thesis/4.3.2's three faults at 2 s, detected 0.5 s later, inside a 3 s run
EARLY = {"faults[0].onset": 2.0, "faults[1].onset": 2.0, "faults[2].onset": 2.0, "fdi.delay": 0.5}


def _problem(name: str, scheme: str | None = None, **values: object) -> sim.FleetProblem:
    short = {"simulation.t_final": 3.0, "metrics.steady_window": 0.75, **(EARLY if name == "thesis/4.3.2" else {})}
    s = shoal.load(name).with_values({**short, **values})
    return s.problem(case=s.cases[0], scheme=scheme or s.schemes[0])


def _run_to_end(problem: sim.FleetProblem, engine: str, values: dict | None = None) -> sim.StepSignals:
    state = sim.init(problem, engine=engine, values=values)
    state, out = sim.advance(problem, state, steps=state.n_steps, record=True)
    return out


#: the scenario keys and the problem paths that set the same thing: the true faults (plant) and
#: what the FDI reports (the controller's knowledge: detected 0.5 s after the onset, as fdi.delay)
FAULT_SCENARIO = {"faults[0].onset": 1.0, "faults[0].severity": 0.3, "faults[1].onset": 1.0, "faults[2].onset": 1.0}
FAULT_PATHS = {
    "actuator.faults[0].onset": 1.0,
    "actuator.faults[0].severity": 0.3,
    "actuator.faults[1].onset": 1.0,
    "actuator.faults[2].onset": 1.0,
    "controller.fdi.reports[0].detected_at": 1.5,
    "controller.fdi.reports[0].severity": (0.3, 0.3, 0.3),
    "controller.fdi.reports[1].detected_at": 1.5,
    "controller.fdi.reports[2].detected_at": 1.5,
}


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_fault_values_at_init_equal_the_changed_scenario(engine: str) -> None:
    base = _problem("thesis/4.3.2")
    changed = _problem("thesis/4.3.2", **FAULT_SCENARIO)
    ref = _run_to_end(changed, engine)
    out = _run_to_end(base, engine, FAULT_PATHS)
    np.testing.assert_array_equal(out.tau_applied, ref.tau_applied)
    np.testing.assert_array_equal(out.eta, ref.eta)
    # and the value changed the run: the unchanged problem differs
    assert not np.array_equal(_run_to_end(base, engine).tau_applied, ref.tau_applied)


def test_gain_and_initial_state_values() -> None:
    p = _problem("thesis/3.7.2", "semi_desired")
    gains = p.controller.gains
    x0 = p.eta0 + 0.5
    state = sim.init(p, engine="numpy", values={"controller.gains.epsilon": 2.0 * gains.epsilon, "eta0": x0})
    assert state.problem.controller.gains.epsilon == 2.0 * gains.epsilon
    np.testing.assert_array_equal(state.outputs.eta, x0)
    assert p.controller.gains.epsilon == gains.epsilon  # the caller's problem is unchanged


def test_network_loss_value_changes_what_arrives() -> None:
    p = _problem("comm/delay")
    lossy = sim.with_values(p, {"network.default.loss": 0.5})
    assert lossy.network.default.loss == 0.5 and p.network.default.loss != 0.5
    a = _run_to_end(p, "numpy")
    b = _run_to_end(p, "numpy", {"network.default.loss": 0.5})
    assert not np.array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(b.tau, _run_to_end(lossy, "numpy").tau)


def test_batch_values_one_per_problem_and_one_for_all() -> None:
    p = _problem("thesis/4.3.2")
    onsets = [0.5, 1.0, 1.5, 2.0]
    per = [{"actuator.faults[0].onset": t} for t in onsets]
    state = sim.init([p] * 4, values=per)
    state, out = sim.advance([p] * 4, state, steps=250)
    for b, t in enumerate(onsets):
        one = sim.init(p, values=per[b])
        one, ref = sim.advance(p, one, steps=250)
        np.testing.assert_allclose(out.eta[b], ref.eta, rtol=0, atol=1e-12)
        assert (one.problem.actuator.faults[0].onset, t) == (t, t)
    same = sim.init([p] * 2, values={"actuator.faults[0].onset": 0.5})
    assert all(st.problem.actuator.faults[0].onset == 0.5 for st in same.singles.values()) or same.stacks


@pytest.mark.parametrize(
    ("values", "needle"),
    [
        ({"controler.gains": 1.0}, "did you mean 'controller'"),
        ({"actuator.faults[7].onset": 1.0}, "has 3 entries"),
        ({"actuator.faults[0].severity": 1.0}, "actuator.faults[0].severity"),
        ({"network.default.loss": 0.1}, "network is not set"),
        ({"eta0": np.full((6, 3), np.nan)}, "eta0"),
        ({"actuator..faults": 1.0}, "is not a dotted path"),
    ],
)
def test_bad_values_name_the_path(values: dict, needle: str) -> None:
    p = _problem("thesis/4.3.2")
    with pytest.raises(SimulationError, match=None) as info:
        sim.init(p, engine="numpy", values=values)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


def test_batch_values_of_the_wrong_length_are_refused() -> None:
    p = _problem("thesis/3.7.2", "semi_desired")
    with pytest.raises(SimulationError, match="2 mappings for 3 problems"):
        sim.init([p] * 3, values=[{}, {}])
    with pytest.raises(SimulationError, match="problem 1 of the batch"):
        sim.init([p] * 2, values=[{}, {"controller.nope": 1}])
