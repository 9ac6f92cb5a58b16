"""The step function on the SIMD lane kernel: a batch of fleets stepped in windows (faulty ones: test_simd_faults.py).

A stepped SIMD run equals one whole SIMD run to the bit (both layouts, every scheme, and on the packet
network), its ``tau_residual`` and ``tau`` inputs agree with the scalar kernel's to the engines' 1e-9,
what the receivers hold in the lanes is what they hold on the numpy engine, and what the SIMD kernel
does not run keeps the scalar path.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import shoal
from shoal import sim
from shoal.errors import SimulationError

pytest.importorskip("numba")

from shoal.sim.engines import simd_driver
from shoal.sim.stepping import SimdRuns, StackedRuns

SIGNALS = ("eta", "nu", "tau", "z1d", "z1d_dot", "u")


def _problem(name: str, scheme: str, t_final: float = 1.0):
    s = shoal.load(name).with_values({"simulation.t_final": t_final, "metrics.steady_window": t_final / 4})
    return s.problem(case=s.cases[0], scheme=scheme)


@pytest.mark.parametrize("scheme", ["semi_desired", "centralized", "decentralized"])
@pytest.mark.parametrize("B", [2, 9])  # slots layout (agents in lanes), lanes layout (a problem per lane)
def test_a_stepped_simd_run_is_the_whole_simd_run_to_the_bit(scheme: str, B: int) -> None:
    p = _problem("thesis/3.7.2", scheme)
    probs = [sim.with_values(p, {"eta0": np.asarray(p.eta0) + 0.1 * b}) for b in range(B)]
    whole = simd_driver.simulate_many(probs)
    assert whole is not None
    state = sim.init(probs, engine="simd")
    assert [type(g) for g in state.stacks] == [SimdRuns] and not state.singles and state.stacks[0].engine == "simd"
    for name in SIGNALS:
        assert np.array_equal(getattr(state.outputs, name), np.stack([getattr(r, name)[0] for r in whole]))
    k = 0
    for steps in (1, 1, 7, 40, 50):
        state, out = sim.advance(probs, state, steps=steps)
        k += steps
        assert np.array_equal(out.t, np.full(B, whole[0].t[k]))
        for name in SIGNALS:
            assert np.array_equal(getattr(out, name), np.stack([getattr(r, name)[k] for r in whole])), (name, k)
        assert np.array_equal(out.leader, np.stack([r.leader[k] for r in whole]))
    copy = pickle.loads(pickle.dumps(state))  # plain data: a stepped state pickles and resumes
    _, a = sim.advance(probs, state, steps=1)
    _, b = sim.advance(probs, copy, steps=1)
    assert np.array_equal(a.eta, b.eta) and np.array_equal(a.eta, np.stack([r.eta[k + 1] for r in whole]))


@pytest.mark.parametrize("port", ["tau_residual", "tau"])
def test_commands_from_outside_agree_with_the_scalar_kernel(port: str) -> None:
    p = _problem("thesis/3.7.2", "semi_desired", t_final=0.5)
    probs = [p] * 9
    fast, ref = sim.init(probs, engine="simd"), sim.init(probs, engine="numba")
    assert isinstance(fast.stacks[0], SimdRuns) and isinstance(ref.stacks[0], StackedRuns)
    rng = np.random.default_rng(3)
    for steps in (1, 3, 10):
        cmd = rng.uniform(-30, 30, (9, 6, 3))
        _, a = sim.advance(probs, fast, steps=steps, inputs={port: cmd})
        _, b = sim.advance(probs, ref, steps=steps, inputs={port: cmd})
        for name in (*SIGNALS, "tau_applied"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)
    if port == "tau":
        np.testing.assert_array_equal(a.tau, cmd)
    free = sim.init(probs, engine="simd")
    _, c = sim.advance(probs, free, steps=14)
    assert not np.allclose(a.eta, c.eta)  # the command acted


def test_auto_steps_a_batch_on_simd_and_the_rest_on_the_scalar_path() -> None:
    ok = _problem("thesis/3.7.2", "semi_desired", t_final=0.2)
    faulty = _problem("thesis/3.7.3", "md_semi", t_final=0.2)  # the model-dependent law: not SIMD
    state = sim.init([ok, faulty, ok, faulty], engine="simd")
    simd = [g for g in state.stacks if isinstance(g, SimdRuns)]
    assert [g.members for g in simd] == [[0, 2]]
    scalar = [g for g in state.stacks if isinstance(g, StackedRuns)]
    assert [g.members for g in scalar] == [[1, 3]]
    auto = sim.init([ok, ok])
    assert isinstance(auto.stacks[0], SimdRuns)
    _, out = sim.advance([ok, faulty, ok, faulty], state, steps=5)
    one = sim.init(faulty, engine="numba")
    _, ref = sim.advance(faulty, one, steps=5)
    np.testing.assert_array_equal(out.eta[1], ref.eta)
    with pytest.raises(SimulationError, match="steps batches only"):
        sim.init(ok, engine="simd")
    with pytest.raises(SimulationError, match="member"):
        sim.received(state)
    assert sim.received(state, 0) is None  # no network


def test_a_diverging_problem_stops_alone() -> None:
    p = _problem("thesis/3.7.2", "semi_desired", t_final=2.0)
    probs = [sim.with_values(p, {"divergence_threshold": 30.0})] * 9
    state = sim.init(probs, engine="simd")
    push = np.zeros((9, 6, 3))
    push[4] = 1e5
    state, out = sim.advance(probs, state, steps=60, inputs={"tau": push})
    assert state.status[4] == "diverged" and state.status.count("ok") == 8
    assert np.isnan(out.tau[4]).all() and np.isfinite(out.tau[[0, 1, 2, 3, 5, 6, 7, 8]]).all()
    assert state.k[4] < 60 and state.k[0] == 60


def _networked(B: int, t_final: float = 1.0) -> list:
    """``B`` runs of comm/loss at 20 % (packets every 0.25 s, 0.1 s delay, extrapolating hold), each with its
    own network seed, loss and initial state."""
    s = shoal.load("comm/loss").with_values({"simulation.t_final": t_final, "metrics.steady_window": t_final / 4})
    p = s.problem(case="20 %", scheme="semi_desired")
    return [
        sim.with_values(p, {"network.seed": 11 + b, "network.default.loss": 0.1 + 0.05 * b, "eta0": np.asarray(p.eta0) + 0.1 * b})
        for b in range(B)
    ]  # fmt: skip


def test_a_stepped_networked_run_is_the_whole_run_to_the_bit() -> None:
    probs = _networked(9)
    whole = simd_driver.simulate_many(probs)
    assert whole is not None
    state = sim.init(probs, engine="simd")
    assert [type(g) for g in state.stacks] == [SimdRuns] and not state.singles
    assert state.stacks[0].run.net is not None
    k = 0
    for steps in (1, 1, 7, 24, 1, 40, 26):  # windows ending before, at and after the 0.25 s broadcasts
        state, out = sim.advance(probs, state, steps=steps)
        k += steps
        for name in SIGNALS:
            assert np.array_equal(getattr(out, name), np.stack([getattr(r, name)[k] for r in whole])), (name, k)
    assert k == 100
    # the packets the lanes counted are the whole run's
    for b, r in enumerate(whole):
        got = state.stacks[0].run.net.statistics(*state.stacks[0].run.lay.where[b][::2])
        assert got["network_packets_sent"] == r.metadata["network_packets_sent"] > 0
        assert got["network_packets_lost"] == r.metadata["network_packets_lost"]


def test_what_the_lanes_receivers_hold_is_what_they_hold_on_numpy() -> None:
    probs = _networked(3, t_final=0.8)
    state = sim.init(probs, engine="simd")
    singles = [sim.init(p, engine="numpy") for p in probs]
    for steps in (3, 30, 27):  # past the broadcasts at 0.25 and 0.5 s and their arrivals 0.1 s later
        state, _ = sim.advance(probs, state, steps=steps)
        for b, p in enumerate(probs):
            singles[b], _ = sim.advance(p, singles[b], steps=steps)
            lanes, ref = sim.received(state, b), sim.received(singles[b])
            assert lanes is not None and ref is not None
            assert np.array_equal(lanes.sender, ref.sender) and np.array_equal(lanes.receiver, ref.receiver)
            assert np.array_equal(lanes.has, ref.has) and np.array_equal(lanes.sent_at, ref.sent_at), (b, steps)
            np.testing.assert_allclose(lanes.value, ref.value, rtol=1e-9, atol=1e-9)
    assert all(sim.received(state, b).has.all() for b in range(3))  # type: ignore[union-attr]
    each = sim.received_each(state)  # the whole batch in one pass: the same holds
    for b in range(3):
        one = sim.received(state, b)
        assert each[b] is not None and one is not None
        assert np.array_equal(each[b].value, one.value) and np.array_equal(each[b].sent_at, one.sent_at)
