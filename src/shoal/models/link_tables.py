"""The network's link tables, built once per run from plain values: links, weights, per-link parameters, buffer sizes.

:func:`link_tables` resolves a network (the values of its kernel record,
``NetworkParams.kernel_record()``, whose links are ``LinkParams`` records) for a graph's
adjacency and pinning into one row per directed link ``sender -> receiver`` (graph edges,
then the pinned agent's leader link) with its parameters, the weight of every entry of a
schedule of graphs, the TDMA slots and the ring-buffer sizes.  The numpy engine's
:class:`shoal.network.channel.Network` is made of these tables
(:func:`shoal.network.channel.build_network`), the compiled kernel packs the same tables
(:mod:`shoal.sim.engines.scalar_network`): both read the same links, keys and sizes.
:func:`link_statistics` is what a run reports about its links, from either engine's counters.

Numpy on whole tables (run once, before the loop), not the elementwise link functions of
:mod:`shoal.models.link` that the kernels inline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models.link import LOSS_BERNOULLI, LOSS_GILBERT_ELLIOTT, LOSS_RANGE

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: The loss models' codes in the link tables.
LOSS_CODE = {"bernoulli": LOSS_BERNOULLI, "gilbert-elliott": LOSS_GILBERT_ELLIOTT, "range": LOSS_RANGE}


@dataclass(frozen=True)
class LinkTables:
    """A network resolved for one graph and step: arrays over the directed links ``E`` and buffer sizes.

    ``receiver`` 0-based; ``sender`` 0..N-1 the agents, N the leader; ``key`` the link's stable
    number for the draws; ``weights`` (S, E) per entry of the schedule of graphs starting at
    ``t_starts`` (S,); ``q_step`` 0 without quantization; ``slot_of`` (N + 1,) each sender's
    TDMA slot (NaN: none); ``fixed_delays`` the delays independent of range with their links
    (None where a delay depends on range).  Every array is over the links (or the senders), none
    over pairs of agents: memory is linear in agents plus edges.
    """

    n_agents: int
    receiver: IntArray
    sender: IntArray
    key: IntArray
    weights: FloatArray
    t_starts: FloatArray
    is_agent_link: BoolArray
    delay: FloatArray
    sound_speed: FloatArray
    packet_duration: FloatArray
    jitter: FloatArray
    loss: FloatArray
    loss_model: IntArray
    p_gb: FloatArray
    p_bg: FloatArray
    range: FloatArray
    range_reliable: FloatArray
    q_step: FloatArray
    q_span: FloatArray
    capacity: int
    history: int
    slot_of: FloatArray
    fixed_delays: tuple[tuple[float, IntArray], ...] | None
    has_range_cutoff: bool


def link_max_delay(link: Mapping[str, Any], max_distance: float) -> float:
    """The largest delay a packet can take on a link (its record's values) over at most ``max_distance`` metres."""
    d = link["delay"] + link["jitter"] + link["packet_duration"]
    if link["sound_speed"] > 0:
        d += min(max_distance, link["range"]) / link["sound_speed"]
    return float(d)


def send_interval(slot_of: FloatArray, tdma_slot: float, broadcast_period: float) -> float:
    """The senders' schedule: a TDMA cycle, the broadcast period, or 0 (every step)."""
    if tdma_slot > 0:
        n_slots = int(np.nanmax(slot_of)) + 1
        return n_slots * tdma_slot
    if broadcast_period > 0:
        return broadcast_period
    return 0.0


def first_send(t0: float, slot_of: FloatArray, tdma_slot: float) -> FloatArray:
    """Every sender's first send time (N + 1,): its TDMA slot in the first cycle, else ``t0``."""
    if tdma_slot > 0:
        out: FloatArray = t0 + np.where(np.isnan(slot_of), np.inf, np.nan_to_num(slot_of) * tdma_slot)
        return out
    return np.full(slot_of.shape[0], float(t0))


#: A graph's adjacency as CSR arrays ``(data, indices, indptr)``: row ``i`` lists the senders agent ``i``
#: receives from, columns ascending (:attr:`shoal.graphs.graph.CommGraph.csr_arrays`).
Csr = tuple[FloatArray, IntArray, IntArray]


def as_csr(adjacency: FloatArray | Csr) -> Csr:
    """``adjacency`` as CSR arrays: a dense (N, N) matrix's nonzero entries row by row, or CSR arrays as given.

    Examples
    --------
    >>> data, indices, indptr = as_csr(np.array([[0.0, 2.0], [1.0, 0.0]]))
    >>> data.tolist(), indices.tolist(), indptr.tolist()
    ([2.0, 1.0], [1, 0], [0, 1, 2])
    """
    if isinstance(adjacency, tuple):
        data, indices, indptr = adjacency
        return np.asarray(data, dtype=float), np.asarray(indices, dtype=np.int64), np.asarray(indptr, dtype=np.int64)
    A = np.asarray(adjacency, dtype=float)
    rows, cols = np.nonzero(A)  # row-major: the CSR order
    indptr = np.zeros(A.shape[0] + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(np.bincount(rows, minlength=A.shape[0]))
    return A[rows, cols], cols.astype(np.int64), indptr


def _csr_keys(csr: Csr, n: int) -> IntArray:
    """``receiver * n + sender`` of every stored entry, ascending (CSR order)."""
    _, indices, indptr = csr
    return np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr)) * n + indices


def _graph_entries(net: Mapping[str, Any], adjacency: Csr, pinning: FloatArray) -> list[tuple[float, Csr, FloatArray]]:
    """The schedule of graphs as (t_start, adjacency CSR, pinning), the scenario's graph first where it starts later."""
    topology = net["topology"]
    entries = [(topology[0][0] if topology else 0.0, adjacency, pinning)]
    if topology:
        entries = [(t, as_csr(np.asarray(a, dtype=float)), np.asarray(p, dtype=float)) for t, a, p in topology]
        if entries[0][0] > -math.inf:
            entries.insert(0, (-math.inf, adjacency, pinning))
    return entries


def _links(n: int, entries: list[tuple[float, Csr, FloatArray]]) -> tuple[IntArray, IntArray, FloatArray]:
    """Receivers, senders (the union over the schedule: each receiver's edges by sender, then its leader link) and
    the weights (S, E); arrays over the entries and links only, never (N, N)."""
    edge_keys = [_csr_keys(csr, n)[csr[0] > 0] for _, csr, _ in entries]
    union = np.unique(np.concatenate(edge_keys)) if edge_keys else np.zeros(0, dtype=np.int64)
    pinned = np.zeros(n, dtype=bool)
    for _, _, a0 in entries:
        pinned |= np.asarray(a0) > 0
    lead = np.flatnonzero(pinned).astype(np.int64)
    # one order over both kinds of link: receiver, then sender with the leader (index n) last
    order_key = np.concatenate([(union // n) * (n + 1) + union % n, lead * (n + 1) + n])
    order = np.argsort(order_key, kind="stable")
    receiver = np.concatenate([union // n, lead])[order]
    sender = np.concatenate([union % n, np.full(lead.size, n, dtype=np.int64)])[order]
    weights = np.zeros((len(entries), receiver.shape[0]))
    is_lead = sender == n
    want = receiver[~is_lead] * n + sender[~is_lead]
    for s, (_, csr, a0) in enumerate(entries):
        keys = _csr_keys(csr, n)
        at = np.minimum(np.searchsorted(keys, want), max(keys.size - 1, 0))
        found = keys[at] == want if keys.size else np.zeros(want.size, dtype=bool)
        weights[s, ~is_lead] = np.where(found, csr[0][at] if keys.size else 0.0, 0.0)
        weights[s, is_lead] = np.asarray(a0, dtype=float)[receiver[is_lead]]
    return receiver, sender, weights


def _slots(net: Mapping[str, Any], n: int) -> FloatArray:
    """Each sender's TDMA slot (N + 1,), NaN without TDMA."""
    slot_of = np.full(n + 1, np.nan)
    if net["tdma_slot"] > 0:
        offset = 1 if net["tdma_leader_slot"] else 0
        slot_of[:n] = np.arange(n) + offset
        # without its own slot the leader's messages come with every vehicle's cycle start, outside the channel
        slot_of[n] = 0.0
    return slot_of


def _link_records(net: Mapping[str, Any], key: IntArray, n: int) -> tuple[list[Mapping[str, Any]], IntArray]:
    """The link records in use and each link's index among them: its override (the first that names it) or the default.

    ``key`` is each link's ``receiver_id * (N + 1) + sender_id`` (1-based ids, 0 = leader).
    """
    records: list[Mapping[str, Any]] = [net["default"].values]
    which = np.zeros(key.shape[0], dtype=np.int64)
    overrides = list(net["overrides"])
    for k in range(len(overrides) - 1, -1, -1):  # the first override naming a link wins: assign it last
        (sender, receiver), rec = overrides[k]
        hit = key == int(receiver) * (n + 1) + int(sender)
        if np.any(hit):
            records.append(rec.values)
            which[hit] = len(records) - 1
    used = np.unique(which)
    remap = np.zeros(len(records), dtype=np.int64)
    remap[used] = np.arange(used.size)
    return [records[int(u)] for u in used], remap[which]


def link_tables(
    net: Mapping[str, Any],
    adjacency: FloatArray | Csr,
    pinning: FloatArray,
    dt: float,
    max_distance: float = math.inf,
) -> LinkTables:
    """The link tables of a network (``net``: its record's values) over the graph ``(adjacency, pinning)`` at step ``dt``.

    ``adjacency``: a dense (N, N) matrix or the graph's CSR arrays (:data:`Csr`); the
    tables are arrays over the links, so a sparse graph of any size costs memory linear in
    agents plus edges.  ``max_distance`` bounds any sender-receiver distance (m), to size
    the buffers where the delay depends on range; by default the links' ``range`` or
    ``max_delay`` bound it.
    """
    csr = as_csr(adjacency)
    n = int(csr[2].shape[0] - 1)
    entries = _graph_entries(net, csr, np.asarray(pinning, dtype=float))
    receiver, sender, weights = _links(n, entries)
    t_starts = np.asarray([t for t, _, _ in entries], dtype=float)
    ids_sender = np.where(sender == n, 0, sender + 1)
    key = (receiver + 1) * (n + 1) + ids_sender
    records, which = _link_records(net, key, n)

    def col(name: str) -> FloatArray:
        return np.asarray([float(p[name]) for p in records], dtype=float)[which]

    q_bits = np.asarray([p["quantization_bits"] for p in records], dtype=float)[which]
    q_span = col("quantization_span")
    packet_duration = np.asarray([p["packet_duration"] for p in records], dtype=float)[which]
    slot_of = _slots(net, n)
    in_use = records if receiver.shape[0] else []
    max_d = min(max((link_max_delay(p, max_distance) for p in in_use), default=0.0), net["max_delay"])
    interval = send_interval(slot_of, net["tdma_slot"], net["broadcast_period"]) or dt
    fixed: tuple[tuple[float, IntArray], ...] | None = None
    if not any(p["sound_speed"] > 0 for p in in_use):
        base = np.minimum(col("delay") + packet_duration, net["max_delay"])
        fixed = tuple((float(d), np.flatnonzero(base == d)) for d in np.unique(base) if d > 0)
    return LinkTables(
        n_agents=n, receiver=receiver, sender=sender, key=key.astype(np.int64), weights=weights, t_starts=t_starts,
        is_agent_link=sender < n, delay=col("delay"), sound_speed=col("sound_speed"),
        packet_duration=packet_duration, jitter=col("jitter"),
        loss=col("loss"), loss_model=np.asarray([LOSS_CODE[p["loss_model"]] for p in records], dtype=np.int64)[which],
        p_gb=col("p_gb"), p_bg=col("p_bg"),
        range=col("range"), range_reliable=col("range_reliable"),
        q_step=np.where(q_bits > 0, 2.0 * q_span / np.exp2(q_bits), 0.0), q_span=q_span,
        capacity=math.ceil(max_d / max(interval, dt)) + 2, history=math.ceil(max_d / dt) + 6, slot_of=slot_of,
        fixed_delays=fixed, has_range_cutoff=bool(np.isfinite(col("range")).any()),
    )  # fmt: skip


def link_statistics(
    sender: IntArray, receiver: IntArray, n_agents: int, sent: Any, lost: Any, delivered: Any,
    latency_sum: Any, latency_max: Any, age_sum: Any, age_max: Any, age_count: Any,
) -> dict[str, Any]:  # fmt: skip
    """The totals and the per-link packet counts of one channel, as ``Result.metadata`` entries (both engines).

    ``sender``, ``receiver``: each link's ends (0..N-1 the agents, N the leader); the counts and
    latency sums per link, in that order; the age of the data each receiver held at the step
    times (sum, largest, number of step times it held something: the data the controllers used
    in the step that starts there).  Agents are numbered as the user numbers them (1..N, 0 the
    leader) in ``network_link_from`` / ``network_link_to``; the per-link lists follow the links'
    order; a mean latency is NaN on a link that delivered nothing.
    """
    sent_a, lost_a, deliv_a = (np.asarray(x, dtype=np.int64) for x in (sent, lost, delivered))
    lat_sum, lat_max = np.asarray(latency_sum, dtype=float), np.asarray(latency_max, dtype=float)
    total = int(deliv_a.sum())
    a_sum, a_max, a_n = np.asarray(age_sum, dtype=float), np.asarray(age_max, dtype=float), np.asarray(age_count)
    held = int(a_n.sum())

    def user(a: int) -> int:
        return 0 if a == n_agents else a + 1

    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(deliv_a > 0, lat_sum / np.maximum(deliv_a, 1), np.nan)
    return {
        "network_packets_sent": int(sent_a.sum()),
        "network_packets_lost": int(lost_a.sum()),
        "network_packets_delivered": total,
        "network_mean_latency_s": float(lat_sum.sum() / total) if total else float("nan"),
        "network_mean_data_age_s": float(a_sum.sum() / held) if held else float("nan"),
        "network_link_from": [user(int(a)) for a in sender],
        "network_link_to": [user(int(a)) for a in receiver],
        "network_link_sent": sent_a.tolist(),
        "network_link_lost": lost_a.tolist(),
        "network_link_delivered": deliv_a.tolist(),
        "network_link_mean_latency_s": [float(x) for x in mean],
        "network_link_max_latency_s": [float(x) if d else math.nan for x, d in zip(lat_max, deliv_a, strict=True)],
        "network_link_mean_data_age_s": [float(s / c) if c else math.nan for s, c in zip(a_sum, a_n, strict=True)],
        "network_link_max_data_age_s": [float(x) if c else math.nan for x, c in zip(a_max, a_n, strict=True)],
    }


def packet_totals(sent: Any, lost: Any) -> dict[str, float]:
    """Packets sent and lost over the links (their per-link counts, either engine's) and the loss fraction (0 when
    nothing was sent): what a path-following run reports of a channel."""
    n_sent, n_lost = float(np.sum(sent)), float(np.sum(lost))
    return {"packets_sent": n_sent, "packets_lost": n_lost, "loss_fraction": n_lost / n_sent if n_sent else 0.0}
