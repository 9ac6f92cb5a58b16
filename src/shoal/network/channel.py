"""The network block: what each receiver holds from each sender, at any time of a run.

The engine drives it with three calls, all on explicit state:

* :meth:`Network.start` at the initial time, with every sender's first message;
* :meth:`Network.received` at every stage time ``tau`` of the integrator: per link, the
  value the receiver holds from the sender, its own value to compare it with, and the
  weight the link carries now (0 while nothing usable has arrived, the link is out of
  range, stale, or absent from the graph in force).  It changes nothing;
* :meth:`Network.commit` at the end of every step: packets that have arrived are taken
  into the receivers' holds, and the senders whose schedule fires send their next message.

Two regimes (:attr:`NetworkParams.is_continuous`):

* **continuous** - no loss, no jitter, no packet schedule: a receiver sees
  ``x_j(tau - d_ij)``, a delay-differential system.  The value is interpolated in the
  senders' history, kept at the step times in a ring buffer sized by the largest delay,
  with the cubic Lagrange polynomial through the four samples around ``tau - d``
  (error O(h^4), matching rk4); a delay shorter than the time since the last step is
  interpolated linearly towards the current value.  A zero delay gives the current value
  exactly, so an all-zero network equals the ideal exchange to the bit.
* **packetised** - messages leave at the senders' schedule (every step, every
  ``broadcast_period``, or in their TDMA slot), each with its send time; each packet takes
  its link's delay (fixed + jitter + packet duration + range / sound speed at send time)
  or is lost (Bernoulli, Gilbert-Elliott, range-dependent, range cutoff); the receiver
  holds the freshest packet that has arrived (``zoh``, or ``extrapolate``: moved on by the
  packet's rate).  Packets in flight live in a ring buffer per link sized by the largest
  delay over the send interval.

Senders are the agents ``0..N-1`` and the virtual leader, index ``N`` in the value arrays.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.graphs.graph import CommGraph
from shoal.models import link
from shoal.models.link import LOSS_GILBERT_ELLIOTT, LOSS_RANGE
from shoal.models.link_tables import LOSS_CODE, Csr, LinkTables, first_send, link_statistics, link_tables, send_interval
from shoal.network.draws import STREAM_BURST, STREAM_JITTER, STREAM_LOSS, uniform
from shoal.network.params import NetworkError, NetworkParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

_LOSS_CODE = LOSS_CODE

__all__ = ["Network", "NetworkState", "build_network", "link_statistics"]


@dataclass
class NetworkState:
    """Everything the network remembers during a run (explicit, owned by the engine loop).

    Arrays over links (E), ring-buffer slots (K), channels (C), senders (N + 1) and
    history samples (H).
    """

    # packets in flight
    pk_send: FloatArray  # (E, K) send time
    pk_arrive: FloatArray  # (E, K) arrival time
    pk_value: FloatArray  # (E, K, C) payload (quantized)
    pk_rate: FloatArray  # (E, K, C) the payload's rate, for extrapolation
    pk_own: FloatArray  # (E, K, C) the receiver's own value at the send time (delay_self)
    pk_live: BoolArray  # (E, K) in flight
    # what each receiver holds
    held_send: FloatArray  # (E,)
    held_value: FloatArray  # (E, C)
    held_rate: FloatArray  # (E, C)
    held_own: FloatArray  # (E, C)
    has: BoolArray  # (E,) something was received
    # schedules and loss chains
    n_packets: IntArray  # (E,) packets sent so far on the link
    bad: BoolArray  # (E,) Gilbert-Elliott state
    next_send: FloatArray  # (N + 1,)
    # continuous-mode history of every sender's value at the step times
    hist: FloatArray  # (H, N + 1, C)
    hist_count: int
    t0: float
    # statistics
    sent: IntArray
    lost: IntArray
    delivered: IntArray
    overflow: IntArray
    latency_sum: FloatArray
    latency_max: FloatArray
    # the age of the data each receiver holds, at every step time after the first (what it uses in that step)
    age_sum: FloatArray
    age_max: FloatArray
    age_count: IntArray


@dataclass(frozen=True)
class Network(LinkTables):
    """A network built for one fleet, graph and step: its link tables (:class:`~shoal.models.link_tables.LinkTables`,
    arrays over the links ``E``, and buffer sizes), the parameters they came from, the numbers per message and the step.

    Build it with :func:`build_network`.
    """

    params: NetworkParams
    n_channels: int
    dt: float

    @property
    def n_links(self) -> int:
        """Number of directed links E (graph edges plus leader links)."""
        return int(self.receiver.shape[0])

    # ------------------------------------------------------------------ run
    def start(self, t0: float, values: FloatArray, rates: FloatArray, positions: FloatArray) -> NetworkState:
        """The state at ``t0``: every receiver holds its senders' first message, and they send it.

        Parameters
        ----------
        t0
            Initial time (s).
        values, rates
            Every sender's message and its rate, (N + 1, C); row N is the leader.
        positions
            Every sender's position, (N + 1, 2) horizontal (x, y), or (N + 1, 3) with the depth z
            of 6-DOF vehicles: the ranges (propagation delay, range-dependent loss, cutoff,
            proximity) are then the 3-D distances.
        """
        E, K, C, N1 = self.n_links, self.capacity, self.n_channels, self.n_agents + 1
        shape = (E, K)
        st = NetworkState(
            pk_send=np.full(shape, -np.inf),
            pk_arrive=np.full(shape, np.inf),
            pk_value=np.zeros((E, K, C)),
            pk_rate=np.zeros((E, K, C)),
            pk_own=np.zeros((E, K, C)),
            pk_live=np.zeros(shape, dtype=bool),
            held_send=np.full(E, t0),
            held_value=self._quantize(values[self.sender]),
            held_rate=np.array(rates[self.sender], dtype=float),
            held_own=np.array(values[self.receiver], dtype=float),
            has=np.ones(E, dtype=bool),
            n_packets=np.zeros(E, dtype=np.int64),
            bad=np.zeros(E, dtype=bool),
            next_send=self._first_send(t0),
            hist=np.zeros((self.history, N1, C)),
            hist_count=0,
            t0=float(t0),
            sent=np.zeros(E, dtype=np.int64),
            lost=np.zeros(E, dtype=np.int64),
            delivered=np.zeros(E, dtype=np.int64),
            overflow=np.zeros(E, dtype=np.int64),
            latency_sum=np.zeros(E),
            latency_max=np.zeros(E),
            age_sum=np.zeros(E),
            age_max=np.zeros(E),
            age_count=np.zeros(E, dtype=np.int64),
        )
        self._record(st, values)
        if not self.params.is_continuous:
            self._send(st, t0, values, rates, positions)
        return st

    def commit(self, st: NetworkState, t: float, values: FloatArray, rates: FloatArray, positions: FloatArray) -> None:
        """End of a step at time ``t``: take in what has arrived, then send what is scheduled."""
        self._record(st, values)
        if self.params.is_continuous:
            return
        arrived = st.pk_live & link.is_due(st.pk_arrive, t)
        if np.any(arrived):
            self._take_in(st, arrived)
        age = t - st.held_send  # the age of what each receiver holds at this step time
        st.age_sum += np.where(st.has, age, 0.0)
        st.age_max = np.where(st.has & (age > st.age_max), age, st.age_max)
        st.age_count += st.has
        self._send(st, t, values, rates, positions)

    def received(
        self, st: NetworkState, tau: float, values: FloatArray, positions: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """What each receiver holds at time ``tau`` (nothing is changed).

        Parameters
        ----------
        st
            The network state after the last :meth:`commit`.
        tau
            The stage time (s), at or after the last step time.
        values
            Every sender's current message (N + 1, C): used for links without delay.
        positions
            Current positions (N + 1, 2) horizontal, or (N + 1, 3) with the depth (3-D ranges).

        Returns
        -------
        sent, own, weight
            Per link: the sender's value as received (E, C); the receiver's own value to
            compare it with (E, C; its current value unless ``delay_self``); the weight
            the link carries now (E,), zero where nothing usable is held.
        """
        if self.params.is_continuous:
            return self._received_continuous(st, tau, values, positions)
        return self._received_packets(st, tau, values, positions)

    def held(self, st: NetworkState) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray, NDArray[np.bool_]]:
        """What every receiver holds now, per link, as copies: ``(sender, receiver, value (E, C), sent_at (E,), has
        (E,))`` (the last message received, quantized as the link quantizes it, not moved on by a hold; when it was sent;
        whether anything was received); the leader is sender ``N``.  What a learning agent observes
        (:func:`shoal.sim.received`)."""
        return (np.asarray(self.sender, dtype=np.int64), np.asarray(self.receiver, dtype=np.int64),
                np.array(st.held_value, dtype=float), np.array(st.held_send, dtype=float),
                np.array(st.has, dtype=bool))  # fmt: skip

    def disagreement(self, sent: FloatArray, own: FloatArray, weight: FloatArray) -> FloatArray:
        """``e_i = sum_l w_l (own_l - sent_l)`` over the links received by agent i, (N, C).

        With every link instant this is :meth:`shoal.graphs.graph.CommGraph.disagreement`
        up to the order of the additions.  Each receiver's terms are added in link order,
        from zero, as the compiled kernel adds them (:func:`numpy.bincount` per channel: no
        (N, E) matrix).
        """
        terms = weight[:, None] * (own - sent)
        out = np.empty((self.n_agents, terms.shape[1]))
        for c in range(terms.shape[1]):
            out[:, c] = np.bincount(self.receiver, weights=terms[:, c], minlength=self.n_agents)
        return out

    def weights_at(self, tau: float, positions: FloatArray) -> FloatArray:
        """The graph's link weights in force at ``tau`` (schedule of graphs, proximity), (E,)."""
        w = self.weights[link.schedule_entry(self.t_starts, self.t_starts.size, tau)]
        if math.isfinite(self.params.proximity_range):
            w = link.weight_in_range(w, self.is_agent_link, self._distance(positions), self.params.proximity_range, math.inf)
        return w

    # ------------------------------------------------------------------ internals
    def _distance(self, positions: FloatArray) -> FloatArray:
        """Sender-receiver distance per link: horizontal for (x, y) positions, 3-D for (x, y, z)."""
        s, r = positions[self.sender], positions[self.receiver]
        if positions.shape[1] >= 3:  # 6-DOF vehicles: the depth difference counts too
            return link.distance_3d(s[:, 0], s[:, 1], s[:, 2], r[:, 0], r[:, 1], r[:, 2])
        return link.distance(s[:, 0], s[:, 1], r[:, 0], r[:, 1])

    def _quantize(self, v: FloatArray) -> FloatArray:
        return self._quantize_rows(v, np.arange(self.n_links))

    def _first_send(self, t0: float) -> FloatArray:
        return first_send(t0, self.slot_of, self.params.tdma_slot)

    def _interval(self) -> float:
        return send_interval(self.slot_of, self.params.tdma_slot, self.params.broadcast_period)

    def _record(self, st: NetworkState, values: FloatArray) -> None:
        st.hist[st.hist_count % self.history] = values
        st.hist_count += 1

    def _history_at(self, st: NetworkState, t_d: FloatArray, rows: IntArray, now: FloatArray, tau: float) -> FloatArray:
        """Senders' (``rows``) values at the past times ``t_d`` (E,), interpolated in the step history.

        :func:`shoal.models.link.history_stencil`: cubic Lagrange through four consecutive
        samples around ``t_d`` (linear with fewer, at the very start); before ``t0`` the
        history is the initial value; between the last step and ``tau`` the value moves
        linearly towards the current one ``now``.
        """
        H = self.history
        k, a = link.history_span(st.hist_count, H)
        t_last = st.t0 + k * self.dt
        p, fp, lo_f, x = link.history_stencil(t_d, st.t0, self.dt, k, a)
        lo = lo_f.astype(np.int64)
        if k - a + 1 >= 4:
            w = link.cubic_weights(x[:, None])
            y = [st.hist[(lo + q) % H if q else np.maximum(lo, 0) % H, rows] for q in range(4)]
            out = link.cubic_value(w[0], w[1], w[2], w[3], y[0], y[1], y[2], y[3])
        else:
            y0 = st.hist[np.maximum(lo, 0) % H, rows]
            y1 = st.hist[np.maximum(np.minimum(lo + 1, k), 0) % H, rows]
            out = link.blend(x[:, None], y0, y1)
        exact = p == fp
        if np.any(exact):
            e = np.flatnonzero(exact)
            out[e] = st.hist[p[e].astype(np.int64) % H, rows[e]]
        ahead = t_d > t_last
        if np.any(ahead):
            e = np.flatnonzero(ahead)
            s = link.ahead_fraction(t_d[e], t_last, tau - t_last)
            out[e] = link.blend(s[:, None], st.hist[k % H, rows[e]], now[e])
        return out

    def _delays(self, positions: FloatArray) -> FloatArray:
        travel = link.travel_time(self._distance(positions), self.sound_speed) if np.any(self.sound_speed > 0) else 0.0
        return link.capped_delay(link.packet_delay(self.delay, self.packet_duration, 0.0, travel), self.params.max_delay)

    def _all_at(self, st: NetworkState, t_d: float, now: FloatArray, tau: float) -> FloatArray:
        """Every sender's value at one past time ``t_d``, (N + 1, C): the uniform-delay fast path.

        The interpolation of :meth:`_history_at`, with the stencil computed once.
        """
        H = self.history
        k, a = link.history_span(st.hist_count, H)
        t_last = st.t0 + k * self.dt
        if t_d > t_last:
            return link.blend(link.ahead_fraction(t_d, t_last, tau - t_last), st.hist[k % H], now)
        p, fp, lo_f, x = link.history_stencil(t_d, st.t0, self.dt, k, a)
        if p == fp:
            return st.hist[int(p) % H].copy()
        lo = int(lo_f)
        if k - a + 1 >= 4:
            w = link.cubic_weights(x)
            y = st.hist
            return link.cubic_value(w[0], w[1], w[2], w[3], y[max(lo, 0) % H], y[(lo + 1) % H], y[(lo + 2) % H], y[(lo + 3) % H])
        return link.blend(x, st.hist[max(lo, 0) % H], st.hist[max(min(lo + 1, k), 0) % H])

    def _received_continuous(
        self, st: NetworkState, tau: float, values: FloatArray, positions: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        sent = values[self.sender]
        own = values[self.receiver]
        if self.fixed_delays is not None:
            for d, idx in self.fixed_delays:
                past = self._all_at(st, tau - d, values, tau)
                sent[idx] = past[self.sender[idx]]
                if self.params.delay_self:
                    own[idx] = past[self.receiver[idx]]
        else:
            dl = self._delays(positions)
            delayed = dl > 0
            if np.any(delayed):
                idx = np.flatnonzero(delayed)
                t_d = tau - dl[idx]
                sent[idx] = self._history_at(st, t_d, self.sender[idx], values[self.sender[idx]], tau)
                if self.params.delay_self:
                    own[idx] = self._history_at(st, t_d, self.receiver[idx], values[self.receiver[idx]], tau)
        w = self.weights_at(tau, positions)
        if self.has_range_cutoff:
            w = link.weight_in_range(w, 0.0, self._distance(positions), math.inf, self.range)
        return sent, own, w

    def _received_packets(
        self, st: NetworkState, tau: float, values: FloatArray, positions: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        cand = st.pk_live & link.is_due(st.pk_arrive, tau) & (st.pk_send > st.held_send[:, None])
        send = st.held_send.copy()
        value = st.held_value.copy()
        rate = st.held_rate.copy()
        own_s = st.held_own.copy()
        if np.any(cand):
            masked = np.where(cand, st.pk_send, -np.inf)
            best = np.argmax(masked, axis=1)
            rows = np.flatnonzero(cand.any(axis=1))
            b = best[rows]
            send[rows] = st.pk_send[rows, b]
            value[rows] = st.pk_value[rows, b]
            rate[rows] = st.pk_rate[rows, b]
            own_s[rows] = st.pk_own[rows, b]
        age = tau - send
        value = link.held_value(value, rate, age[:, None], float(self.params.hold == "extrapolate"))
        own = own_s if self.params.delay_self else np.array(values[self.receiver], dtype=float)
        usable = st.has & link.is_fresh(age, self.params.stale_after)
        w = self.weights_at(tau, positions)
        return value, own, np.where(usable, w, 0.0)

    def _take_in(self, st: NetworkState, arrived: BoolArray) -> None:
        newer = arrived & (st.pk_send > st.held_send[:, None])
        rows = np.flatnonzero(newer.any(axis=1))
        if rows.size:
            masked = np.where(newer[rows], st.pk_send[rows], -np.inf)
            b = np.argmax(masked, axis=1)
            st.held_send[rows] = st.pk_send[rows, b]
            st.held_value[rows] = st.pk_value[rows, b]
            st.held_rate[rows] = st.pk_rate[rows, b]
            st.held_own[rows] = st.pk_own[rows, b]
            st.has[rows] = True
        lat = np.where(arrived, st.pk_arrive - st.pk_send, 0.0)
        st.delivered += arrived.sum(axis=1)
        st.latency_sum += lat.sum(axis=1)
        st.latency_max = np.maximum(st.latency_max, lat.max(axis=1))
        st.pk_live &= ~arrived

    def _firing(self, st: NetworkState, t: float) -> BoolArray:
        p = self.params
        if p.tdma_slot == 0 and p.broadcast_period == 0:
            return np.ones(self.n_agents + 1, dtype=bool)
        fire = link.is_due(st.next_send, t)
        interval = self._interval()
        for s in np.flatnonzero(fire):
            st.next_send[s] = link.next_send(float(st.next_send[s]), t, interval)
        return fire

    def _send(self, st: NetworkState, t: float, values: FloatArray, rates: FloatArray, positions: FloatArray) -> None:
        fire = self._firing(st, t)
        links = np.flatnonzero(fire[self.sender])
        if links.size == 0:
            return
        k = st.n_packets[links]
        key = self.key[links]
        seed = self.params.seed
        dist = self._distance(positions)[links]
        jit = self.jitter[links]
        jitter = jit * uniform(seed, STREAM_JITTER, key, k) if np.any(jit > 0) else 0.0
        delay = link.packet_delay(
            self.delay[links], self.packet_duration[links], jitter, link.travel_time(dist, self.sound_speed[links])
        )
        u = uniform(seed, STREAM_LOSS, key, k)
        model = self.loss_model[links]
        p_loss = self.loss[links].copy()
        ge = model == LOSS_GILBERT_ELLIOTT
        if np.any(ge):
            g = links[ge]
            v = uniform(seed, STREAM_BURST, key[ge], k[ge])
            now_bad = link.gilbert_elliott_bad(st.bad[g], v, self.p_gb[g], self.p_bg[g])
            st.bad[g] = now_bad
            p_loss[ge] = now_bad
        rng = model == LOSS_RANGE
        if np.any(rng):
            p_loss[rng] = link.range_loss(p_loss[rng], dist[rng], self.range_reliable[links][rng], self.range[links][rng])
        lost = link.is_lost(u, p_loss, dist, self.range[links])
        too_late = delay > self.params.max_delay
        st.sent[links] += 1
        st.lost[links] += lost | too_late
        st.n_packets[links] += 1
        ok = ~(lost | too_late)
        if not np.any(ok):
            return
        L = links[ok]
        slot = (k[ok] % self.capacity).astype(np.int64)
        st.overflow[L] += st.pk_live[L, slot]
        st.pk_send[L, slot] = t
        st.pk_arrive[L, slot] = t + delay[ok]
        st.pk_value[L, slot] = self._quantize_rows(values[self.sender[L]], L)
        st.pk_rate[L, slot] = rates[self.sender[L]]
        st.pk_own[L, slot] = values[self.receiver[L]]
        st.pk_live[L, slot] = True

    def _quantize_rows(self, v: FloatArray, links: IntArray) -> FloatArray:
        out = np.array(v, dtype=float)
        step = self.q_step[links]
        q = step > 0
        if np.any(q):
            out[q] = link.quantize(out[q], step[q][:, None], self.q_span[links][q][:, None])
        return out


def build_network(
    params: NetworkParams,
    graph: CommGraph | tuple[FloatArray, FloatArray],
    dt: float,
    n_channels: int,
    *,
    max_distance: float = math.inf,
) -> Network:
    """Resolve a :class:`NetworkParams` for a graph into link tables and buffer sizes.

    Parameters
    ----------
    params
        The network (validated here against the graph's agent count).
    graph
        The scenario's communication graph, or ``(adjacency, pinning)`` arrays (for
        leaderless consensus, which a :class:`CommGraph` does not allow); its edges and
        pinned agents are the links.  With a schedule of graphs, the links are the union
        over the schedule.
    dt
        The integration step (s): the history's spacing and the send grid.
    n_channels
        Numbers per message.
    max_distance
        An upper bound of any sender-receiver distance (m), to size buffers when the
        delay depends on range; by default the links' ``range`` or ``max_delay`` bound it.

    Raises
    ------
    NetworkError
        For any parameter out of range (the message names the ``[network]`` key).
    """
    adjacency: FloatArray | Csr
    if isinstance(graph, CommGraph):  # its CSR arrays: no (N, N) matrix, whatever the fleet size
        adjacency, pinning, n = graph.csr_arrays, graph.pinning, graph.n_agents
    else:
        adjacency, pinning = (np.asarray(a, dtype=float) for a in graph)
        n = int(adjacency.shape[0])
    params.validate(n)
    if not (math.isfinite(dt) and dt > 0):
        raise NetworkError(f"network: the integration step must be > 0, got {dt!r}")
    tables = link_tables(params.kernel_record().values, adjacency, pinning, dt, max_distance)
    fields = {f.name: getattr(tables, f.name) for f in dataclasses.fields(tables)}
    return Network(params=params, n_channels=n_channels, dt=float(dt), **fields)
