"""The packet network of :mod:`shoal.network` in the SIMD lane kernel: one problem per lane.

The numpy engine drives :class:`shoal.network.channel.Network`; the scalar kernel does the same
arithmetic on one run (:mod:`shoal.sim.engines.scalar_network`).  This module runs it on
:data:`~shoal.sim.engines.simd.LW` problems at once, one per lane of the lanes layout (row i =
agent i): every array below has the lane as its last axis, and the events of a run (a sender's
broadcast, a packet arriving, the hold it replaces) are per-lane masks and selects, not branches
per problem.  The tables are the scalar kernel's (:func:`shoal.sim.engines.scalar_network.network_tables`
of each problem, stacked over the lanes): same links in the same order, keys, weights, ring
buffers and counter-based draws, so the lanes give the numpy engine's run to rounding (the
disagreement below is summed in another order).

What is shared by the lanes of a group (:func:`structure_key`) and what is per lane:

* shared: the links (receiver, sender, loss model), their number, the ring-buffer capacity, the
  broadcast schedule (period or TDMA slots: a sender fires at the same step times in every
  lane), the hold, ``delay_self``, the staleness limit and the largest delay;
* per lane: the link parameters (delay, jitter, packet duration, sound speed, loss and the
  Gilbert-Elliott probabilities, range, quantization) and weights, the draws' prefixes (the
  network seed), and the whole state: packets in flight, holds, Gilbert-Elliott states, the
  statistics of :func:`shoal.models.link_tables.link_statistics`.

Cost: the controllers read, at every stage, each receiver's disagreement
``e_r = sum_l w_l (own_r - held_l(tau))``.  What each link holds (the newest due packet newer than
the hold, else the hold) changes at the events only: every step time's commit, and a stage by which a
packet in flight has arrived.  It is chosen there (:func:`_q_select`: the slot scans) into one
record per link; a stage then sums over the links in their order, with the scalar kernel's
arithmetic (:func:`_q_disagree`; so the sums are those of the numpy engine, to the bit for the
same inputs).

What the lanes refuse (:func:`lane_reason`, the scalar kernel runs those): the continuous-delay
mode, a schedule of graphs, proximity graphs.  Stepped runs (:mod:`shoal.sim.engines.simd_steps`) keep
the lane arrays between windows.

The kernel functions (``_q_*``) are plain Python here; :func:`shoal.sim.engines.simd.build`
compiles them with numba (:data:`JITTED`), without NRT: they take every array out of the network's
tuple and allocate nothing, so no reference counts are kept for them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models import link
from shoal.models.draws import STREAM_BURST, STREAM_JITTER, STREAM_LOSS, link_prefix
from shoal.sim.engines.layout import DOF
from shoal.sim.engines.scalar_network import (
    _A_CI,
    _A_LF,
    _A_LI,
    _A_LZ,
    _A_NF,
    _A_NI,
    _A_NXT0,
    _A_TS,
    _A_W,
    _LF_DELAY,
    _LF_JIT,
    _LF_LOSS,
    _LF_PBG,
    _LF_PDUR,
    _LF_PGB,
    _LF_QSPAN,
    _LF_QSTEP,
    _LF_RANGE,
    _LF_RREL,
    _LF_SOUND,
    _NF_INTERVAL,
    _NF_MAXD,
    _NF_STALE,
    _NI_CONT,
    _NI_CUTOFF,
    _NI_DSELF,
    _NI_EXTRAP,
    _NI_NCH,
    _NI_PROX,
    _NI_S,
    _NI_SCHED,
    _NI_SOUND,
    NetworkTables,
)

FloatArray = NDArray[np.float64]

# qI: the group's integers
_QI_C, _QI_N, _QI_K, _QI_EXTRAP, _QI_DSELF, _QI_SCHED, _QI_STALE, _QI_DIST = range(8)
_N_QI = 8
# qF: the group's floats
_QF_INTERVAL, _QF_MAXD, _QF_STALE = range(3)
_N_QF = 3
# cS: per channel, shared by the lanes: last commit, last payload time, started, the next event (the earliest
# arrival not yet due at the last choice), the earliest arrival of any packet in flight
_CS_COMMIT, _CS_LAST, _CS_STARTED, _CS_EVENT, _CS_ARRIVE = range(5)
_N_CS = 5
# st: per channel, link and lane: the statistics of link_statistics
_ST_SENT, _ST_LOST, _ST_DELIV, _ST_LAT, _ST_LATMAX, _ST_AGE, _ST_AGEMAX, _ST_NAGE = range(8)
_N_ST = 8
# cur: per channel, link and lane, what the link holds since the last event: whether anything, its send
# time, value, rate and the receiver's own value (DOF each)
_CU_HAS, _CU_SEND, _CU_V, _CU_R, _CU_O = 0, 1, 2, 2 + DOF, 2 + 2 * DOF
_N_CU = 2 + 3 * DOF
# the arrays of a chunk's network tuple, in order
(_Q_QI, _Q_QF, _Q_CE, _Q_LI, _Q_NXT0, _Q_LF, _Q_LZ, _Q_WL, _Q_PKT, _Q_PKV, _Q_PKL, _Q_HT, _Q_HV, _Q_HAS, _Q_GE,
 _Q_NPK, _Q_NXT, _Q_CS, _Q_LAST, _Q_PAY, _Q_RATES, _Q_ST, _Q_CUR, _Q_POS, _Q_FIRE, _Q_EX) = range(26)  # fmt: skip
N_ARRAYS = 26
#: The first N_SHARED arrays of the tuple are shared by a group's chunks; the others are per chunk.
N_SHARED = 5


#: Why the lanes refuse a network (the scalar kernel runs these).
CONTINUOUS_REASON = "the SIMD lanes run packet networks only (the continuous-delay mode runs on the scalar kernel)"
SCHEDULE_REASON = "the SIMD lanes do not run a schedule of graphs (the scalar kernel does)"
PROXIMITY_REASON = "the SIMD lanes do not run proximity graphs (the scalar kernel does)"


def lane_reason(tables: NetworkTables) -> str | None:
    """Why the lane kernel cannot run this network (None: it can); the scalar kernel runs the rest."""
    nI = tables.arrays[_A_NI]
    if nI[_NI_CONT] != 0 and tables.n_channels:
        return CONTINUOUS_REASON
    if nI[_NI_S] > 1:
        return SCHEDULE_REASON
    if nI[_NI_PROX] != 0:
        return PROXIMITY_REASON
    return None


def structure_key(tables: NetworkTables) -> tuple[Any, ...]:
    """What the lanes of one kernel call share (see the module docstring): problems with equal keys group."""
    a = tables.arrays
    shape = [np.asarray(a[j]).tobytes() for j in (_A_NI, _A_CI, _A_LI, _A_NXT0, _A_TS)]
    return (*shape, float(a[_A_NF][_NF_INTERVAL]), float(a[_A_NF][_NF_MAXD]), float(a[_A_NF][_NF_STALE]))


def reseeded(tables: NetworkTables, seed: int) -> NetworkTables:
    """``tables`` with the draws' prefixes of the network seed ``seed`` (the rest is the seed's
    business only at the draws; the kernel state is the lanes', :func:`pack`)."""
    lZ = np.zeros_like(tables.arrays[_A_LZ])
    for c, t in enumerate(tables.networks):
        e = t.receiver.shape[0]
        for j, stream in enumerate((STREAM_LOSS, STREAM_JITTER, STREAM_BURST)):
            lZ[c, :e, j] = link_prefix(seed, stream, t.key)
    arrays = (*tables.arrays[:_A_LZ], lZ, *tables.arrays[_A_LZ + 1 :])
    return dataclasses.replace(tables, arrays=arrays)


def _needs_distance(nI: Any, lF: FloatArray) -> bool:
    """Whether a send needs the sender's and receiver's distance: range-dependent delay, loss or cutoff."""
    return bool(nI[_NI_SOUND] != 0 or nI[_NI_CUTOFF] != 0 or np.isfinite(lF[..., _LF_RANGE]).any())


@dataclass(frozen=True)
class LaneNetwork:
    """The network arrays of a networked group: ``chunk(c)`` is the tuple the kernel takes for chunk c."""

    shared: tuple[Any, ...]
    per_chunk: tuple[Any, ...]
    networks: tuple[Any, ...]  # the first problem's LinkTables per channel (the links' ends, for the statistics)

    def chunk(self, c: int) -> tuple[Any, ...]:
        """The kernel's tuple of chunk ``c`` (shared arrays, then chunk c's own)."""
        return (*self.shared, *(x[c] for x in self.per_chunk))

    def held(self, c: int, lane: int) -> tuple[Any, Any, FloatArray, FloatArray, NDArray[np.bool_]]:
        """What every receiver of the problem in lane ``lane`` of chunk ``c`` holds on the first channel: the
        links' senders and receivers (E,), the last message (E, DOF; quantized, not moved on by the hold),
        its send time (E,) and whether anything has been received (E,) (``shoal.sim.received``)."""
        net = self.networks[0]
        e = int(self.shared[_Q_CE][0])
        hT, hV, has = (self.per_chunk[j - N_SHARED][c] for j in (_Q_HT, _Q_HV, _Q_HAS))
        return (net.sender[:e], net.receiver[:e], np.array(hV[0, :e, 0, :, lane]), np.array(hT[0, :e, lane]),
                np.asarray(has[0, :e, lane] != 0.0))  # fmt: skip

    def statistics(self, c: int, lane: int) -> dict[str, Any]:
        """The first channel's packet counts and latencies of the problem in lane ``lane`` of chunk ``c``
        (as the numpy engine reports them)."""
        from shoal.models.link_tables import link_statistics

        if not self.networks:
            return {}
        e = int(self.shared[_Q_CE][0])
        net = self.networks[0]
        st = self.per_chunk[_Q_ST - N_SHARED][c][0, :e, :, lane]
        return link_statistics(net.sender[:e], net.receiver[:e], net.n_agents, st[:, _ST_SENT], st[:, _ST_LOST],
                               st[:, _ST_DELIV], st[:, _ST_LAT], st[:, _ST_LATMAX], st[:, _ST_AGE], st[:, _ST_AGEMAX],
                               st[:, _ST_NAGE])  # fmt: skip


def pack(tables: list[NetworkTables], chunks: list[list[int]], n: int, lanes: int) -> LaneNetwork:
    """The lane arrays of a group: ``tables[b]`` the network of the group's problem b (equal
    :func:`structure_key`), ``chunks[c]`` the problems of chunk c (lanes past them repeat the last)."""
    first = tables[0].arrays
    nI, nF, cI = first[_A_NI], first[_A_NF], first[_A_CI]
    C, E = cI.shape[0], first[_A_LI].shape[1]
    K = int(max(1, cI[:, 1].max()))
    N1 = n + 1
    nc = len(chunks)
    qI = np.zeros(_N_QI, dtype=np.int64)
    qI[_QI_C] = nI[_NI_NCH]
    qI[_QI_N], qI[_QI_K] = n, K
    qI[_QI_EXTRAP], qI[_QI_DSELF], qI[_QI_SCHED] = nI[_NI_EXTRAP], nI[_NI_DSELF], nI[_NI_SCHED]
    qI[_QI_STALE] = int(np.isfinite(nF[_NF_STALE]))
    qF = np.array([nF[_NF_INTERVAL], nF[_NF_MAXD], nF[_NF_STALE]])
    lanes_of = [[g[min(b, len(g) - 1)] for b in range(lanes)] for g in chunks]
    lF = np.stack([np.stack([tables[b].arrays[_A_LF] for b in ln], axis=-1) for ln in lanes_of])
    lZ = np.stack([np.stack([tables[b].arrays[_A_LZ] for b in ln], axis=-1) for ln in lanes_of])
    Wl = np.stack([np.stack([tables[b].arrays[_A_W][:, 0, :] for b in ln], axis=-1) for ln in lanes_of])
    qI[_QI_DIST] = int(_needs_distance(nI, lF))
    shared = (qI, qF, np.ascontiguousarray(cI[:, 0]), np.ascontiguousarray(first[_A_LI]),
              np.ascontiguousarray(first[_A_NXT0], dtype=np.float64))  # fmt: skip
    pkT = np.zeros((nc, C, E, K, 2, lanes))
    pkT[..., 0, :] = -np.inf
    pkT[..., 1, :] = np.inf
    cS = np.zeros((nc, C, _N_CS))
    cS[..., _CS_COMMIT] = -np.inf
    cS[..., _CS_LAST] = -np.inf
    cS[..., _CS_EVENT] = np.inf
    cS[..., _CS_ARRIVE] = np.inf
    per_chunk = (
        np.ascontiguousarray(lF), np.ascontiguousarray(lZ, dtype=np.uint64), np.ascontiguousarray(Wl), pkT,
        np.zeros((nc, C, E, K, 3, DOF, lanes)), np.zeros((nc, C, E, K, lanes)), np.zeros((nc, C, E, lanes)),
        np.zeros((nc, C, E, 3, DOF, lanes)), np.zeros((nc, C, E, lanes)), np.zeros((nc, C, E, lanes)),
        np.zeros((nc, C, E), dtype=np.int64), np.zeros((nc, C, N1)), cS, np.zeros((nc, C, N1, DOF, lanes)),
        np.zeros((nc, C, N1, DOF, lanes)), np.zeros((nc, C, N1, DOF, lanes)), np.zeros((nc, C, E, _N_ST, lanes)),
        np.zeros((nc, C, E, _N_CU, lanes)), np.zeros((nc, N1, 2, lanes)), np.zeros((nc, N1)),
        np.zeros((nc, C, max(n, 1), DOF, lanes)),
    )  # fmt: skip
    return LaneNetwork(shared, per_chunk, tables[0].networks)


def empty() -> tuple[Any, ...]:
    """The network tuple of a group without a network (the kernel's types; never read)."""
    i8, u8 = np.int64, np.uint64

    def z(ndim: int, dtype: Any = np.float64) -> Any:
        return np.zeros((1,) * ndim, dtype=dtype)

    return (np.zeros(_N_QI, dtype=i8), z(1), z(1, i8), z(3, i8), z(1), z(4), z(4, u8), z(3), z(5), z(6), z(4), z(3),
            z(5), z(3), z(3), z(2, i8), z(2), np.zeros((1, _N_CS)), z(4), z(4), z(4), z(4), z(4), z(3), z(1), z(4))  # fmt: skip


# ---------------------------------------------------------------- the kernel functions
# The arithmetic is that of shoal.models.link (inlined); the loops walk links, slots and lanes.


def _q_send(net: Any, c: Any, t: Any, W: Any) -> None:
    """The senders of channel c that fire at the step time t (``fire``, :func:`_q_fire`) send, in every lane
    (Network._send; scalar_network._n_send lane by lane); the next events take in the new arrivals."""
    qI, qF, cE, lI, lF, lZ = net[_Q_QI], net[_Q_QF], net[_Q_CE], net[_Q_LI], net[_Q_LF], net[_Q_LZ]
    pkT, pkV, pkL, ge, npk = net[_Q_PKT], net[_Q_PKV], net[_Q_PKL], net[_Q_GE], net[_Q_NPK]
    pay, rates, st, pos, fire = net[_Q_PAY], net[_Q_RATES], net[_Q_ST], net[_Q_POS], net[_Q_FIRE]
    cS = net[_Q_CS]
    K = qI[_QI_K]
    dist_on = qI[_QI_DIST] != 0
    maxd = qF[_QF_MAXD]
    for e in range(cE[c]):
        r, s, model = lI[c, e, 0], lI[c, e, 1], lI[c, e, 2]
        if fire[s] == 0.0:
            continue
        k = npk[c, e]
        npk[c, e] = k + 1
        slot = k % K
        for b in range(W):
            dist = link.distance(pos[s, 0, b], pos[s, 1, b], pos[r, 0, b], pos[r, 1, b]) if dist_on else 0.0
            jit = lF[c, e, _LF_JIT, b]
            jitter = jit * link.unit_draw(lZ[c, e, 1, b], k) if jit > 0 else 0.0
            travel = link.travel_time(dist, lF[c, e, _LF_SOUND, b])
            delay = link.packet_delay(lF[c, e, _LF_DELAY, b], lF[c, e, _LF_PDUR, b], jitter, travel)
            u = link.unit_draw(lZ[c, e, 0, b], k)
            p_loss = lF[c, e, _LF_LOSS, b]
            if model == link.LOSS_GILBERT_ELLIOTT:
                bad = link.gilbert_elliott_bad(ge[c, e, b], link.unit_draw(lZ[c, e, 2, b], k), lF[c, e, _LF_PGB, b],
                                               lF[c, e, _LF_PBG, b])  # fmt: skip
                ge[c, e, b] = bad
                p_loss = 1.0 * bad
            elif model == link.LOSS_RANGE:
                p_loss = link.range_loss(p_loss, dist, lF[c, e, _LF_RREL, b], lF[c, e, _LF_RANGE, b])
            st[c, e, _ST_SENT, b] += 1.0
            if link.is_lost(u, p_loss, dist, lF[c, e, _LF_RANGE, b]) or delay > maxd:
                st[c, e, _ST_LOST, b] += 1.0
                continue
            pkT[c, e, slot, 0, b] = t
            pkT[c, e, slot, 1, b] = t + delay
            cS[c, _CS_EVENT] = min(cS[c, _CS_EVENT], t + delay)
            cS[c, _CS_ARRIVE] = min(cS[c, _CS_ARRIVE], t + delay)
            step = lF[c, e, _LF_QSTEP, b]
            for d in range(DOF):
                v = pay[c, s, d, b]
                pkV[c, e, slot, 0, d, b] = link.quantize(v, step, lF[c, e, _LF_QSPAN, b]) if step > 0 else v
                pkV[c, e, slot, 1, d, b] = rates[c, s, d, b]
                pkV[c, e, slot, 2, d, b] = pay[c, r, d, b]
            pkL[c, e, slot, b] = 1.0


def _q_fire(net: Any, c: Any, t: Any) -> Any:
    """Which senders of channel c fire at the step time t (``fire``; their next send times move on:
    Network._firing); True if any does."""
    qI, qF, nxt, fire = net[_Q_QI], net[_Q_QF], net[_Q_NXT], net[_Q_FIRE]
    some = False
    for s in range(nxt.shape[1]):
        fire[s] = 1.0
        if qI[_QI_SCHED] != 0:
            fire[s] = 1.0 if link.is_due(nxt[c, s], t) else 0.0
            if fire[s] != 0.0:
                nxt[c, s] = link.next_send(nxt[c, s], t, qF[_QF_INTERVAL])
        some = some or fire[s] != 0.0
    return some


def _q_start(net: Any, c: Any, t: Any, W: Any) -> None:
    """Network.start of channel c at t: every receiver holds its sender's first payload; the schedules start."""
    lI, lF, nxt0, hT, hV, has = net[_Q_LI], net[_Q_LF], net[_Q_NXT0], net[_Q_HT], net[_Q_HV], net[_Q_HAS]
    pay, rates, nxt, cE = net[_Q_PAY], net[_Q_RATES], net[_Q_NXT], net[_Q_CE]
    for e in range(cE[c]):
        r, s = lI[c, e, 0], lI[c, e, 1]
        for b in range(W):
            hT[c, e, b] = t
            step = lF[c, e, _LF_QSTEP, b]
            for d in range(DOF):
                v = pay[c, s, d, b]
                hV[c, e, 0, d, b] = link.quantize(v, step, lF[c, e, _LF_QSPAN, b]) if step > 0 else v
                hV[c, e, 1, d, b] = rates[c, s, d, b]
                hV[c, e, 2, d, b] = pay[c, r, d, b]
            has[c, e, b] = 1.0
    for s in range(nxt.shape[1]):
        nxt[c, s] = nxt0[s]


def _q_arrivals(net: Any, c: Any, t: Any, W: Any) -> Any:
    """Network.commit's deliveries of channel c at the step time t in every lane: every packet due is
    delivered (counted, its latency summed), the newest sent after the hold replaces it; the earliest
    arrival still in flight.  True if any lane delivered a packet."""
    qI, cE, pkT, pkV, pkL = net[_Q_QI], net[_Q_CE], net[_Q_PKT], net[_Q_PKV], net[_Q_PKL]
    hT, hV, has, st, cS = net[_Q_HT], net[_Q_HV], net[_Q_HAS], net[_Q_ST], net[_Q_CS]
    K = qI[_QI_K]
    any_arrival = False
    cS[c, _CS_ARRIVE] = np.inf
    for e in range(cE[c]):
        for b in range(W):
            best = -1
            n_arr = 0.0
            for kk in range(K):
                if pkL[c, e, kk, b] == 0.0:
                    continue
                if not link.is_due(pkT[c, e, kk, 1, b], t):
                    cS[c, _CS_ARRIVE] = min(cS[c, _CS_ARRIVE], pkT[c, e, kk, 1, b])
                    continue
                n_arr += 1.0
                lat = pkT[c, e, kk, 1, b] - pkT[c, e, kk, 0, b]
                st[c, e, _ST_LAT, b] += lat
                st[c, e, _ST_LATMAX, b] = max(st[c, e, _ST_LATMAX, b], lat)
                if pkT[c, e, kk, 0, b] > hT[c, e, b] and (best < 0 or pkT[c, e, kk, 0, b] > pkT[c, e, best, 0, b]):
                    best = kk
                pkL[c, e, kk, b] = 0.0
            st[c, e, _ST_DELIV, b] += n_arr
            any_arrival = any_arrival or n_arr > 0.0
            if best >= 0:
                hT[c, e, b] = pkT[c, e, best, 0, b]
                for q in range(3):
                    for d in range(DOF):
                        hV[c, e, q, d, b] = pkV[c, e, best, q, d, b]
                has[c, e, b] = 1.0
    return any_arrival


def _q_ages(net: Any, c: Any, t: Any, W: Any) -> None:
    """The age of what each receiver of channel c holds at the step time t, summed (the statistics)."""
    cE, hT, has, st = net[_Q_CE], net[_Q_HT], net[_Q_HAS], net[_Q_ST]
    for e in range(cE[c]):
        for b in range(W):  # branch-free (has is 0 or 1, ages are >= 0): the sums of the receivers that hold data
            u = np.uint64(b)
            on = has[c, e, u]
            age = on * (t - hT[c, e, u])
            st[c, e, _ST_AGE, u] += age
            st[c, e, _ST_AGEMAX, u] = max(st[c, e, _ST_AGEMAX, u], age)
            st[c, e, _ST_NAGE, u] += on


def _q_select(net: Any, c: Any, tau: Any, W: Any) -> None:
    """What every link of channel c holds at tau, in every lane (the newest packet due that is newer than
    the hold, else the hold: scalar_network._n_disagreement's choice) into ``cur``, and the next event: the
    earliest arrival in flight not yet due."""
    qI, cE, pkT, pkV, pkL = net[_Q_QI], net[_Q_CE], net[_Q_PKT], net[_Q_PKV], net[_Q_PKL]
    hT, hV, has, cS, cur = net[_Q_HT], net[_Q_HV], net[_Q_HAS], net[_Q_CS], net[_Q_CUR]
    K = qI[_QI_K]
    # the earliest arrival not yet due, kept in place: a float64 local carried through these loops and
    # stored after them was stored as its initial value by numba 0.68 (tests/test_simd_network.py)
    cS[c, _CS_EVENT] = np.inf
    for e in range(cE[c]):
        for b in range(W):
            best = -1
            for kk in range(K):
                if pkL[c, e, kk, b] == 0.0:
                    continue
                arrival = pkT[c, e, kk, 1, b]
                if link.is_due(arrival, tau):
                    if pkT[c, e, kk, 0, b] > hT[c, e, b] and (best < 0 or pkT[c, e, kk, 0, b] > pkT[c, e, best, 0, b]):
                        best = kk
                elif arrival < cS[c, _CS_EVENT]:
                    cS[c, _CS_EVENT] = arrival
            cur[c, e, _CU_HAS, b] = has[c, e, b]
            cur[c, e, _CU_SEND, b] = hT[c, e, b] if best < 0 else pkT[c, e, best, 0, b]
            for d in range(DOF):
                for q in range(3):
                    cur[c, e, _CU_V + q * DOF + d, b] = hV[c, e, q, d, b] if best < 0 else pkV[c, e, best, q, d, b]


def _q_commit(net: Any, c: Any, tau: Any, W: Any) -> None:
    """Channel c at a new step time tau (its payload set; scalar_network._n_deliver's commit): the payloads'
    rates over the last step (where a sender fires), Network.start or the deliveries (where a packet is
    due) and the ages, the sends, and the links' choice again where a hold changed."""
    cS, last, pay, rates = net[_Q_CS], net[_Q_LAST], net[_Q_PAY], net[_Q_RATES]
    start = cS[c, _CS_STARTED] == 0.0
    span = tau - cS[c, _CS_LAST]
    fires = _q_fire(net, c, tau) if not start else False
    if start or fires:
        for s in range(pay.shape[1]):
            for d in range(DOF):
                for b in range(W):
                    rates[c, s, d, b] = (pay[c, s, d, b] - last[c, s, d, b]) / span if (not start and span > 0) else 0.0
    changed = start
    if start:
        _q_start(net, c, tau, W)
        fires = _q_fire(net, c, tau)
    else:
        if link.is_due(cS[c, _CS_ARRIVE], tau):
            changed = _q_arrivals(net, c, tau, W)
        _q_ages(net, c, tau, W)
    if fires:
        _q_send(net, c, tau, W)
    cS[c, _CS_COMMIT] = tau
    cS[c, _CS_LAST] = tau
    cS[c, _CS_STARTED] = 1.0
    for s in range(pay.shape[1]):
        for d in range(DOF):
            for b in range(W):
                last[c, s, d, b] = pay[c, s, d, b]
    if changed:
        _q_select(net, c, tau, W)


def _q_disagree(net: Any, c: Any, tau: Any, at_step: Any, W: Any) -> None:
    """Channel c, its payload set: commit at a new step time, choose again at an event, then every
    receiver's disagreement ``ex[c, r] = sum_l w_l (own_r - held_l(tau))`` over the links in their order
    (weight 0 where nothing fresh is held; scalar_network._n_disagreement's arithmetic)."""
    qI, qF, cE, lI, Wl = net[_Q_QI], net[_Q_QF], net[_Q_CE], net[_Q_LI], net[_Q_WL]
    cS, pay, cur, ex = net[_Q_CS], net[_Q_PAY], net[_Q_CUR], net[_Q_EX]
    if at_step and tau > cS[c, _CS_COMMIT]:
        _q_commit(net, c, tau, W)
    elif link.is_due(cS[c, _CS_EVENT], tau):
        _q_select(net, c, tau, W)
    extrap = 1.0 * qI[_QI_EXTRAP]
    dself = qI[_QI_DSELF] != 0
    stale = qF[_QF_STALE]
    _q_sum(ex[c], cur[c], pay[c], Wl[c], lI[c, :, 0], cE[c], tau, stale + link.TIME_EPS, extrap, dself, W)


def _q_sum(ex: Any, cur: Any, pay: Any, Wl: Any, recv: Any, E: Any, tau: Any, eps: Any, extrap: Any, dself: Any,
           W: Any) -> None:  # fmt: skip
    """One channel's ``ex[r] = sum_l w_l (own_r - held_l(tau))`` over its ``E`` links in order (what they
    hold ``cur``, weights ``Wl``, receivers ``recv``, payloads ``pay``; freshness ``age <= eps``).  Its own
    function, compiled with ``noalias`` (:data:`NOALIAS`) and the lane index unsigned (no negative-index
    wraparound): LLVM vectorises the lane loops without runtime alias checks."""
    for r in range(ex.shape[0]):
        for d in range(DOF):
            for b in range(W):
                ex[r, d, np.uint64(b)] = 0.0
    for e in range(E):
        r = recv[e]
        for d in range(DOF):
            for b in range(W):
                u = np.uint64(b)
                age = tau - cur[e, _CU_SEND, u]
                w = Wl[e, u] if (cur[e, _CU_HAS, u] != 0.0) & (age <= eps) else 0.0
                o = cur[e, _CU_O + d, u] if dself else pay[r, d, u]
                held = link.held_value(cur[e, _CU_V + d, u], cur[e, _CU_R + d, u], age, extrap)
                ex[r, d, u] += w * (o - held)


def _q_positions(net: Any, x: Any, y: Any, r: Any, b: Any) -> None:
    """Row r's horizontal position in lane b (agents 0..N-1, the leader N) for the links' ranges."""
    pos = net[_Q_POS]
    pos[r, 0, b] = x
    pos[r, 1, b] = y


JITTED = (
    "_q_fire",
    "_q_send",
    "_q_start",
    "_q_arrivals",
    "_q_ages",
    "_q_select",
    "_q_commit",
    "_q_disagree",
    "_q_sum",
    "_q_positions",
)
#: Those of :data:`JITTED` compiled with ``noalias`` (their array arguments never overlap).
NOALIAS = ("_q_sum",)
