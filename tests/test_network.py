"""The network block: delays, loss, schedules and holds, checked against theory and statistics."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shoal.graphs.graph import from_edges, ring
from shoal.network import LinkParams, NetworkError, NetworkParams, TopologyEntry, build_network
from shoal.network.theory import consensus_delay_bound, lambda_max, sampled_consensus_bound
from shoal.network.verify import first_order_consensus, sampled, stability_limit, uniform_delay


def _drive(net, steps: int, dt: float, values_of, positions=None, rates=None):
    """Start and commit a network over ``steps`` steps with senders' values ``values_of(t)``."""
    n1 = net.n_agents + 1
    pos = np.zeros((n1, 2)) if positions is None else positions
    r = np.zeros((n1, net.n_channels)) if rates is None else rates
    st = net.start(0.0, values_of(0.0), r, pos)
    for k in range(1, steps + 1):
        net.commit(st, k * dt, values_of(k * dt), r, pos)
    return st


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("params", "key"),
    [
        (NetworkParams(model="acoustic", default=LinkParams(delay=-0.1)), "network.delay"),
        (NetworkParams(model="acoustic", default=LinkParams(loss=1.5)), "network.loss"),
        (NetworkParams(model="acoustic", default=LinkParams(loss=-0.01)), "network.loss"),
        (NetworkParams(model="acoustic", default=LinkParams(jitter=math.nan)), "network.jitter"),
        (
            NetworkParams(model="acoustic", tdma_slot=0.1, default=LinkParams(bit_rate=500.0, packet_bits=256.0)),
            "network.tdma_slot",
        ),
        (NetworkParams(model="acoustic", overrides=(((7, 1), LinkParams()),)), "network.links[7->1]"),
        (NetworkParams(model="acoustic", overrides=(((1, 0), LinkParams()),)), "network.links[1->0]"),
        (
            NetworkParams(model="acoustic", topology=(TopologyEntry(5.0, ((0.0, 1.0), (1.0, 0.0)), (1.0, 0.0)),)),
            "network.topology[0]",
        ),
        (NetworkParams(model="acoustic", default=LinkParams(bit_rate=100.0)), "packet_bits"),
        (NetworkParams(model="acoustic", default=LinkParams(loss_model="range")), "loss_model = 'range'"),
        (NetworkParams(model="acoustic", broadcast_period=-1.0), "network.broadcast_period"),
    ],
)
def test_bad_parameters_name_their_key(params: NetworkParams, key: str) -> None:
    with pytest.raises(NetworkError) as info:
        build_network(params, ring(6), 0.01, 3)
    assert key in str(info.value)


def test_tdma_slot_long_enough_is_accepted() -> None:
    p = NetworkParams(model="acoustic", tdma_slot=0.6, default=LinkParams(bit_rate=500.0, packet_bits=256.0))
    assert build_network(p, ring(6), 0.01, 3).n_links == 13  # 12 ring links + the pinned agent


# ---------------------------------------------------------------- ideal and continuous delay


def test_an_all_zero_acoustic_network_is_ideal_and_passes_values_unchanged() -> None:
    p = NetworkParams(model="acoustic")
    assert p.is_ideal and p.is_continuous
    g = ring(6)
    net = build_network(p, g, 0.01, 3)
    rng = np.random.default_rng(1)
    vals = rng.standard_normal((7, 3))
    st = net.start(0.0, vals, np.zeros((7, 3)), np.zeros((7, 2)))
    now = rng.standard_normal((7, 3))
    sent, own, w = net.received(st, 0.005, now, np.zeros((7, 2)))
    assert np.array_equal(sent, now[net.sender]) and np.array_equal(own, now[net.receiver])
    e = net.disagreement(sent, own, w)
    np.testing.assert_allclose(e, g.disagreement(now[:6], now[6]), rtol=0, atol=1e-14)


def test_delayed_value_is_the_senders_past_to_fourth_order() -> None:
    """A smooth signal sent through a 0.337 s delay arrives as sin(t - 0.337) up to the interpolation error."""
    dt, d = 0.01, 0.337
    net = build_network(NetworkParams(model="acoustic", default=LinkParams(delay=d)), ring(3), dt, 1)

    def vals(t: float) -> np.ndarray:
        return np.sin(t + np.arange(4.0))[:, None]

    st = _drive(net, 200, dt, vals)
    for tau in (2.0, 2.0025, 2.0075):
        sent, _, _ = net.received(st, tau, vals(tau), np.zeros((4, 2)))
        np.testing.assert_allclose(sent[:, 0], np.sin(tau - d + net.sender), atol=2e-9)
    # before t0 + d the initial history (the value at t0) is seen
    st0 = _drive(net, 10, dt, vals)
    sent, _, _ = net.received(st0, 0.1, vals(0.1), np.zeros((4, 2)))
    np.testing.assert_allclose(sent[:, 0], np.sin(0.0 + net.sender), atol=0)


def test_range_dependent_delay_uses_the_distance() -> None:
    dt = 0.01
    p = NetworkParams(model="acoustic", default=LinkParams(sound_speed=1500.0), max_delay=5.0)
    net = build_network(p, from_edges(2, [(1, 2)], [1]), dt, 1)
    pos = np.array([[0.0, 0.0], [1500.0, 0.0], [0.0, 0.0]])  # agents 1 and 2 are 1500 m apart: 1 s

    def vals(t: float) -> np.ndarray:
        return np.array([[t], [2 * t], [0.0]])

    st = _drive(net, 300, dt, vals, positions=pos)
    sent, _, _ = net.received(st, 3.0, vals(3.0), pos)
    link = int(np.flatnonzero((net.receiver == 1) & (net.sender == 0))[0])
    assert sent[link, 0] == pytest.approx(2.0, abs=1e-9)


@pytest.mark.parametrize(
    ("name", "adjacency"),
    [
        ("ring6", ring(6).adjacency),
        ("path5", from_edges(5, [(1, 2), (2, 3), (3, 4), (4, 5)], [1]).adjacency),
        ("star4", from_edges(5, [(1, 2), (1, 3), (1, 4), (1, 5)], [1]).adjacency),
    ],
)
def test_consensus_delay_bound_within_two_percent(name: str, adjacency: np.ndarray) -> None:
    """Olfati-Saber & Murray (2004), Theorem 10: stable exactly when tau < pi / (2 lambda_max)."""
    L = np.diag(adjacency.sum(axis=1)) - adjacency
    bound = consensus_delay_bound(L)
    found = stability_limit(adjacency, uniform_delay, 0.7 * bound, 1.3 * bound, t_final=60.0, dt=0.02, rel_tol=0.004)
    assert found == pytest.approx(bound, rel=0.02), f"{name}: found {found:.4f} s, theory {bound:.4f} s"


def test_ring6_delay_bound_is_pi_over_8() -> None:
    assert consensus_delay_bound(ring(6).laplacian) == pytest.approx(math.pi / 8)
    assert lambda_max(ring(6).laplacian) == pytest.approx(4.0)


def test_sampled_data_consensus_bound() -> None:
    """Zero-order-hold consensus x_{k+1} = (I - h L) x_k converges when h < 2 / lambda_max = 0.5 s on the ring of 6."""
    A = ring(6).adjacency
    bound = sampled_consensus_bound(ring(6).laplacian)
    x0 = np.random.default_rng(3).standard_normal(6)
    below = first_order_consensus(A, sampled(0.96 * bound), x0, 60.0, 0.01).growth_rate()
    above = first_order_consensus(A, sampled(1.04 * bound), x0, 60.0, 0.01).growth_rate()
    assert below < 0 < above


# ---------------------------------------------------------------- loss


def _loss_run(link: LinkParams, steps: int = 5000, seed: int = 11):
    p = NetworkParams(model="acoustic", default=link, seed=seed)
    net = build_network(p, ring(6), 0.01, 1)
    st = _drive(net, steps, 0.01, lambda t: np.zeros((7, 1)))
    return net, st


def test_bernoulli_loss_rate_within_binomial_bound() -> None:
    q = 0.3
    _, st = _loss_run(LinkParams(loss=q))
    n = int(st.sent.sum())
    k = int(st.lost.sum())
    sigma = math.sqrt(n * q * (1 - q))
    assert abs(k - n * q) < 4 * sigma, f"{k} of {n} lost, expected {n * q:.0f} +- {4 * sigma:.0f}"
    per_link = st.lost / st.sent
    assert np.all(np.abs(per_link - q) < 4 * np.sqrt(q * (1 - q) / st.sent))


def test_gilbert_elliott_loss_rate_and_burst_length() -> None:
    q, burst = 0.2, 4.0
    net, st = _loss_run(LinkParams(loss=q, loss_model="gilbert-elliott", burst_length=burst), steps=10000)
    rate = st.lost.sum() / st.sent.sum()
    # bursts of mean length 4: the variance of the rate is about (1 + 2 * correlation sum) times binomial
    n = st.sent.sum()
    sigma = math.sqrt(q * (1 - q) / n * (2 * burst))
    assert abs(rate - q) < 4 * sigma
    # one link, replayed packet by packet: mean run length of losses
    from shoal.network.draws import STREAM_BURST, uniform

    p_gb, p_bg = net.p_gb[0], net.p_bg[0]
    m = int(st.sent[0])
    v = uniform(net.params.seed, STREAM_BURST, np.full(m, net.key[0]), np.arange(m))
    bad = np.zeros(m, dtype=bool)
    state = False
    for i, u in enumerate(v):
        state = bool(u >= p_bg) if state else bool(u < p_gb)
        bad[i] = state
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, bad.astype(int), 0])))[::2]
    assert runs.mean() == pytest.approx(burst, rel=0.1)
    assert bad.sum() == st.lost[0]


def test_same_seed_same_losses_and_different_seed_different() -> None:
    _, a = _loss_run(LinkParams(loss=0.4), steps=500, seed=5)
    _, b = _loss_run(LinkParams(loss=0.4), steps=500, seed=5)
    _, c = _loss_run(LinkParams(loss=0.4), steps=500, seed=6)
    assert np.array_equal(a.lost, b.lost) and not np.array_equal(a.lost, c.lost)


def test_range_cutoff_and_range_loss() -> None:
    g = from_edges(2, [(1, 2)], [1])
    far = np.array([[0.0, 0.0], [800.0, 0.0], [0.0, 0.0]])
    cut = build_network(NetworkParams(model="acoustic", default=LinkParams(range=500.0)), g, 0.01, 1)
    st = _drive(cut, 100, 0.01, lambda t: np.zeros((3, 1)), positions=far)
    agent_links = cut.sender < 2
    assert np.all(st.lost[agent_links] == st.sent[agent_links])
    ramp = LinkParams(loss=0.0, loss_model="range", range_reliable=400.0, range=1200.0)
    net = build_network(NetworkParams(model="acoustic", default=ramp), g, 0.01, 1)
    st = _drive(net, 5000, 0.01, lambda t: np.zeros((3, 1)), positions=far)  # 800 m: loss 0.5
    rate = st.lost[agent_links].sum() / st.sent[agent_links].sum()
    assert rate == pytest.approx(0.5, abs=4 * math.sqrt(0.25 / st.sent[agent_links].sum()))


# ---------------------------------------------------------------- schedules and holds


def test_tdma_delivers_each_neighbour_once_per_cycle() -> None:
    n, slot, dt = 6, 0.5, 0.01
    p = NetworkParams(model="acoustic", tdma_slot=slot, default=LinkParams(bit_rate=1000.0, packet_bits=200.0, delay=0.05))
    net = build_network(p, ring(n), dt, 1)
    cycle = (n + 1) * slot
    cycles = 10
    steps = round(cycles * cycle / dt) - 1  # up to just before the 11th cycle starts
    counter = {"t": 0.0}

    def vals(t: float) -> np.ndarray:
        counter["t"] = t
        return np.full((n + 1, 1), t)

    pos = np.zeros((n + 1, 2))
    r = np.zeros((n + 1, 1))
    st = net.start(0.0, vals(0.0), r, pos)
    updates = np.zeros(net.n_links, dtype=int)
    last = st.held_send.copy()
    for k in range(1, steps + 1):
        net.commit(st, k * dt, vals(k * dt), r, pos)
        updates += st.held_send != last
        last = st.held_send.copy()
    assert np.all(st.sent == cycles)
    # every packet but those still in flight at the end arrives; one take-in per cycle per link
    assert np.all((updates == cycles) | (updates == cycles - 1))
    # a vehicle's packets leave in its slot: vehicle j (1-based) at (j + cycle * m) * slot
    send_phase = np.mod(st.held_send, cycle) / slot
    expected = np.where(net.sender == n, 0.0, net.sender + 1.0)
    np.testing.assert_allclose(send_phase, expected, atol=1e-6)


def test_broadcast_period_and_zero_order_hold() -> None:
    dt = 0.01
    p = NetworkParams(model="acoustic", broadcast_period=0.25)
    net = build_network(p, ring(3), dt, 1)
    st = _drive(net, 110, dt, lambda t: np.full((4, 1), t))  # up to t = 1.1
    sent, _, w = net.received(st, 1.1, np.full((4, 1), 1.1), np.zeros((4, 2)))
    assert np.all(sent[:, 0] == pytest.approx(1.0)) and np.all(w > 0)


def test_extrapolating_hold_uses_the_received_rate() -> None:
    dt = 0.01
    p = NetworkParams(model="acoustic", broadcast_period=0.5, hold="extrapolate")
    net = build_network(p, ring(3), dt, 1)
    st = _drive(net, 60, dt, lambda t: np.full((4, 1), 2.0 * t), rates=np.full((4, 1), 2.0))
    sent, _, _ = net.received(st, 0.7, np.zeros((4, 1)), np.zeros((4, 2)))
    np.testing.assert_allclose(sent[:, 0], 2.0 * 0.7, rtol=1e-12)


def test_stale_values_drop_out_and_quantization_rounds() -> None:
    dt = 0.01
    p = NetworkParams(model="acoustic", default=LinkParams(loss=1.0), stale_after=0.5)
    net = build_network(p, ring(3), dt, 1)
    st = _drive(net, 100, dt, lambda t: np.ones((4, 1)))
    _, _, w = net.received(st, 0.4, np.ones((4, 1)), np.zeros((4, 2)))
    assert np.all(w > 0)  # the initial hold is still fresh
    _, _, w = net.received(st, 1.0, np.ones((4, 1)), np.zeros((4, 2)))
    assert np.all(w == 0)
    q = NetworkParams(model="acoustic", broadcast_period=0.1, default=LinkParams(quantization_bits=8, quantization_span=10.0))
    netq = build_network(q, ring(3), dt, 1)
    stq = _drive(netq, 20, dt, lambda t: np.full((4, 1), 1.2345))
    step = 20.0 / 256
    sent, _, _ = netq.received(stq, 0.2, np.zeros((4, 1)), np.zeros((4, 2)))
    np.testing.assert_allclose(sent[:, 0] / step, np.round(1.2345 / step), atol=1e-9)


def test_jitter_keeps_latency_in_its_interval() -> None:
    p = NetworkParams(model="acoustic", default=LinkParams(delay=0.2, jitter=0.3), seed=2)
    net = build_network(p, ring(4), 0.01, 1)
    st = _drive(net, 3000, 0.01, lambda t: np.zeros((5, 1)))
    mean = st.latency_sum / st.delivered
    assert np.all(st.latency_max <= 0.5 + 1e-9) and np.all(np.abs(mean - 0.35) < 0.02)


def test_schedule_of_graphs_switches_links() -> None:
    g = from_edges(3, [(1, 2), (2, 3)], [1])
    other = from_edges(3, [(1, 2), (1, 3)], [1])
    entry = TopologyEntry(5.0, tuple(map(tuple, other.adjacency)), tuple(other.pinning))
    net = build_network(NetworkParams(model="acoustic", topology=(entry,)), g, 0.01, 1)
    before = net.weights_at(4.0, np.zeros((4, 2)))
    after = net.weights_at(5.0, np.zeros((4, 2)))
    link_23 = int(np.flatnonzero((net.receiver == 2) & (net.sender == 1))[0])
    link_13 = int(np.flatnonzero((net.receiver == 2) & (net.sender == 0))[0])
    assert before[link_23] == 1 and after[link_23] == 0 and before[link_13] == 0 and after[link_13] == 1


def test_proximity_graph_drops_far_links() -> None:
    g = ring(3)
    p = replace(NetworkParams(model="acoustic"), proximity_range=100.0)
    net = build_network(p, g, 0.01, 1)
    pos = np.array([[0.0, 0.0], [50.0, 0.0], [500.0, 0.0], [0.0, 0.0]])
    w = net.weights_at(0.0, pos)
    far = net.is_agent_link & ((net.sender == 2) | (net.receiver == 2))
    assert np.all(w[far] == 0) and np.all(w[~far] == 1)


# ---------------------------------------------------------------- the [network] section


def test_network_section_builds_params_with_overrides_and_schedule() -> None:
    from shoal.scenarios.network_section import NetworkSection, network_params

    sec = NetworkSection.model_validate(
        {
            "model": "acoustic",
            "delay": 0.5,
            "loss": 0.1,
            "broadcast_period": 1.0,
            "links": [{"from": 0, "to": 1, "loss": 0.0}, {"from": 2, "to": 3, "delay": 2.0}],
            "topology": [{"t": 30.0, "edges": [[1, 2], [2, 3]], "pinned": [1]}],
        }
    )
    p = network_params(sec, 3)
    assert p.link(0, 1).loss == 0.0 and p.link(0, 1).delay == 0.5
    assert p.link(2, 3).delay == 2.0 and p.link(2, 3).loss == 0.1
    assert p.link(1, 2) == p.default and p.topology[0].t_start == 30.0
    assert p.topology[0].adjacency[1][0] == 1.0 and p.topology[0].pinning == (1.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"model": "acoustic", "delay": -1.0}, "network.delay"),
        ({"model": "acoustic", "loss": 2.0}, "network.loss"),
        ({"model": "acoustic", "links": [{"from": 9, "to": 1}]}, "network.links[0].from"),
        ({"model": "acoustic", "topology": [{"t": 1.0, "edges": [[1, 7]]}]}, "network.topology[0].edges[0]"),
        ({"model": "acoustic", "tdma_slot": 0.1, "bit_rate": 100.0, "packet_bits": 100.0}, "network.tdma_slot"),
        ({"model": "acoustic", "tdma_slot": 1.0, "broadcast_period": 1.0}, "network.tdma_slot"),
    ],
)
def test_network_section_errors_name_file_and_key(data: dict, key: str) -> None:
    from shoal.errors import ScenarioError
    from shoal.scenarios.network_section import NetworkSection, network_params

    with pytest.raises(ScenarioError) as info:
        network_params(NetworkSection.model_validate(data), 3, source="s.toml")
    assert str(info.value).startswith(f"s.toml: {key}: ")


def test_a_run_converged_to_round_off_is_stable_whatever_its_fitted_rate() -> None:
    """On the complete graph K4 a short delay brings the spread to round-off (1e-17) within seconds; the rate
    fitted to that noise may be positive, and the run once counted as unstable.  The limit is found again."""
    k4 = np.ones((4, 4)) - np.eye(4)
    x0 = np.random.default_rng(0).standard_normal(4)
    run = first_order_consensus(k4, uniform_delay(0.1), x0, 60.0, 0.01)
    assert run.spread()[-1] < 1e-12 * run.spread()[0]
    assert run.converged() and not run.unstable()
    assert first_order_consensus(k4, uniform_delay(0.6), x0, 20.0, 0.01).unstable()
    bound = consensus_delay_bound(np.diag(k4.sum(axis=1)) - k4)
    found = stability_limit(k4, uniform_delay, 0.1, 1.0, t_final=30.0, dt=0.02, rel_tol=0.01)
    assert found == pytest.approx(bound, rel=0.03)


def test_stability_limit_names_the_wrong_end_of_its_range() -> None:
    ring6 = ring(6).adjacency
    with pytest.raises(ValueError, match="already unstable at the lower end"):
        stability_limit(ring6, uniform_delay, 0.5, 0.6, t_final=10.0, dt=0.02)
    with pytest.raises(ValueError, match="still converges at the upper end"):
        stability_limit(ring6, uniform_delay, 0.1, 0.2, t_final=10.0, dt=0.02)
    with pytest.raises(ValueError, match="0 < lower < upper"):
        stability_limit(ring6, uniform_delay, 0.0, 0.2)
