"""The communication network of :mod:`shoal.network` inside the compiled scalar kernel.

The numpy engine drives :class:`shoal.network.channel.Network` through
:class:`shoal.network.exchange.NetworkContext`; this module does the same arithmetic with
scalar loops in the compiled kernel of :mod:`shoal.sim.fast`, on arrays prepared here
from the very :class:`~shoal.network.channel.Network` objects the numpy engine builds
(same links, keys, weights, buffer sizes), so the two engines give the same run:

* continuous delay: every sender's value is kept at the step times in a ring buffer of
  ``Network.history`` samples (the largest delay over the step, plus a margin) and read
  at ``tau - d`` with the same cubic Lagrange interpolation (linear towards the current
  value after the last step, the initial value before ``t0``);
* packets: every step, every ``broadcast_period`` or in the TDMA slots; fixed delay,
  jitter, packet duration and range over the speed of sound; Bernoulli, Gilbert-Elliott
  and range-dependent loss, hard range cutoff; quantization; zero-order or extrapolating
  hold; staleness; schedules of graphs and proximity graphs;
* the draws are the counter-based SplitMix64 hashes of :mod:`shoal.network.draws`: the
  hash of (seed, stream, link) is computed here with numpy (:func:`~shoal.network.draws.link_prefix`)
  and the kernel finishes it with the packet number in 64-bit integer arithmetic.

One network state per *channel* (the values a controller exchanges: ``z1d`` and
``z1d_dot``; ``eta`` and ``z2``; ``vhat``, ``eta`` and ``q_dot_error``), committed at
the first evaluation of every step time, as the numpy engine does.

The kernel functions (``_n_*``) are plain Python here; :func:`shoal.sim.fast._build_kernel`
compiles them with numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.graphs.graph import CommGraph
from shoal.models import consensus, fossen3
from shoal.network.channel import Network, build_network
from shoal.network.draws import STREAM_BURST, STREAM_JITTER, STREAM_LOSS, link_prefix
from shoal.network.params import NetworkParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Tolerance on schedule comparisons (s), as in :mod:`shoal.network.channel`.
TIME_EPS = 1e-9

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
# sI: per-link integer state
_SI_HAS, _SI_NPK, _SI_BAD, _SI_SENT, _SI_LOST, _SI_DELIV, _SI_OVER = range(7)
_N_SI = 7

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S11 = np.uint64(11)
_S27 = np.uint64(27)
_S30 = np.uint64(30)
_S31 = np.uint64(31)


@dataclass(frozen=True)
class NetworkTables:
    """The arrays of one run's network for the kernel (``arrays``) and the channels' networks."""

    networks: tuple[Network, ...]
    arrays: tuple[Any, ...]

    @property
    def n_channels(self) -> int:
        """Number of exchanged channels (0: the controller exchanges nothing)."""
        return len(self.networks)

    def statistics(self) -> dict[str, float]:
        """Packets sent, lost, delivered and mean latency of the first channel (as the numpy engine reports)."""
        if not self.networks or self.networks[0].params.is_continuous:
            return {}
        cI, sI, sF = self.arrays[3], self.arrays[12], self.arrays[13]
        e = int(cI[0, 0])
        delivered = int(sI[0, :e, _SI_DELIV].sum())
        return {
            "network_packets_sent": int(sI[0, :e, _SI_SENT].sum()),
            "network_packets_lost": int(sI[0, :e, _SI_LOST].sum()),
            "network_packets_delivered": delivered,
            "network_mean_latency_s": float(sF[0, :e, 0].sum() / delivered) if delivered else float("nan"),
        }


def network_tables(params: NetworkParams, graphs: list[CommGraph], dt: float, t0: float) -> NetworkTables:
    """The kernel arrays of a run whose controller exchanges one channel per graph of ``graphs`` (in call order)."""
    nets = [build_network(params, g, dt, 3) for g in graphs]
    n = graphs[0].n_agents if graphs else 0
    return NetworkTables(tuple(nets), _pack(nets, params, n, dt, t0))


def _pack(nets: list[Network], params: NetworkParams, n: int, dt: float, t0: float) -> tuple[Any, ...]:
    C = max(1, len(nets))
    E = max([1] + [net.n_links for net in nets])
    K = max([1] + [net.capacity for net in nets])
    H = max([1] + [net.history for net in nets])
    S = max([1] + [net.t_starts.size for net in nets])
    N1 = n + 1
    nI = np.zeros(_N_NI, dtype=np.int64)
    nF = np.zeros(_N_NF)
    cI = np.zeros((C, 3), dtype=np.int64)
    lI = np.zeros((C, E, 3), dtype=np.int64)
    lF = np.zeros((C, E, _N_LF))
    lZ = np.zeros((C, E, 3), dtype=np.uint64)
    W = np.zeros((C, S, E))
    TS = np.full(S, -np.inf)
    nxt0 = np.full(N1, float(t0))
    nI[_NI_NCH], nI[_NI_N] = len(nets), n
    nF[_NF_DT], nF[_NF_T0] = dt, t0
    if nets:
        net0 = nets[0]
        nI[_NI_CONT] = int(params.is_continuous)
        nI[_NI_SCHED] = int(params.tdma_slot > 0 or params.broadcast_period > 0)
        nI[_NI_EXTRAP] = int(params.hold == "extrapolate")
        nI[_NI_DSELF] = int(params.delay_self)
        nI[_NI_PROX] = int(math.isfinite(params.proximity_range))
        nI[_NI_S] = net0.t_starts.size
        nF[_NF_INTERVAL] = net0._interval()
        nF[_NF_MAXD] = params.max_delay
        nF[_NF_STALE] = params.stale_after
        nF[_NF_PROX] = params.proximity_range
        TS[: net0.t_starts.size] = net0.t_starts
        nxt0 = np.array(net0._first_send(t0), dtype=np.float64)
    for c, net in enumerate(nets):
        e = net.n_links
        cI[c] = (e, net.capacity, net.history)
        lI[c, :e, 0], lI[c, :e, 1], lI[c, :e, 2] = net.receiver, net.sender, net.loss_model
        cols = (net.delay, net.sound_speed, net.packet_duration, net.jitter, net.loss, net.p_gb, net.p_bg,
                net.range, net.range_reliable, net.q_step, net.q_span, net.is_agent_link.astype(float))  # fmt: skip
        for j, col in enumerate(cols):
            lF[c, :e, j] = col
        for j, stream in enumerate((STREAM_LOSS, STREAM_JITTER, STREAM_BURST)):
            lZ[c, :e, j] = link_prefix(params.seed, stream, net.key)
        W[c, : net.weights.shape[0], :e] = net.weights
        nI[_NI_CUTOFF] |= int(net.has_range_cutoff)
        nI[_NI_SOUND] |= int(net.fixed_delays is None)
    # state
    pkT = np.zeros((C, E, K, 2))
    pkT[..., 0] = -np.inf
    pkT[..., 1] = np.inf
    pkV = np.zeros((C, E, K, 3, 3))
    pkL = np.zeros((C, E, K), dtype=np.int64)
    hT = np.zeros((C, E))
    hV = np.zeros((C, E, 3, 3))
    sI = np.zeros((C, E, _N_SI), dtype=np.int64)
    sF = np.zeros((C, E, 2))
    nxt = np.zeros((C, N1))
    hist = np.zeros((C, H, N1, 3))
    cS = np.zeros((C, 4))  # hist_count, last_commit, last_time, started
    cS[:, 1] = -np.inf
    cS[:, 2] = -np.inf
    last = np.zeros((C, N1, 3))
    pay = np.zeros((C, N1, 3))
    rates = np.zeros((N1, 3))
    pos = np.zeros((N1, 2))
    ex = np.zeros((C, max(n, 1), 3))
    return (nI, nF, nxt0, cI, lI, lF, lZ, W, TS, pkT, pkV, pkL, sI, sF, hT, hV, nxt, hist, cS, last, pay, rates, pos, ex)


# ---------------------------------------------------------------- the kernel functions
def _n_uniform(prefix: Any, k: Any) -> Any:
    """SplitMix64's last round of :func:`shoal.network.draws.uniform` for packet ``k`` of a link."""
    z = prefix + np.uint64(k) * _GOLDEN + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return np.float64(z >> _S11) * 1.1102230246251565e-16  # 2 ** -53


def _n_dist(pos: Any, a: Any, b: Any) -> Any:
    dx = pos[a, 0] - pos[b, 0]
    dy = pos[a, 1] - pos[b, 1]
    return np.sqrt(dx * dx + dy * dy)


def _n_quant(v: Any, step: Any, span: Any) -> Any:
    if step > 0:
        q = np.rint(v / step) * step
        return min(max(q, -span), span)
    return v


def _n_weight(nI: Any, nF: Any, lF: Any, W: Any, TS: Any, pos: Any, c: Any, e: Any, r: Any, s: Any, tau: Any) -> Any:
    """The graph's weight of link e in force at tau (schedule of graphs, proximity): Network.weights_at."""
    kk = -1
    for j in range(nI[8]):
        if TS[j] <= tau + 1e-9:
            kk += 1
    if kk < 0:
        kk = 0
    w = W[c, kk, e]
    if nI[7] != 0 and lF[c, e, 11] != 0.0 and _n_dist(pos, s, r) > nF[3]:
        w = 0.0
    return w


def _n_hist_at(nF: Any, cI: Any, hist: Any, cS: Any, pay: Any, c: Any, t_d: Any, row: Any, tau: Any, out: Any) -> None:
    """Sender ``row``'s channel value at the past time t_d into ``out`` (3,) (Network._history_at)."""
    h = nF[4]
    t0 = nF[5]
    H = cI[c, 2]
    cnt = int(cS[c, 0])
    k = cnt - 1
    first = max(0, cnt - H)
    a = -1 if first == 0 else first
    t_last = t0 + k * h
    if t_d > t_last:
        span = tau - t_last
        s = (t_d - t_last) / span if span > 0 else 1.0
        for d in range(3):
            out[d] = (1.0 - s) * hist[c, k % H, row, d] + s * pay[c, row, d]
        return
    p = min(max((t_d - t0) / h, 0.0), float(k))
    fp = np.floor(p)
    if p == fp:
        for d in range(3):
            out[d] = hist[c, int(p) % H, row, d]
        return
    if k - a + 1 >= 4:
        lo = min(max(int(fp) - 1, a), k - 3)
        x = p - lo
        w0 = -(x - 1.0) * (x - 2.0) * (x - 3.0) / 6.0
        w1 = x * (x - 2.0) * (x - 3.0) / 2.0
        w2 = -x * (x - 1.0) * (x - 3.0) / 2.0
        w3 = x * (x - 1.0) * (x - 2.0) / 6.0
        i0 = max(lo, 0) % H
        i1 = (lo + 1) % H
        i2 = (lo + 2) % H
        i3 = (lo + 3) % H
        for d in range(3):
            out[d] = w0 * hist[c, i0, row, d] + w1 * hist[c, i1, row, d] + w2 * hist[c, i2, row, d] + w3 * hist[c, i3, row, d]
        return
    lo = min(max(int(fp), max(a, 0)), max(k - 1, 0))
    x = p - lo
    i0 = max(lo, 0) % H
    i1 = max(min(lo + 1, k), 0) % H
    for d in range(3):
        out[d] = (1.0 - x) * hist[c, i0, row, d] + x * hist[c, i1, row, d]


def _n_send(
    nI: Any, nF: Any, cI: Any, lI: Any, lF: Any, lZ: Any, pkT: Any, pkV: Any, pkL: Any, sI: Any, nxt: Any,
    pay: Any, rates: Any, pos: Any, c: Any, t: Any,
) -> None:  # fmt: skip
    """The senders whose schedule fires at t send (Network._firing, Network._send)."""
    n1 = nxt.shape[1]
    sched = nI[3] != 0
    interval = nF[0]
    maxd = nF[1]
    fire = np.ones(n1, dtype=np.bool_)
    if sched:
        for s in range(n1):
            fire[s] = nxt[c, s] <= t + 1e-9
            while nxt[c, s] <= t + 1e-9:
                nxt[c, s] += interval
    K = cI[c, 1]
    for e in range(cI[c, 0]):
        r = lI[c, e, 0]
        s = lI[c, e, 1]
        if not fire[s]:
            continue
        k = sI[c, e, 1]
        dist = _n_dist(pos, s, r)
        delay = lF[c, e, 0] + lF[c, e, 2]
        jit = lF[c, e, 3]
        if jit > 0:
            delay = delay + jit * _n_uniform(lZ[c, e, 1], k)
        snd = lF[c, e, 1]
        if snd > 0:
            delay = delay + dist / snd
        u = _n_uniform(lZ[c, e, 0], k)
        model = lI[c, e, 2]
        p_loss = lF[c, e, 4]
        if model == 1:  # Gilbert-Elliott
            v = _n_uniform(lZ[c, e, 2], k)
            bad = v >= lF[c, e, 6] if sI[c, e, 2] != 0 else v < lF[c, e, 5]
            sI[c, e, 2] = 1 if bad else 0
            p_loss = 1.0 if bad else 0.0
        elif model == 2:  # range-dependent
            r0 = lF[c, e, 8]
            r1 = lF[c, e, 7]
            frac = min(max((dist - r0) / (r1 - r0), 0.0), 1.0)
            p_loss = p_loss + (1.0 - p_loss) * frac
        lost = (u < p_loss) or (dist > lF[c, e, 7])
        too_late = delay > maxd
        sI[c, e, 3] += 1
        if lost or too_late:
            sI[c, e, 4] += 1
        sI[c, e, 1] += 1
        if lost or too_late:
            continue
        slot = k % K
        if pkL[c, e, slot] != 0:
            sI[c, e, 6] += 1
        pkT[c, e, slot, 0] = t
        pkT[c, e, slot, 1] = t + delay
        for d in range(3):
            pkV[c, e, slot, 0, d] = _n_quant(pay[c, s, d], lF[c, e, 9], lF[c, e, 10])
            pkV[c, e, slot, 1, d] = rates[s, d]
            pkV[c, e, slot, 2, d] = pay[c, r, d]
        pkL[c, e, slot] = 1


def _n_commit(
    nI: Any, nF: Any, nxt0: Any, cI: Any, lI: Any, lF: Any, lZ: Any, pkT: Any, pkV: Any, pkL: Any, sI: Any, sF: Any,
    hT: Any, hV: Any, nxt: Any, hist: Any, cS: Any, pay: Any, rates: Any, pos: Any, c: Any, t: Any, start: Any,
) -> None:  # fmt: skip
    """Network.start (``start``) or Network.commit of channel c at the step time t."""
    E = cI[c, 0]
    K = cI[c, 1]
    H = cI[c, 2]
    n1 = hist.shape[2]
    if start:
        for e in range(E):
            r = lI[c, e, 0]
            s = lI[c, e, 1]
            hT[c, e] = t
            for d in range(3):
                hV[c, e, 0, d] = _n_quant(pay[c, s, d], lF[c, e, 9], lF[c, e, 10])
                hV[c, e, 1, d] = rates[s, d]
                hV[c, e, 2, d] = pay[c, r, d]
            sI[c, e, 0] = 1
        for s in range(n1):
            nxt[c, s] = nxt0[s]
    cnt = int(cS[c, 0])
    for s in range(n1):
        for d in range(3):
            hist[c, cnt % H, s, d] = pay[c, s, d]
    cS[c, 0] = cnt + 1
    if nI[2] != 0:
        return
    if not start:
        for e in range(E):
            best = -1
            n_arr = 0
            for kk in range(K):
                if pkL[c, e, kk] == 0 or not (pkT[c, e, kk, 1] <= t + 1e-9):
                    continue
                n_arr += 1
                lat = pkT[c, e, kk, 1] - pkT[c, e, kk, 0]
                sF[c, e, 0] += lat
                if lat > sF[c, e, 1]:
                    sF[c, e, 1] = lat
                if pkT[c, e, kk, 0] > hT[c, e] and (best < 0 or pkT[c, e, kk, 0] > pkT[c, e, best, 0]):
                    best = kk
                pkL[c, e, kk] = 0
            sI[c, e, 5] += n_arr
            if best >= 0:
                hT[c, e] = pkT[c, e, best, 0]
                for q in range(3):
                    for d in range(3):
                        hV[c, e, q, d] = pkV[c, e, best, q, d]
                sI[c, e, 0] = 1
    _n_send(nI, nF, cI, lI, lF, lZ, pkT, pkV, pkL, sI, nxt, pay, rates, pos, c, t)


def _n_disagreement(
    nI: Any, nF: Any, cI: Any, lI: Any, lF: Any, W: Any, TS: Any, pkT: Any, pkV: Any, pkL: Any, sI: Any,
    hT: Any, hV: Any, hist: Any, cS: Any, pay: Any, pos: Any, scratch: Any, ex: Any, c: Any, tau: Any,
) -> None:  # fmt: skip
    """ex[c] = the disagreement e_i = sum_l w_l (own_l - sent_l) from what receivers hold at tau (Network.received)."""
    n = ex.shape[1]
    for i in range(n):
        for d in range(3):
            ex[c, i, d] = 0.0
    cont = nI[2] != 0
    extrap = nI[4] != 0
    dself = nI[5] != 0
    cutoff = nI[6] != 0
    sound = nI[9] != 0
    maxd = nF[1]
    stale = nF[2]
    K = cI[c, 1]
    snt = scratch[0]
    own = scratch[1]
    for e in range(cI[c, 0]):
        r = lI[c, e, 0]
        s = lI[c, e, 1]
        w = _n_weight(nI, nF, lF, W, TS, pos, c, e, r, s, tau)
        if cont:
            dl = lF[c, e, 0] + lF[c, e, 2]
            if sound and lF[c, e, 1] > 0:
                dl = dl + _n_dist(pos, s, r) / lF[c, e, 1]
            dl = min(dl, maxd)
            if cutoff and _n_dist(pos, s, r) > lF[c, e, 7]:
                w = 0.0
            if dl > 0:
                _n_hist_at(nF, cI, hist, cS, pay, c, tau - dl, s, tau, snt)
                if dself:
                    _n_hist_at(nF, cI, hist, cS, pay, c, tau - dl, r, tau, own)
                else:
                    for d in range(3):
                        own[d] = pay[c, r, d]
            else:
                for d in range(3):
                    snt[d] = pay[c, s, d]
                    own[d] = pay[c, r, d]
            for d in range(3):
                ex[c, r, d] += w * (own[d] - snt[d])
            continue
        best = -1
        for kk in range(K):
            if pkL[c, e, kk] != 0 and pkT[c, e, kk, 1] <= tau + 1e-9 and pkT[c, e, kk, 0] > hT[c, e]:
                if best < 0 or pkT[c, e, kk, 0] > pkT[c, e, best, 0]:
                    best = kk
        send = hT[c, e] if best < 0 else pkT[c, e, best, 0]
        usable = sI[c, e, 0] != 0 and (tau - send) <= stale + 1e-9
        if not usable:
            w = 0.0
        for d in range(3):
            if best < 0:
                v = hV[c, e, 0, d]
                rt = hV[c, e, 1, d]
                ow = hV[c, e, 2, d]
            else:
                v = pkV[c, e, best, 0, d]
                rt = pkV[c, e, best, 1, d]
                ow = pkV[c, e, best, 2, d]
            if extrap:
                v = v + rt * (tau - send)
            o = ow if dself else pay[c, r, d]
            ex[c, r, d] += w * (o - v)


def _n_exchange(X: Any, tau: Any, at_step: Any, lp: Any, lv: Any, ipar: Any, fpar: Any, sigma: Any, net: Any) -> None:
    """Before a controller evaluation at tau: every channel's payload, commit at a new step time, disagreement.

    The payloads are those of the controllers' ``graph.disagreement`` calls, in call order;
    ``net[23]`` (ex) receives each channel's disagreement for :func:`shoal.sim.fast._k_control`.
    """
    nI, nF, nxt0, cI, lI, lF, lZ, W, TS, pkT, pkV, pkL, sI, sF, hT, hV, nxt, hist, cS, last, pay, rates, pos, ex = net
    n = X.shape[0]
    for i in range(n):
        pos[i, 0] = X[i, 0]
        pos[i, 1] = X[i, 1]
    pos[n, 0] = lp[0]
    pos[n, 1] = lp[1]
    ctrl = ipar[0]
    for c in range(nI[0]):
        # ---- the payload of channel c (N agents + the leader row)
        if ctrl == 1:
            if c == 0:  # z1d - sigma, leader p
                for i in range(n):
                    for d in range(3):
                        pay[c, i, d] = X[i, 6 + d] - sigma[i, d]
                for d in range(3):
                    pay[c, n, d] = lp[d]
            else:  # z1d_dot from the z1d disagreement (consensus generator 3.2.6), leader v
                xi1 = fpar[1]
                xi2 = fpar[2]
                sm = fpar[3]
                for i in range(n):
                    if ipar[2] == 0:
                        g, _ = consensus.vector_factors(ex[0, i, 0], ex[0, i, 1], ex[0, i, 2], sm)
                        for d in range(3):
                            pay[c, i, d] = consensus.desired_rate(xi1, xi2, ex[0, i, d], g)
                    else:
                        for d in range(3):
                            g1 = consensus.component_factor(ex[0, i, d], sm)
                            pay[c, i, d] = consensus.desired_rate(xi1, xi2, ex[0, i, d], g1)
                for d in range(3):
                    pay[c, n, d] = lv[d]
        elif ctrl == 2:
            for i in range(n):
                if c == 0:  # eta - sigma, leader p
                    for d in range(3):
                        pay[c, i, d] = X[i, d] - sigma[i, d]
                else:  # earth velocity z2, leader v
                    cs = np.cos(X[i, 2])
                    sn = np.sin(X[i, 2])
                    pay[c, i, 0], pay[c, i, 1], pay[c, i, 2] = fossen3.to_earth(cs, sn, X[i, 3], X[i, 4], X[i, 5])
            for d in range(3):
                pay[c, n, d] = lp[d] if c == 0 else lv[d]
        else:  # ctrl == 3, ModelDependentTracking: vhat (leader v), eta - sigma (leader p), q_dot - vhat (0)
            for i in range(n):
                if c == 0:
                    for d in range(3):
                        pay[c, i, d] = X[i, 6 + d]
                elif c == 1:
                    for d in range(3):
                        pay[c, i, d] = X[i, d] - sigma[i, d]
                else:
                    cs = np.cos(X[i, 2])
                    sn = np.sin(X[i, 2])
                    q0, q1, q2 = fossen3.to_earth(cs, sn, X[i, 3], X[i, 4], X[i, 5])
                    pay[c, i, 0] = q0 - X[i, 6]
                    pay[c, i, 1] = q1 - X[i, 7]
                    pay[c, i, 2] = q2 - X[i, 8]
            for d in range(3):
                pay[c, n, d] = lv[d] if c == 0 else (lp[d] if c == 1 else 0.0)
        # ---- commit at the first evaluation of a step time
        if at_step and tau > cS[c, 1]:
            start = cS[c, 3] == 0.0
            for s in range(n + 1):
                for d in range(3):
                    if not start and tau > cS[c, 2]:
                        rates[s, d] = (pay[c, s, d] - last[c, s, d]) / (tau - cS[c, 2])
                    else:
                        rates[s, d] = 0.0
            _n_commit(nI, nF, nxt0, cI, lI, lF, lZ, pkT, pkV, pkL, sI, sF, hT, hV, nxt, hist, cS, pay, rates, pos, c, tau, start)
            cS[c, 1] = tau
            cS[c, 2] = tau
            cS[c, 3] = 1.0
            for s in range(n + 1):
                for d in range(3):
                    last[c, s, d] = pay[c, s, d]
        _n_disagreement(nI, nF, cI, lI, lF, W, TS, pkT, pkV, pkL, sI, hT, hV, hist, cS, pay, pos, rates, ex, c, tau)


JITTED = (
    "_n_uniform",
    "_n_dist",
    "_n_quant",
    "_n_weight",
    "_n_hist_at",
    "_n_send",
    "_n_commit",
    "_n_disagreement",
    "_n_exchange",
)
