"""One vehicle's process: its controller, its plant (in simulation) and its messages.

Run as ``python -m shoal.fleet.vehicle SPEC AGENT [--resume]`` (the launcher does it).
``AGENT`` is 1-based.  With ``--resume`` the process restarts from its last published
state (the last whole record of its log) and waits until the clock readmits it.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from shoal.fleet.agent import AgentStepper
from shoal.fleet.peer import Peer
from shoal.fleet.schema import Kind, Message, encode
from shoal.fleet.spec import FleetSpec, append_record, read_records, read_spec, vehicle_record_size

LOG = logging.getLogger("shoal.fleet")


class LinkStats:
    """Per-sender counts of the messages received and their latencies (wall clock, s)."""

    def __init__(self) -> None:
        self.latency: dict[int, list[float]] = defaultdict(list)
        self.steps: dict[int, set[int]] = defaultdict(set)
        self.lost: set[int] = set()

    def add(self, sender: int, msg: Message, arrived: float) -> None:
        """Count one message."""
        if msg.step not in self.steps[sender] or msg.stage:
            self.latency[sender].append(arrived - msg.send_time)
        self.steps[sender].add(msg.step)

    def rows(self, receiver: int) -> list[str]:
        """CSV rows: receiver, sender, messages, steps_missing, loss, latency percentiles (ms)."""
        out = []
        for s in sorted(self.latency):
            lat = np.asarray(self.latency[s]) * 1e3
            steps = self.steps[s]
            expected = max(steps) - min(steps) + 1 if steps else 0
            missing = expected - len(steps)
            p50, p90, p99 = np.percentile(lat, [50, 90, 99]) if lat.size else (np.nan,) * 3
            loss = missing / expected if expected else 0.0
            out.append(f"{receiver},{s},{lat.size},{missing},{loss:.6g},{p50:.4g},{p90:.4g},{p99:.4g},{lat.max():.4g}")
        return out


def _connect(spec: FleetSpec, me: int, resume: bool) -> list[str]:
    i = me - 1
    related = set(spec.neighbours[i]) | set(spec.out_neighbours(i))
    others = sorted(j + 1 for j in related if resume or j + 1 < me)
    return [spec.endpoint(0), *(spec.endpoint(p) for p in others)]


def run_vehicle(spec_path: Path, me: int, resume: bool) -> int:
    """The process's main loop; returns the exit status."""
    spec = read_spec(spec_path)
    log_dir = spec_path.parent
    i = me - 1
    st = AgentStepper(spec.problem, spec.integrator, i)
    nb = list(spec.neighbours[i])
    size = vehicle_record_size(st.n_x)
    X = st.own
    last_step = -1
    if resume:
        recs = read_records(log_dir / f"agent_{me}.bin", size)
        if recs.shape[0]:
            last_step = int(recs[-1, 0])
            X = recs[-1, 2 + st.n_x + 15 : 2 + 2 * st.n_x + 15].copy()
            st.set_own(X)
    peer = Peer(spec.fleet_id, me, [spec.endpoint(me)], _connect(spec, me, resume))
    events = open(log_dir / f"events_{me}.csv", "a", encoding="utf-8")
    log = open(log_dir / f"agent_{me}.bin", "ab")
    stats = LinkStats()
    try:
        n_clock = 1 + spec.n_agents + 9 * st.n_stages
        peer.hear([0], {"clock": (Kind.CLOCK, n_clock)})
        hood = [j + 1 for j in nb]
        relay = {j + 1: len(spec.neighbours[j]) * st.n_x for j in nb}
        peer.hear(hood, {"state": (Kind.STATE, st.n_x), "relay": (Kind.RELAY, relay), "hello": (Kind.HELLO, 1)})
        if not _handshake(peer, hood, spec, resume):
            LOG.error("vehicle %d: no clock within %g s", me, spec.start_timeout)
            return 1
        if resume:
            events.write(f"{time.time():.6f},{me},restarted,{last_step + 1},\n")
            events.flush()
        return _loop(spec, st, peer, me, nb, X, last_step, log, events, stats)
    finally:
        (log_dir / f"links_{me}.csv").write_text("\n".join(stats.rows(me)) + "\n", encoding="utf-8")
        log.close()
        events.close()
        peer.close()


def _handshake(peer: Peer, hood: list[int], spec: FleetSpec, resume: bool) -> bool:
    """Say hello until the clock ticks; ready once every neighbour was heard (or, resuming, after a while)."""
    start = time.monotonic()
    while time.monotonic() - start < spec.start_timeout:
        with peer.mail.cond:
            heard = all(any((s, t) in peer.mail.latest for t in ("hello", "state")) for s in hood)
            ticked = any(s == (0, "clock") for s in peer.mail.latest)
        ready = heard or (resume and time.monotonic() - start > 2.0)
        peer.publish("hello", encode(Kind.HELLO, peer.session.fleet, peer.me, 0, 0.0, np.array([float(ready)]),
                                     send_time=time.time()))  # fmt: skip
        if ticked and ready and not resume:
            return True
        if resume and ready and ticked:
            return True
        time.sleep(0.05)
    return False


def _next_tick(peer: Peer, after: int, timeout: float) -> Message | None:
    deadline = time.monotonic() + timeout
    with peer.mail.cond:
        while True:
            steps = [s[2] for s in peer.mail.messages if s[0] == 0 and s[1] == "clock" and s[2] > after]
            if steps:
                k = min(steps)
                for s in [s for s in peer.mail.messages if s[0] == 0 and s[1] == "clock" and s[2] <= k]:
                    msg = peer.mail.messages.pop(s)[0]
                return msg
            left = deadline - time.monotonic()
            if left <= 0 or not peer.mail.alive[0]:
                return None
            peer.mail.cond.wait(min(left, 0.5))


def _loop(spec: FleetSpec, st: AgentStepper, peer: Peer, me: int, nb: list[int], X: np.ndarray, last: int,
          log: object, events: object, stats: LinkStats) -> int:  # fmt: skip
    n, s, nx = spec.n_agents, st.n_stages, st.n_x
    fl = peer.session.fleet
    threshold = spec.divergence_threshold
    lockstep = spec.mode == "lockstep"
    wait = spec.link_timeout if lockstep else 0.0
    tick_wait = spec.start_timeout if lockstep else 10.0 * spec.integrator.dt / spec.real_time_factor + spec.start_timeout
    after = last
    while True:
        tick = _next_tick(peer, after, tick_wait)
        if tick is None:
            return 1
        after = tick.step
        v = tick.values
        final = int(v[0])
        if final == 2:
            return 0
        alive = v[1 : 1 + n] != 0.0
        if not alive[me - 1]:
            continue  # not readmitted yet
        P, V, A = (v[1 + n + 3 * s * q : 1 + n + 3 * s * (q + 1)].reshape(s, 3) for q in range(3))
        k = tick.step
        K: list[np.ndarray] = []
        live = [j + 1 for j in nb if alive[j]]
        heard = 0
        rec = None
        for stage in range(s if not final else 1):
            xs = st.stage_state(X, K, stage) if stage else X
            st.view[me - 1] = xs
            if lockstep or stage == 0:
                peer.publish("state", encode(Kind.STATE, fl, me, k, float(st.times[k]), xs, stage=stage, send_time=time.time()))
            got = _receive(peer, st, live, "state", k, stage if lockstep else None, wait, stats)
            heard = len(got)
            _track_lost(peer, st, nb, alive, got, lockstep, stats, events, me, k, spec.on_lost == "drop")
            if spec.hops == 2:
                relay = st.view[nb].reshape(-1) if nb else np.zeros(0)
                if lockstep or stage == 0:
                    peer.publish("relay", encode(Kind.RELAY, fl, me, k, float(st.times[k]), relay, stage=stage,
                                                 send_time=time.time()))  # fmt: skip
                _receive(peer, st, live, "relay", k, stage if lockstep else None, wait, None, me, spec)
            if stage == 0:
                rec = st.record(k, P[0], V[0], A[0])
                st.event(k, P[0], V[0], A[0])
            if final:
                break
            K.append(st.derivative(k, stage, P[stage], V[stage], A[stage]))
        assert rec is not None
        Xn = st.combine(X, K) if not final else np.full(nx, np.nan)
        diverged = (not final) and not bool(np.all(np.abs(Xn) < threshold))
        row = np.concatenate([[k, st.times[k]], X, rec.tau, rec.tau_applied, rec.z1d, rec.z1d_dot, rec.u, Xn, [heard]])
        append_record(log, row)
        done = np.concatenate([[float(diverged)], np.nan_to_num(Xn, nan=0.0, posinf=0.0, neginf=0.0)])
        peer.publish("done", encode(Kind.DONE, fl, me, k, float(st.times[k]), done, send_time=time.time()))
        if final or diverged:
            return 0
        X = Xn
        st.view[me - 1] = X


def _receive(peer: Peer, st: AgentStepper, live: list[int], topic: str, k: int, stage: int | None, wait: float,
             stats: LinkStats | None, me: int = 0, spec: FleetSpec | None = None) -> dict[int, Message]:  # fmt: skip
    """Fill the view from the neighbours' messages of (k, stage) (lockstep) or their latest (real time); what came."""
    if stage is not None:
        got = peer.mail.take(live, topic, k, stage, wait)
        arrived = {j: time.time() for j in got}
    else:
        with peer.mail.cond:
            items = {j: peer.mail.latest[(j, topic)] for j in live if (j, topic) in peer.mail.latest}
            for slot in [q for q in peer.mail.messages if q[1] == topic]:
                del peer.mail.messages[slot]
        got = {j: m for j, (m, _) in items.items()}
        arrived = {j: a for j, (_, a) in items.items()}
    for j, msg in got.items():
        if topic == "state":
            st.view[j - 1] = msg.values
            if stats is not None:
                stats.add(j, msg, arrived[j])
        elif spec is not None:
            hood = spec.neighbours[j - 1]
            if msg.values.size != len(hood) * st.n_x:
                continue
            vals = msg.values.reshape(len(hood), st.n_x)
            for q, m in enumerate(hood):
                if m != me - 1:
                    st.view[m] = vals[q]
    return got


def _track_lost(peer: Peer, st: AgentStepper, nb: list[int], alive: np.ndarray, got: dict[int, Message],
                lockstep: bool, stats: LinkStats, events: object, me: int, k: int, drop: bool) -> None:  # fmt: skip
    """Record the neighbours lost and restored at this stage; with ``drop``, their links carry weight 0 from now on.

    A neighbour is lost when the clock has it out of the run, or (lockstep) its stage state
    did not come (its token went, or it was silent past the link timeout), or (real time) its
    token went; it is restored when its state comes again.  With ``drop`` every vehicle the
    clock has out of the run is dropped as well: a law that reads its neighbours' consensus
    rates evaluates their rows too, and they drop the vehicles they lost.
    """
    for j in (q + 1 for q in nb):
        if lockstep:
            gone = not alive[j - 1] or j not in got
        else:
            with peer.mail.cond:
                gone = not alive[j - 1] or not peer.mail.alive[j]
        if gone and j not in stats.lost:
            stats.lost.add(j)
            events.write(f"{time.time():.6f},{me},link_lost,{k},{j}\n")  # type: ignore[attr-defined]
            events.flush()  # type: ignore[attr-defined]
        elif not gone and j in stats.lost and j in got:
            stats.lost.discard(j)
            events.write(f"{time.time():.6f},{me},link_restored,{k},{j}\n")  # type: ignore[attr-defined]
            events.flush()  # type: ignore[attr-defined]
    if drop:  # the neighbours it saw go, and every vehicle the clock has out (a neighbour's neighbour: its rates)
        out = {j for j in range(alive.size) if not alive[j] and j != me - 1}
        st.drop_links(out | {j - 1 for j in stats.lost})


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point of the process."""
    ap = argparse.ArgumentParser(prog="python -m shoal.fleet.vehicle")
    ap.add_argument("spec", type=Path)
    ap.add_argument("agent", type=int)
    ap.add_argument("--resume", action="store_true")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run_vehicle(a.spec, a.agent, a.resume)


if __name__ == "__main__":
    sys.exit(main())
