"""The communication network of :mod:`shoal.network` inside the compiled scalar kernel.

The numpy engine drives :class:`shoal.network.channel.Network` through
:class:`shoal.network.exchange.NetworkContext`; this module does the same arithmetic with
scalar loops in the compiled kernel of :mod:`shoal.sim.engines.scalar_kernel`, on arrays prepared here
from the network's kernel record (``"network.ideal"`` / ``"network.acoustic"``, its links'
``"link.<loss_model>"``) through the same link tables the numpy engine's
:class:`~shoal.network.channel.Network` is made of (:func:`shoal.models.link_tables.link_tables`:
same links, keys, weights, buffer sizes), so the two engines give the same run:

* continuous delay: every sender's value is kept at the step times in a ring buffer of
  ``Network.history`` samples (the largest delay over the step, plus a margin) and read
  at ``tau - d`` with the same cubic Lagrange interpolation (linear towards the current
  value after the last step, the initial value before ``t0``);
* packets: every step, every ``broadcast_period`` or in the TDMA slots; fixed delay,
  jitter, packet duration and range over the speed of sound; Bernoulli, Gilbert-Elliott
  and range-dependent loss, hard range cutoff; quantization; zero-order or extrapolating
  hold; staleness; schedules of graphs and proximity graphs;
* the draws are the counter-based SplitMix64 hashes of :mod:`shoal.network.draws`: the
  hash of (seed, stream, link) is computed here with numpy (:func:`shoal.models.draws.link_prefix`)
  and the kernel finishes it with the packet number in 64-bit integer arithmetic.

A network whose record declares a feature not listed in :data:`FEATURES` / :data:`LINK_FEATURES`
(or no record) is refused by :func:`unsupported_reason`, naming the block and the feature.

One network state per *channel* (the values a controller exchanges: ``z1d`` and
``z1d_dot``; ``eta`` and ``z2``; ``vhat``, ``eta`` and ``q_dot_error``; a compiled block's
channels, in order, with the values its ``send`` functions return), committed at the first
evaluation of every step time, as the numpy engine does.  :func:`_n_exchange` computes the
built-in schemes' payloads; :func:`_n_block_channel` takes a block's (the generated kernels of
:mod:`shoal.sim.engines.codegen`); both then deliver through :func:`_n_deliver`.

The kernel functions (``_n_*``) are plain Python here; :func:`shoal.sim.engines.scalar_kernel._build_kernel`
compiles them with numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, kernel_record_of
from shoal.errors import SimulationError
from shoal.graphs.graph import CommGraph
from shoal.models import consensus, fossen3, link
from shoal.models.compiled import register_models
from shoal.models.draws import STREAM_BURST, STREAM_JITTER, STREAM_LOSS, link_prefix
from shoal.models.link_tables import LinkTables, first_send, link_statistics, link_tables, send_interval
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed
from shoal.sim.engines.kernel_tables import (
    _F_SMOOTH,
    _F_XI1,
    _F_XI2,
    _I_CTRL,
    _I_NORM,
    CTRL_CONSENSUS,
    CTRL_STATE_CONSENSUS,
    NORM_VECTOR,
)
from shoal.sim.engines.layout import COL_ETA, COL_NU, COL_PSI, COL_XC, DOF

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# nI: network-wide integers
_NI_NCH, _NI_N, _NI_CONT, _NI_SCHED, _NI_EXTRAP, _NI_DSELF, _NI_CUTOFF, _NI_PROX, _NI_S, _NI_SOUND = range(10)
_N_NI = 10
# nF: network-wide floats
_NF_INTERVAL, _NF_MAXD, _NF_STALE, _NF_PROX, _NF_DT, _NF_T0 = range(6)
_N_NF = 6
# lF: per-link floats
_LF_DELAY, _LF_SOUND, _LF_PDUR, _LF_JIT, _LF_LOSS, _LF_PGB, _LF_PBG, _LF_RANGE, _LF_RREL, _LF_QSTEP, _LF_QSPAN, _LF_AGENT = range(
    12
)
_N_LF = 12
# the arrays of NetworkTables.arrays, in order (the kernel functions take the whole tuple)
(_A_NI, _A_NF, _A_NXT0, _A_CI, _A_LI, _A_LF, _A_LZ, _A_W, _A_TS, _A_PKT, _A_PKV, _A_PKL, _A_SI, _A_SF, _A_HT, _A_HV,
 _A_NXT, _A_HIST, _A_CS, _A_LAST, _A_PAY, _A_RATES, _A_POS, _A_EX) = range(24)  # fmt: skip
#: the position of ``ex`` in the tuple: the channels' disagreements (channels, N, DOF) the controller reads
A_EX = _A_EX
# sI: per-link integer state
_SI_HAS, _SI_NPK, _SI_BAD, _SI_SENT, _SI_LOST, _SI_DELIV, _SI_OVER, _SI_NAGE = range(8)
_N_SI = 8
# sF: per-link statistics: latency sum and largest, age of the held data: sum and largest
_SF_LAT, _SF_LATMAX, _SF_AGE, _SF_AGEMAX = range(4)
_N_SF = 4


#: The network features the kernel implements (the feature of ``NetworkParams.kernel_record()``).
FEATURES = frozenset({"network.ideal", "network.acoustic"})
#: The link features it implements (the records of the network's default link and overrides).
LINK_FEATURES = frozenset({"link.bernoulli", "link.gilbert-elliott", "link.range"})


def unsupported_reason(network: object | None) -> str | None:
    """Why the kernel cannot run this network block (by the features its record declares), or None."""
    if network is None:
        return None
    rec = kernel_record_of(network)
    if rec is None:
        return f"block {type(network).__name__} declares no feature the compiled kernel implements (no kernel_record)"
    if rec.feature not in FEATURES:
        return _refusal(rec)
    for lk in (rec.value("default"), *(r for _, r in rec.value("overrides"))):
        if lk.feature not in LINK_FEATURES:
            return _refusal(lk)
    return None


def _refusal(rec: KernelRecord) -> str:
    return f"block {rec.block} declares feature {rec.feature}, which the compiled kernel does not implement"


@dataclass(frozen=True)
class NetworkTables:
    """The arrays of one run's network for the kernel (``arrays``) and the channels' link tables."""

    networks: tuple[LinkTables, ...]
    arrays: tuple[Any, ...]
    continuous: bool = True

    @property
    def n_channels(self) -> int:
        """Number of exchanged channels (0: the controller exchanges nothing)."""
        return len(self.networks)

    def statistics(self) -> dict[str, Any]:
        """Packets sent, lost, delivered and latency of the first channel, in total and per link (as the numpy engine
        reports them: :func:`shoal.models.link_tables.link_statistics`)."""
        if not self.networks or self.continuous:
            return {}
        cI, sI, sF = self.arrays[_A_CI], self.arrays[_A_SI], self.arrays[_A_SF]
        e = int(cI[0, 0])
        net = self.networks[0]
        return link_statistics(net.sender[:e], net.receiver[:e], net.n_agents, sI[0, :e, _SI_SENT], sI[0, :e, _SI_LOST],
                               sI[0, :e, _SI_DELIV], sF[0, :e, _SF_LAT], sF[0, :e, _SF_LATMAX], sF[0, :e, _SF_AGE],
                               sF[0, :e, _SF_AGEMAX], sI[0, :e, _SI_NAGE])  # fmt: skip


def network_tables(params: object, graphs: list[CommGraph], dt: float, t0: float) -> NetworkTables:
    """The kernel arrays of a run whose controller exchanges one channel per graph of ``graphs`` (in call order).

    ``params``: the network block (its kernel record is read; :func:`unsupported_reason` says why one is refused).
    """
    why = unsupported_reason(params)
    rec = kernel_record_of(params)
    if why is not None or rec is None:
        raise SimulationError(f"the compiled kernel cannot run this network: {why}")
    net = rec.values
    if not (math.isfinite(dt) and dt > 0):
        raise SimulationError(f"network: the integration step must be > 0, got {dt!r}")
    tabs = [link_tables(net, g.csr_arrays, g.pinning, dt) for g in graphs]  # CSR: linear in agents plus edges
    n = graphs[0].n_agents if graphs else 0
    return NetworkTables(tuple(tabs), _pack(tabs, net, n, dt, t0), bool(net["continuous"]))


def _pack(nets: list[LinkTables], net: Any, n: int, dt: float, t0: float) -> tuple[Any, ...]:
    """The kernel's arrays: network-wide flags, per-link parameters and draws' prefixes (:func:`_links`), state."""
    C = max(1, len(nets))
    E = max([1] + [t.receiver.shape[0] for t in nets])
    K = max([1] + [t.capacity for t in nets])
    H = max([1] + [t.history for t in nets])
    S = max([1] + [t.t_starts.size for t in nets])
    N1 = n + 1
    nI = np.zeros(_N_NI, dtype=np.int64)
    nF = np.zeros(_N_NF)
    TS = np.full(S, -np.inf)
    nxt0 = np.full(N1, float(t0))
    nI[_NI_NCH], nI[_NI_N] = len(nets), n
    nF[_NF_DT], nF[_NF_T0] = dt, t0
    if nets:
        net0 = nets[0]
        nI[_NI_CONT] = int(net["continuous"])
        nI[_NI_SCHED] = int(net["tdma_slot"] > 0 or net["broadcast_period"] > 0)
        nI[_NI_EXTRAP] = int(net["hold"] == "extrapolate")
        nI[_NI_DSELF] = int(net["delay_self"])
        nI[_NI_PROX] = int(math.isfinite(net["proximity_range"]))
        nI[_NI_S] = net0.t_starts.size
        nF[_NF_INTERVAL] = send_interval(net0.slot_of, net["tdma_slot"], net["broadcast_period"])
        nF[_NF_MAXD] = net["max_delay"]
        nF[_NF_STALE] = net["stale_after"]
        nF[_NF_PROX] = net["proximity_range"]
        TS[: net0.t_starts.size] = net0.t_starts
        nxt0 = np.array(first_send(t0, net0.slot_of, net["tdma_slot"]), dtype=np.float64)
    cI, lI, lF, lZ, W = _links(nets, net, nI, C, E, S)
    return (nI, nF, nxt0, cI, lI, lF, lZ, W, TS, *_state(C, E, K, H, N1, n))


def _links(nets: list[LinkTables], net: Any, nI: IntArray, C: int, E: int, S: int) -> tuple[Any, ...]:
    """Per channel and link: sizes, ends and loss model, parameters, the draws' prefixes, weights (fills nI's flags)."""
    cI = np.zeros((C, 3), dtype=np.int64)
    lI = np.zeros((C, E, 3), dtype=np.int64)
    lF = np.zeros((C, E, _N_LF))
    lZ = np.zeros((C, E, 3), dtype=np.uint64)
    W = np.zeros((C, S, E))
    for c, t in enumerate(nets):
        e = t.receiver.shape[0]
        cI[c] = (e, t.capacity, t.history)
        lI[c, :e, 0], lI[c, :e, 1], lI[c, :e, 2] = t.receiver, t.sender, t.loss_model
        cols = (t.delay, t.sound_speed, t.packet_duration, t.jitter, t.loss, t.p_gb, t.p_bg,
                t.range, t.range_reliable, t.q_step, t.q_span, t.is_agent_link.astype(float))  # fmt: skip
        for j, col in enumerate(cols):
            lF[c, :e, j] = col
        for j, stream in enumerate((STREAM_LOSS, STREAM_JITTER, STREAM_BURST)):
            lZ[c, :e, j] = link_prefix(net["seed"], stream, t.key)
        W[c, : t.weights.shape[0], :e] = t.weights
        nI[_NI_CUTOFF] |= int(t.has_range_cutoff)
        nI[_NI_SOUND] |= int(t.fixed_delays is None)
    return cI, lI, lF, lZ, W


def _state(C: int, E: int, K: int, H: int, N1: int, n: int) -> tuple[Any, ...]:
    """The kernel's network state: packets in flight, holds, statistics, schedules, history, payloads."""
    pkT = np.zeros((C, E, K, 2))
    pkT[..., 0] = -np.inf
    pkT[..., 1] = np.inf
    pkV = np.zeros((C, E, K, 3, DOF))  # (value, rate, receiver's own) per packet
    pkL = np.zeros((C, E, K), dtype=np.int64)
    hT = np.zeros((C, E))
    hV = np.zeros((C, E, 3, DOF))  # the held (value, rate, own)
    sI = np.zeros((C, E, _N_SI), dtype=np.int64)
    sF = np.zeros((C, E, _N_SF))
    nxt = np.zeros((C, N1))
    hist = np.zeros((C, H, N1, DOF))
    cS = np.zeros((C, 4))  # hist_count, last_commit, last_time, started
    cS[:, 1] = -np.inf
    cS[:, 2] = -np.inf
    last = np.zeros((C, N1, DOF))
    pay = np.zeros((C, N1, DOF))
    rates = np.zeros((N1, DOF))
    pos = np.zeros((N1, 2))
    ex = np.zeros((C, max(n, 1), DOF))
    return (pkT, pkV, pkL, sI, sF, hT, hV, nxt, hist, cS, last, pay, rates, pos, ex)


def held(tables: NetworkTables, channel: int = 0) -> tuple[IntArray, IntArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """What every receiver of ``channel`` holds now: (sender, receiver, value (E, DOF), send time (E,), has (E,)).

    The links in the order of the channel's :class:`~shoal.models.link_tables.LinkTables` (the numpy
    engine's order); the value as it was received (quantized, not extrapolated by the hold).
    """
    cI, sI, hT, hV = tables.arrays[_A_CI], tables.arrays[_A_SI], tables.arrays[_A_HT], tables.arrays[_A_HV]
    e = int(cI[channel, 0])
    net = tables.networks[channel]
    return (np.asarray(net.sender[:e]), np.asarray(net.receiver[:e]), hV[channel, :e, 0, :].copy(), hT[channel, :e].copy(),
            sI[channel, :e, _SI_HAS] != 0)  # fmt: skip


# ---------------------------------------------------------------- the kernel functions
# The arithmetic is that of :mod:`shoal.models.link` (inlined); these functions only walk
# the links, slots and ring buffers of the arrays packed above.


def _n_dist(pos: Any, s: Any, r: Any) -> Any:
    """Distance from sender s to receiver r: horizontal (link.distance) on (x, y) position rows, 3-D
    (link.distance_3d) on (x, y, z) rows, as Network._distance."""
    if pos.shape[1] >= 3:
        return link.distance_3d(pos[s, 0], pos[s, 1], pos[s, 2], pos[r, 0], pos[r, 1], pos[r, 2])
    return link.distance(pos[s, 0], pos[s, 1], pos[r, 0], pos[r, 1])


def _n_hist_at(nF: Any, cI: Any, hist: Any, cS: Any, pay: Any, c: Any, t_d: Any, row: Any, tau: Any, out: Any) -> None:
    """Sender ``row``'s channel value at the past time t_d into ``out`` (3,) (Network._history_at)."""
    h = nF[_NF_DT]
    t0 = nF[_NF_T0]
    H = cI[c, 2]
    k, a = link.history_span(int(cS[c, 0]), H)
    t_last = t0 + k * h
    if t_d > t_last:
        s = link.ahead_fraction(t_d, t_last, tau - t_last)
        for d in range(DOF):
            out[d] = link.blend(s, hist[c, k % H, row, d], pay[c, row, d])
        return
    p, fp, lo_f, x = link.history_stencil(t_d, t0, h, k, a)
    if p == fp:
        for d in range(DOF):
            out[d] = hist[c, int(p) % H, row, d]
        return
    lo = int(lo_f)
    if k - a + 1 >= 4:
        w0, w1, w2, w3 = link.cubic_weights(x)
        i0 = max(lo, 0) % H
        i1 = (lo + 1) % H
        i2 = (lo + 2) % H
        i3 = (lo + 3) % H
        for d in range(DOF):
            out[d] = link.cubic_value(
                w0, w1, w2, w3, hist[c, i0, row, d], hist[c, i1, row, d], hist[c, i2, row, d], hist[c, i3, row, d]
            )
        return
    i0 = max(lo, 0) % H
    i1 = max(min(lo + 1, k), 0) % H
    for d in range(DOF):
        out[d] = link.blend(x, hist[c, i0, row, d], hist[c, i1, row, d])


def _n_send(net: Any, c: Any, t: Any) -> None:
    """The senders of channel c whose schedule fires at t send (Network._firing, Network._send)."""
    nI, nF, cI, lI, lF, lZ = net[_A_NI], net[_A_NF], net[_A_CI], net[_A_LI], net[_A_LF], net[_A_LZ]
    pkT, pkV, pkL, sI, nxt = net[_A_PKT], net[_A_PKV], net[_A_PKL], net[_A_SI], net[_A_NXT]
    pay, rates, pos = net[_A_PAY], net[_A_RATES], net[_A_POS]
    n1 = nxt.shape[1]
    sched = nI[_NI_SCHED] != 0
    interval = nF[_NF_INTERVAL]
    maxd = nF[_NF_MAXD]
    K = cI[c, 1]
    for e in range(cI[c, 0]):
        r = lI[c, e, 0]
        s = lI[c, e, 1]
        if sched and not link.is_due(nxt[c, s], t):  # the sender's schedule does not fire (nxt moves on below)
            continue
        k = sI[c, e, _SI_NPK]
        dist = _n_dist(pos, s, r)
        jit = lF[c, e, _LF_JIT]
        jitter = jit * link.unit_draw(lZ[c, e, 1], k) if jit > 0 else 0.0
        delay = link.packet_delay(lF[c, e, _LF_DELAY], lF[c, e, _LF_PDUR], jitter, link.travel_time(dist, lF[c, e, _LF_SOUND]))
        u = link.unit_draw(lZ[c, e, 0], k)
        model = lI[c, e, 2]
        p_loss = lF[c, e, _LF_LOSS]
        if model == link.LOSS_GILBERT_ELLIOTT:
            bad = link.gilbert_elliott_bad(
                sI[c, e, _SI_BAD], link.unit_draw(lZ[c, e, 2], k), lF[c, e, _LF_PGB], lF[c, e, _LF_PBG]
            )
            sI[c, e, _SI_BAD] = bad
            p_loss = 1.0 * bad
        elif model == link.LOSS_RANGE:
            p_loss = link.range_loss(p_loss, dist, lF[c, e, _LF_RREL], lF[c, e, _LF_RANGE])
        dropped = link.is_lost(u, p_loss, dist, lF[c, e, _LF_RANGE]) or delay > maxd
        sI[c, e, _SI_SENT] += 1
        sI[c, e, _SI_NPK] += 1
        if dropped:
            sI[c, e, _SI_LOST] += 1
            continue
        slot = k % K
        if pkL[c, e, slot] != 0:
            sI[c, e, _SI_OVER] += 1
        pkT[c, e, slot, 0] = t
        pkT[c, e, slot, 1] = t + delay
        step = lF[c, e, _LF_QSTEP]
        for d in range(DOF):
            v = pay[c, s, d]
            pkV[c, e, slot, 0, d] = link.quantize(v, step, lF[c, e, _LF_QSPAN]) if step > 0 else v
            pkV[c, e, slot, 1, d] = rates[s, d]
            pkV[c, e, slot, 2, d] = pay[c, r, d]
        pkL[c, e, slot] = 1
    if sched:  # the senders that fired move on to their next send time (after the links read the old one)
        for s in range(n1):
            if link.is_due(nxt[c, s], t):
                nxt[c, s] = link.next_send(nxt[c, s], t, interval)


def _n_commit(net: Any, c: Any, t: Any, start: Any) -> None:
    """Network.start (``start``) or Network.commit of channel c at the step time t."""
    nI, nxt0, cI, lI, lF = net[_A_NI], net[_A_NXT0], net[_A_CI], net[_A_LI], net[_A_LF]
    pkT, pkV, pkL, sI, sF = net[_A_PKT], net[_A_PKV], net[_A_PKL], net[_A_SI], net[_A_SF]
    hT, hV, nxt, hist, cS = net[_A_HT], net[_A_HV], net[_A_NXT], net[_A_HIST], net[_A_CS]
    pay, rates = net[_A_PAY], net[_A_RATES]
    E = cI[c, 0]
    K = cI[c, 1]
    H = cI[c, 2]
    n1 = hist.shape[2]
    if start:
        for e in range(E):
            r = lI[c, e, 0]
            s = lI[c, e, 1]
            hT[c, e] = t
            step = lF[c, e, _LF_QSTEP]
            for d in range(DOF):
                v = pay[c, s, d]
                hV[c, e, 0, d] = link.quantize(v, step, lF[c, e, _LF_QSPAN]) if step > 0 else v
                hV[c, e, 1, d] = rates[s, d]
                hV[c, e, 2, d] = pay[c, r, d]
            sI[c, e, _SI_HAS] = 1
        for s in range(n1):
            nxt[c, s] = nxt0[s]
    cnt = int(cS[c, 0])
    for s in range(n1):
        for d in range(DOF):
            hist[c, cnt % H, s, d] = pay[c, s, d]
    cS[c, 0] = cnt + 1
    if nI[_NI_CONT] != 0:
        return
    if not start:
        for e in range(E):
            best = -1
            n_arr = 0
            for kk in range(K):
                if pkL[c, e, kk] == 0 or not link.is_due(pkT[c, e, kk, 1], t):
                    continue
                n_arr += 1
                lat = pkT[c, e, kk, 1] - pkT[c, e, kk, 0]
                sF[c, e, _SF_LAT] += lat
                if lat > sF[c, e, _SF_LATMAX]:
                    sF[c, e, _SF_LATMAX] = lat
                if pkT[c, e, kk, 0] > hT[c, e] and (best < 0 or pkT[c, e, kk, 0] > pkT[c, e, best, 0]):
                    best = kk
                pkL[c, e, kk] = 0
            sI[c, e, _SI_DELIV] += n_arr
            if best >= 0:
                hT[c, e] = pkT[c, e, best, 0]
                for q in range(3):
                    for d in range(DOF):
                        hV[c, e, q, d] = pkV[c, e, best, q, d]
                sI[c, e, _SI_HAS] = 1
            if sI[c, e, _SI_HAS] != 0:  # the age of what the receiver holds at this step time
                age = t - hT[c, e]
                sF[c, e, _SF_AGE] += age
                if age > sF[c, e, _SF_AGEMAX]:
                    sF[c, e, _SF_AGEMAX] = age
                sI[c, e, _SI_NAGE] += 1
    _n_send(net, c, t)


def _n_disagreement(net: Any, c: Any, tau: Any) -> None:
    """ex[c] = the disagreement e_i = sum_l w_l (own_l - sent_l) from what receivers hold at tau (Network.received)."""
    nI, nF, cI, lI, lF, W, TS = net[_A_NI], net[_A_NF], net[_A_CI], net[_A_LI], net[_A_LF], net[_A_W], net[_A_TS]
    pkT, pkV, pkL, sI, hT, hV = net[_A_PKT], net[_A_PKV], net[_A_PKL], net[_A_SI], net[_A_HT], net[_A_HV]
    hist, cS, pay, pos, scratch, ex = net[_A_HIST], net[_A_CS], net[_A_PAY], net[_A_POS], net[_A_RATES], net[_A_EX]
    n = ex.shape[1]
    for i in range(n):
        for d in range(DOF):
            ex[c, i, d] = 0.0
    cont = nI[_NI_CONT] != 0
    extrap = 1.0 * nI[_NI_EXTRAP]
    dself = nI[_NI_DSELF] != 0
    cutoff = cont and nI[_NI_CUTOFF] != 0  # the packets' range is a loss at the send time
    prox = nI[_NI_PROX] != 0
    sound = nI[_NI_SOUND] != 0
    maxd = nF[_NF_MAXD]
    stale = nF[_NF_STALE]
    K = cI[c, 1]
    graph = link.schedule_entry(TS, nI[_NI_S], tau)
    snt = scratch[0]
    own = scratch[1]
    for e in range(cI[c, 0]):
        r = lI[c, e, 0]
        s = lI[c, e, 1]
        w = W[c, graph, e]
        dist = _n_dist(pos, s, r) if (prox or cutoff or (cont and sound)) else 0.0
        if prox or cutoff:
            w = link.weight_in_range(w, lF[c, e, _LF_AGENT], dist, nF[_NF_PROX], lF[c, e, _LF_RANGE] if cutoff else np.inf)
        if cont:
            travel = link.travel_time(dist, lF[c, e, _LF_SOUND]) if sound else 0.0
            dl = link.capped_delay(link.packet_delay(lF[c, e, _LF_DELAY], lF[c, e, _LF_PDUR], 0.0, travel), maxd)
            if dl > 0:
                _n_hist_at(nF, cI, hist, cS, pay, c, tau - dl, s, tau, snt)
                if dself:
                    _n_hist_at(nF, cI, hist, cS, pay, c, tau - dl, r, tau, own)
                else:
                    for d in range(DOF):
                        own[d] = pay[c, r, d]
            else:
                for d in range(DOF):
                    snt[d] = pay[c, s, d]
                    own[d] = pay[c, r, d]
            for d in range(DOF):
                ex[c, r, d] += w * (own[d] - snt[d])
            continue
        best = -1
        for kk in range(K):
            if pkL[c, e, kk] != 0 and link.is_due(pkT[c, e, kk, 1], tau) and pkT[c, e, kk, 0] > hT[c, e]:
                if best < 0 or pkT[c, e, kk, 0] > pkT[c, e, best, 0]:
                    best = kk
        send = hT[c, e] if best < 0 else pkT[c, e, best, 0]
        age = tau - send
        if not (sI[c, e, _SI_HAS] != 0 and link.is_fresh(age, stale)):
            w = 0.0
        for d in range(DOF):
            if best < 0:
                v = hV[c, e, 0, d]
                rt = hV[c, e, 1, d]
                ow = hV[c, e, 2, d]
            else:
                v = pkV[c, e, best, 0, d]
                rt = pkV[c, e, best, 1, d]
                ow = pkV[c, e, best, 2, d]
            o = ow if dself else pay[c, r, d]
            ex[c, r, d] += w * (o - link.held_value(v, rt, age, extrap))


def _n_positions(X: Any, lp: Any, net: Any) -> None:
    """The horizontal positions of the agents (rows of the state X) and of the leader (lp) for the links' ranges."""
    pos = net[_A_POS]
    n = X.shape[0]
    for i in range(n):
        pos[i, 0] = X[i, COL_ETA]
        pos[i, 1] = X[i, COL_ETA + 1]
    pos[n, 0] = lp[0]
    pos[n, 1] = lp[1]


def _n_deliver(net: Any, c: Any, tau: Any, at_step: Any) -> None:
    """Channel c, its payload ``pay[c]`` set: commit at the first evaluation of a step time, then its disagreement.

    NetworkContext.disagreement after the payload: at a new step time (``at_step`` and tau after the
    last commit) the rates over the last step, Network.start or Network.commit; then ``ex[c]``.
    """
    cS, last, pay, rates = net[_A_CS], net[_A_LAST], net[_A_PAY], net[_A_RATES]
    n1 = pay.shape[1]
    if at_step and tau > cS[c, 1]:
        start = cS[c, 3] == 0.0
        for s in range(n1):
            for d in range(DOF):
                if not start and tau > cS[c, 2]:
                    rates[s, d] = (pay[c, s, d] - last[c, s, d]) / (tau - cS[c, 2])
                else:
                    rates[s, d] = 0.0
        _n_commit(net, c, tau, start)
        cS[c, 1] = tau
        cS[c, 2] = tau
        cS[c, 3] = 1.0
        for s in range(n1):
            for d in range(DOF):
                last[c, s, d] = pay[c, s, d]
    _n_disagreement(net, c, tau)


def _n_block_channel(net: Any, c: Any, vals: Any, l0: Any, l1: Any, l2: Any, tau: Any, at_step: Any) -> None:
    """Channel c of a compiled block: the agents' sent values ``vals`` (N, DOF) and the leader's (l0, l1, l2)
    as its payload, then :func:`_n_deliver` (``ex[c]`` receives the disagreement the block's ``step`` reads)."""
    pay = net[_A_PAY]
    n = vals.shape[0]
    for i in range(n):
        for d in range(DOF):
            pay[c, i, d] = vals[i, d]
    pay[c, n, 0] = l0
    pay[c, n, 1] = l1
    pay[c, n, 2] = l2
    _n_deliver(net, c, tau, at_step)


def _n_exchange(Xc: Any, X: Any, tau: Any, at_step: Any, lp: Any, lv: Any, law: Any, net: Any) -> None:
    """Before a controller evaluation at tau: every channel's payload, commit at a new step time, disagreement.

    The payloads are those of the controllers' ``graph.disagreement`` calls, in call order;
    ``net[_A_EX]`` (ex) receives each channel's disagreement for :func:`shoal.sim.engines.scalar_kernel._k_control`.
    ``law``: the run's :class:`shoal.sim.engines.scalar_records.Laws` (mode flags, consensus parameters, offsets).
    The payloads are computed from the controllers' view ``Xc`` (the navigation estimate when sensors are
    on board, else the state), the links' ranges from the true state ``X``, as in the numpy engine.
    """
    ipar, fpar, sigma = law.ipar, law.fpar, law.sigma
    nI, pay, ex = net[_A_NI], net[_A_PAY], net[_A_EX]
    n = Xc.shape[0]
    _n_positions(X, lp, net)
    ctrl = ipar[_I_CTRL]
    for c in range(nI[_NI_NCH]):
        # ---- the payload of channel c (N agents + the leader row)
        if ctrl == CTRL_CONSENSUS:
            if c == 0:  # z1d - sigma, leader p
                for i in range(n):
                    for d in range(DOF):
                        pay[c, i, d] = Xc[i, COL_XC + d] - sigma[i, d]
                for d in range(DOF):
                    pay[c, n, d] = lp[d]
            else:  # z1d_dot from the z1d disagreement (consensus generator 3.2.6), leader v
                xi1 = fpar[_F_XI1]
                xi2 = fpar[_F_XI2]
                sm = fpar[_F_SMOOTH]
                for i in range(n):
                    if ipar[_I_NORM] == NORM_VECTOR:
                        g, _ = consensus.vector_factors(ex[0, i, 0], ex[0, i, 1], ex[0, i, 2], sm)
                        for d in range(DOF):
                            pay[c, i, d] = consensus.desired_rate(xi1, xi2, ex[0, i, d], g)
                    else:
                        for d in range(DOF):
                            g1 = consensus.component_factor(ex[0, i, d], sm)
                            pay[c, i, d] = consensus.desired_rate(xi1, xi2, ex[0, i, d], g1)
                for d in range(DOF):
                    pay[c, n, d] = lv[d]
        elif ctrl == CTRL_STATE_CONSENSUS:
            for i in range(n):
                if c == 0:  # eta - sigma, leader p
                    for d in range(DOF):
                        pay[c, i, d] = Xc[i, COL_ETA + d] - sigma[i, d]
                else:  # earth velocity z2, leader v
                    cs = np.cos(Xc[i, COL_PSI])
                    sn = np.sin(Xc[i, COL_PSI])
                    nu = (Xc[i, COL_NU], Xc[i, COL_NU + 1], Xc[i, COL_NU + 2])
                    pay[c, i, 0], pay[c, i, 1], pay[c, i, 2] = fossen3.to_earth(cs, sn, nu[0], nu[1], nu[2])
            for d in range(DOF):
                pay[c, n, d] = lp[d] if c == 0 else lv[d]
        else:  # CTRL_MODEL_DEPENDENT, ModelDependentTracking: vhat (leader v), eta - sigma (leader p), q_dot - vhat (0)
            for i in range(n):
                if c == 0:
                    for d in range(DOF):
                        pay[c, i, d] = Xc[i, COL_XC + d]
                elif c == 1:
                    for d in range(DOF):
                        pay[c, i, d] = Xc[i, COL_ETA + d] - sigma[i, d]
                else:
                    cs = np.cos(Xc[i, COL_PSI])
                    sn = np.sin(Xc[i, COL_PSI])
                    q0, q1, q2 = fossen3.to_earth(cs, sn, Xc[i, COL_NU], Xc[i, COL_NU + 1], Xc[i, COL_NU + 2])
                    pay[c, i, 0] = q0 - Xc[i, COL_XC]
                    pay[c, i, 1] = q1 - Xc[i, COL_XC + 1]
                    pay[c, i, 2] = q2 - Xc[i, COL_XC + 2]
            for d in range(DOF):
                pay[c, n, d] = lv[d] if c == 0 else (lp[d] if c == 1 else 0.0)
        _n_deliver(net, c, tau, at_step)


#: The kernel functions, compiled in place by :func:`compile_functions`.
JITTED = (
    "_n_dist",
    "_n_hist_at",
    "_n_send",
    "_n_commit",
    "_n_disagreement",
    "_n_positions",
    "_n_deliver",
    "_n_block_channel",
    "_n_exchange",
)


def _compile() -> bool:
    import numba

    register_models()
    drop_if_models_changed(_n_dist)  # the module's cached functions: numba's cache does not see the models they inline
    # without NRT (_nrt=False, an option numba's type stubs do not list): they allocate nothing, and every array they
    # take out of the network tuple was otherwise an atomic reference-count increment and decrement per call
    no_nrt: Any = numba.njit
    jit = no_nrt(cache=True, error_model="numpy", fastmath=False, nogil=True, _nrt=False)
    g = globals()
    for name in JITTED:
        g[name] = jit(g[name])
    return True


_COMPILED: BuildOnce[bool] = BuildOnce(_compile)


def compile_functions() -> None:
    """Replace the kernel functions (:data:`JITTED`) in this module by their numba functions (compiled, or loaded
    from numba's disk cache), once per process, whichever kernel asks first: the scalar kernel
    (:mod:`shoal.sim.engines.scalar_kernel`) and the path-following exchange (:mod:`shoal.sim.engines.remus_network`)."""
    _COMPILED.get()
