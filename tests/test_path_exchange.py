"""The compiled network exchange of path following (:mod:`shoal.sim.engines.remus_network`) against the numpy
network (:class:`shoal.network.channel.Network`, as ``path_following._exchange`` drives it): the same disagreement
at every step, to the bit, over packet and continuous networks with every link feature the path-following
scenarios can set, a fleet spread in depth (3-D ranges) and a reconfiguration; the same holds and statistics; and
the engines' whole runs over the bundled networks."""

from __future__ import annotations

import copy
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from shoal.models.link_tables import packet_totals
from shoal.network.channel import build_network
from shoal.network.params import LinkParams, NetworkParams
from shoal.scenarios.path_section import load_path_scenario
from shoal.sim.engines.remus_network import CompiledExchange
from shoal.study import path_following as pf

N, DT, STEPS = 5, 0.05, 400

_BUNDLED = LinkParams(delay=0.2, sound_speed=1500.0, jitter=0.1, loss=0.1)
_BURSTS = LinkParams(delay=0.3, loss=0.2, loss_model="gilbert-elliott", burst_length=4.0, quantization_bits=10)
_RANGED = LinkParams(sound_speed=1500.0, loss=0.05, loss_model="range", range=420.0, range_reliable=150.0)
NETWORKS = {
    # the bundled surveys' channel
    "bundled": NetworkParams(model="acoustic", default=_BUNDLED, broadcast_period=2.0, hold="extrapolate", seed=7),
    "bursts-tdma-quantized": NetworkParams(
        model="acoustic", default=_BURSTS, tdma_slot=0.25, stale_after=3.0, delay_self=True, seed=3
    ),
    "range-loss-proximity": NetworkParams(model="acoustic", default=_RANGED, broadcast_period=0.5, proximity_range=300.0, seed=5),
    "continuous-delay": NetworkParams(model="acoustic", default=LinkParams(delay=0.7, sound_speed=1500.0), delay_self=True),
    "range-cutoff": NetworkParams(model="acoustic", default=LinkParams(delay=0.12, range=380.0)),
    "ideal": NetworkParams(),
}


def _fleet(rng: np.random.Generator, net: Any) -> pf._Fleet:
    fl = pf._Fleet.__new__(pf._Fleet)
    a = np.ones((N, N)) - np.eye(N)
    a[0, 3] = a[3, 0] = 0.0
    fl.adjacency, fl.pinning = a, np.array([1.0, 0.0, 1.0, 0.0, 0.0])
    fl.link_gain = pf._link_gain(net, fl.adjacency, fl.pinning)
    fl.eta = [(*rng.uniform(-200, 200, 2), rng.uniform(0, 120), 0.0, 0.0, 0.0) for _ in range(N)]
    fl.active, fl.surface, fl.relay, fl.nominal = np.ones(N, dtype=bool), None, None, 1.5
    return fl


@pytest.mark.parametrize("name", list(NETWORKS))
def test_the_compiled_exchange_is_the_numpy_network_to_the_bit(name: str) -> None:
    """The same random walk of path variables and 3-D positions (depth spread over 120 m) through both: the same
    disagreement at every step, before and after vehicle 2 drops out (its links' gains 0), the same holds and counts."""
    params = NETWORKS[name]
    sc = SimpleNamespace(scheme="semi_state", n=N)
    net = build_network(params, (np.ones((N, N)) - np.eye(N), np.ones(N)), DT, 2)
    rng = np.random.default_rng(17)
    a = _fleet(rng, net)
    b = copy.deepcopy(a)
    ex = CompiledExchange.pack(net, params, DT, b.link_gain)
    assert not ex.started
    nst, s = None, rng.uniform(0, 50, N)
    total, differs = 1e4, 0
    for k in range(STEPS):
        t = k * DT
        rate = 1.5 + 0.3 * np.sin(0.05 * k + np.arange(N))
        s = s + DT * rate
        smp = SimpleNamespace(s=s, s_rate=rate)
        for fl in (a, b):
            fl.eta = [(e[0] + 0.7 * rng_k, e[1] - 0.3, e[2] + 0.05 * (i - 2), 0.0, 0.0, 0.0)
                      for i, (e, rng_k) in enumerate(zip(fl.eta, np.cos(0.01 * k + np.arange(N)), strict=True))]  # fmt: skip
        if k == STEPS // 2:  # vehicle 2 drops out: the coordination's gains change mid-run
            for fl in (a, b):
                fl.active[2] = False
                fl.adjacency[2, :] = fl.adjacency[:, 2] = 0.0
                fl.link_gain = pf._link_gain(net, fl.adjacency, fl.pinning)
            ex.set_gains(b.link_gain)
        e_a, nst = pf._exchange(sc, a, net, nst, k, t, smp, 10.0 + 1.5 * t, total)  # type: ignore[arg-type]
        e_b = pf._exchange_compiled(sc, b, ex, k, t, smp, 10.0 + 1.5 * t, total)  # type: ignore[arg-type]
        np.testing.assert_array_equal(e_b, e_a, err_msg=f"step {k}")
        differs += int(np.any(e_a != 0.0))
    assert differs > STEPS // 2  # the disagreement is not trivially zero
    assert nst is not None
    for x, y in zip(ex.held(), net.held(nst), strict=True):
        np.testing.assert_array_equal(x, y)
    stats = packet_totals(nst.sent, nst.lost)
    assert ex.stats() == stats
    assert params.is_continuous == name.startswith(("continuous", "ideal"))
    if not params.is_continuous:  # packets: some lost (drawn, or beyond the range)
        assert stats["packets_sent"] > 0 and stats["packets_lost"] > 0


def test_the_ranges_count_the_depth() -> None:
    """Two vehicles 400 m apart horizontally and 300 m in depth, with a 450 m proximity range: out of range in 3-D
    (500 m), so the link carries no weight, on the compiled exchange as on the numpy network; in range at equal
    depths."""
    params = NetworkParams(model="acoustic", default=LinkParams(delay=0.1), proximity_range=450.0)
    net = build_network(params, (np.array([[0.0, 1.0], [1.0, 0.0]]), np.zeros(2)), DT, 2)
    ex = CompiledExchange.pack(net, params, DT, np.ones(net.n_links))
    vals = np.array([[1.0, 0.0], [5.0, 0.0], [0.0, 0.0]])
    far = np.array([[0.0, 0.0, 0.0], [400.0, 0.0, 300.0], [0.0, 0.0, 0.0]])
    near = far.copy()
    near[1, 2] = 0.0
    nst = net.start(0.0, vals, np.zeros_like(vals), far)
    for t, pos, expected in ((0.0, far, [0.0, 0.0]), (DT, near, [-4.0, 4.0])):
        if t > 0:
            net.commit(nst, t, vals, np.zeros_like(vals), pos)
        sent, own, w = net.received(nst, t, vals, pos)
        np.testing.assert_array_equal(net.disagreement(sent, own, w)[:, 0], expected)
        np.testing.assert_array_equal(ex.exchange(vals, pos, t), expected)


def test_a_network_the_compiled_exchange_does_not_implement_is_refused_by_name() -> None:
    class Optical:  # no kernel record
        pass

    net = build_network(NetworkParams(), (np.array([[0.0, 1.0], [1.0, 0.0]]), np.zeros(2)), DT, 2)
    with pytest.raises(ValueError, match="block Optical declares no feature"):
        CompiledExchange.pack(net, Optical(), DT, np.ones(net.n_links))


@pytest.mark.parametrize("name", ["remus/survey", "remus/survey-relay"])
def test_both_engines_send_and_lose_the_same_packets_over_a_run(name: str) -> None:
    """The bundled survey's acoustic channel (and the relay's) over 120 s on both engines: the same packets sent and
    lost, what every receiver holds to rounding (the vehicles' poses agree to rounding, the ranges with them)."""
    sc = load_path_scenario(name).with_changes(t_final=120.0)
    runs = {e: pf.PathStepper(sc.with_changes(engine=e)) for e in ("numpy", "numba")}
    for run in runs.values():
        for _ in range(round(sc.t_final / sc.dt)):
            run.finish(run.begin().cmds)
    a, b = runs["numpy"], runs["numba"]
    assert a.exchange is None and b.exchange is not None and b.nst is None
    assert a.network_stats() == b.network_stats() and a.network_stats()["packets_sent"] > 0
    ha, hb = a.held(), b.held()
    assert ha is not None and hb is not None
    for x, y in zip(ha, hb, strict=True):
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-9)
