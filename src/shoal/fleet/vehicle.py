"""One vehicle's process: its controller, its plant (in simulation) and its messages.

Run as ``python -m shoal.fleet.vehicle SPEC AGENT [--resume]`` (the launcher does it).
``AGENT`` is 1-based.  The run key is read from ``fleet.key`` beside SPEC
(:mod:`shoal.fleet.auth`).  With ``--resume`` the process restarts from its last
checkpoint (else its last published state, the last whole record of its log) and waits
until the clock readmits it.  A spec with ``resume_from = K`` (a whole-fleet resume)
starts every vehicle from its checkpoint of step K.

After every step the process writes a checkpoint of its part of the run (its state, its
view of its neighbours, its network block's and actuator's state, the links it dropped):
:class:`shoal.fleet.spec.CheckpointWriter`, the last two steps kept.  After its last step it
waits for the clock's stop tick before it leaves, so the clock never sees it go before it
reported (the cause of a spurious ``vehicle_lost`` at the last step).

Exit status: 0 done, 1 no clock (at start-up or gone mid-run), 5
(:data:`~shoal.fleet.spec.EXIT_BEHIND`) behind the clock with ``late = "stop"``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from shoal.fleet.agent import AgentStepper
from shoal.fleet.auth import read_key_file
from shoal.fleet.peer import Peer
from shoal.fleet.schema import Kind, Message, encode
from shoal.fleet.spec import (
    EXIT_BEHIND,
    CheckpointWriter,
    FleetSpec,
    append_record,
    read_checkpoints,
    read_records,
    read_spec,
    vehicle_record_size,
)

LOG = logging.getLogger("shoal.fleet")


class LinkStats:
    """Per-sender counts of the messages received, their transport latency and their age when consumed (wall clock, s).

    ``transport``: arrival minus send time (the middleware and the receiver's wake-up);
    ``age``: consumption minus send time (how old the value was when the control law used it:
    in lockstep it includes the wait for the slowest process).
    """

    def __init__(self) -> None:
        self.transport: dict[int, list[float]] = defaultdict(list)
        self.age: dict[int, list[float]] = defaultdict(list)
        self.steps: dict[int, set[int]] = defaultdict(set)
        self.lost: set[int] = set()

    def add(self, sender: int, msg: Message, arrived: float, consumed: float) -> None:
        """Count one message."""
        if msg.step not in self.steps[sender] or msg.stage:
            self.transport[sender].append(arrived - msg.send_time)
            self.age[sender].append(consumed - msg.send_time)
        self.steps[sender].add(msg.step)

    def rows(self, receiver: int) -> list[str]:
        """CSV rows: receiver, sender, messages, steps_missing, loss, transport and age percentiles (ms)."""
        out = []
        for s in sorted(self.transport):
            steps = self.steps[s]
            expected = max(steps) - min(steps) + 1 if steps else 0
            missing = expected - len(steps)
            loss = missing / expected if expected else 0.0
            cols = [str(receiver), str(s), str(len(self.transport[s])), str(missing), f"{loss:.6g}"]
            for series in (self.transport[s], self.age[s]):
                lat = np.asarray(series) * 1e3
                q = [*np.percentile(lat, [50, 90, 99]), lat.max()] if lat.size else [np.nan] * 4
                cols.extend(f"{v:.4g}" for v in q)
            out.append(",".join(cols))
        return out


class Lag:
    """Real time: how far behind the clock the vehicle runs (a tick's wait for it: consumption minus send time)."""

    def __init__(self) -> None:
        self.lags: list[float] = []
        self.skipped = 0
        self.warned = False

    def row(self, me: int) -> str:
        """CSV row: process, ticks, skipped, lag p50 / p99 / max (s)."""
        a = np.asarray(self.lags)
        q = [*np.percentile(a, [50, 99]), a.max()] if a.size else [np.nan] * 3
        return ",".join([str(me), str(a.size), str(self.skipped), *(f"{v:.4g}" for v in q)])


def _connect(spec: FleetSpec, me: int, resume: bool) -> list[str]:
    i = me - 1
    related = set(spec.neighbours[i]) | set(spec.out_neighbours(i))
    others = sorted(j + 1 for j in related if resume or j + 1 < me)
    return [spec.endpoint(0), *(spec.endpoint(p) for p in others)]


def _start_state(spec: FleetSpec, st: AgentStepper, log_dir: Path, me: int, resume: bool, stats: LinkStats) -> int:
    """Load the state the process starts from (a checkpoint, else the last record); the last step done (-1: none)."""
    if not resume and not spec.resume_from:
        return -1
    cks = read_checkpoints(log_dir, me)
    step = spec.resume_from if not resume else max(cks, default=-1)
    if step in cks:
        _restore(st, stats, cks[step])
        return step - 1
    if not resume:
        raise RuntimeError(f"vehicle {me}: no checkpoint of step {step} to resume from")
    recs = read_records(log_dir / f"agent_{me}.bin", vehicle_record_size(st.n_x))
    if not recs.shape[0]:
        return -1
    st.set_own(recs[-1, 2 + st.n_x + 15 : 2 + 2 * st.n_x + 15].copy())
    return int(recs[-1, 0])


def _restore(st: AgentStepper, stats: LinkStats, ck: dict[str, Any]) -> None:
    """Put agent me's part of the run back as a checkpoint holds it (:func:`_checkpoint`)."""
    st.restore(ck)
    stats.lost = set(ck["lost"])


def _checkpoint(st: AgentStepper, stats: LinkStats) -> dict[str, Any]:
    """Agent me's part of the run at a step boundary: what a resumed process needs to go on to the bit."""
    return {**st.snapshot(), "lost": sorted(stats.lost)}


def run_vehicle(spec_path: Path, me: int, resume: bool) -> int:
    """The process's main loop; returns the exit status."""
    spec = read_spec(spec_path)
    log_dir = spec_path.parent
    key = read_key_file(log_dir)
    i = me - 1
    st = AgentStepper(spec.problem, spec.integrator, i)
    nb = list(spec.neighbours[i])
    stats = LinkStats()
    last_step = _start_state(spec, st, log_dir, me, resume, stats)
    peer = Peer(spec.fleet_id, me, [spec.endpoint(me)], _connect(spec, me, resume), auth_key=key)
    events = open(log_dir / f"events_{me}.csv", "a", encoding="utf-8")
    log = open(log_dir / f"agent_{me}.bin", "ab")
    ckpt = CheckpointWriter(log_dir, me)
    lag = Lag()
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
        loop = _Loop(spec, st, peer, me, nb, log, events, stats, lag, ckpt)
        return loop.run(st.own, last_step)
    finally:
        (log_dir / f"links_{me}.csv").write_text("\n".join(stats.rows(me)) + "\n", encoding="utf-8")
        (log_dir / f"rejected_{me}.csv").write_text("".join(r + "\n" for r in peer.session.rejection_rows()),
                                                    encoding="utf-8")  # fmt: skip
        if spec.mode == "realtime":
            (log_dir / f"lag_{me}.csv").write_text(lag.row(me) + "\n", encoding="utf-8")
        log.close()
        ckpt.close()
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
        if ticked and ready:
            return True
        time.sleep(0.05)
    return False


def _next_tick(peer: Peer, after: int, timeout: float, skip_lag: float | None = None) -> tuple[Message | None, int]:
    """The next clock tick after step ``after`` and how many it skipped; None: no clock.

    ``skip_lag``: when the next tick waited longer than that (s), take the newest one instead.
    """
    deadline = time.monotonic() + timeout
    with peer.mail.cond:
        while True:
            ticks = {s[2]: m for s, (m, _) in peer.mail.messages.items() if s[0] == 0 and s[1] == "clock" and s[2] > after}
            if ticks:
                k = min(ticks)
                if skip_lag is not None and time.time() - ticks[k].send_time > skip_lag:
                    k = max(ticks)
                for s in [s for s in peer.mail.messages if s[0] == 0 and s[1] == "clock" and s[2] <= k]:
                    del peer.mail.messages[s]
                return ticks[k], len([q for q in ticks if q < k])
            left = deadline - time.monotonic()
            if left <= 0 or not peer.mail.alive[0]:
                return None, 0
            peer.mail.cond.wait(min(left, 0.5))


class _Loop:
    """The vehicle's steps, one clock tick at a time."""

    def __init__(self, spec: FleetSpec, st: AgentStepper, peer: Peer, me: int, nb: list[int], log: object,
                 events: object, stats: LinkStats, lag: Lag, ckpt: CheckpointWriter) -> None:  # fmt: skip
        self.spec, self.st, self.peer, self.me, self.nb = spec, st, peer, me, nb
        self.log, self.events, self.stats, self.lag, self.ckpt = log, events, stats, lag, ckpt
        self.lockstep = spec.mode == "lockstep"

    def _event(self, what: str, k: int, peer: object = "") -> None:
        self.events.write(f"{time.time():.6f},{self.me},{what},{k},{peer}\n")  # type: ignore[attr-defined]
        self.events.flush()  # type: ignore[attr-defined]

    def run(self, X: np.ndarray, last: int) -> int:
        """Step from state ``X`` after step ``last`` until the clock stops; the exit status."""
        spec = self.spec
        tick_wait = spec.start_timeout + (0.0 if self.lockstep else 10.0 * spec.integrator.dt / spec.real_time_factor)
        after, finished = last, False
        skip = not self.lockstep and spec.late == "skip"
        while True:
            # skip (real time): never the first step, so every vehicle has a record from the start
            tick, skipped = _next_tick(self.peer, after, tick_wait, spec.max_lag if skip and after > last else None)
            if tick is None:
                return 0 if finished else 1  # the clock went: after the last step that is the end
            after = tick.step
            v = tick.values
            final = int(v[0])
            if final == 2 or finished:
                return 0  # stop (or anything after the last step)
            alive = v[1 : 1 + spec.n_agents] != 0.0
            if not alive[self.me - 1]:
                continue  # not readmitted yet
            if not self.lockstep and self._behind(tick, skipped):
                return EXIT_BEHIND
            Xn, diverged = self._step(tick, X, alive, bool(final))
            if final or diverged:
                finished = True  # wait for the clock's stop tick: leaving now could look like a lost vehicle
                continue
            X = Xn  # its checkpoint was written by _step, right after the record

    def _behind(self, tick: Message, skipped: int) -> bool:
        """Record how late the vehicle takes this tick; True when it must stop (``late = "stop"``)."""
        lag = max(0.0, time.time() - tick.send_time)
        self.lag.lags.append(lag)
        self.lag.skipped += skipped
        if lag <= self.spec.max_lag:
            return False
        if not self.lag.warned:
            self.lag.warned = True
            self._event("behind_clock", tick.step, f"{lag:.3f}")
            LOG.warning("vehicle %d runs %.2f s behind the clock at step %d (max lag %g s, late = %s)", self.me, lag,
                        tick.step, self.spec.max_lag, self.spec.late)  # fmt: skip
        return self.spec.late == "stop"

    def _step(self, tick: Message, X: np.ndarray, alive: np.ndarray, final: bool) -> tuple[np.ndarray, bool]:
        """One step (every stage's exchange) from ``X``; the new state and whether it left the bound."""
        spec, st, peer, me, nb = self.spec, self.st, self.peer, self.me, self.nb
        n, s, nx = spec.n_agents, st.n_stages, st.n_x
        fl = peer.session.fleet
        wait = spec.link_timeout if self.lockstep else 0.0
        v = tick.values
        P, V, A = (v[1 + n + 3 * s * q : 1 + n + 3 * s * (q + 1)].reshape(s, 3) for q in range(3))
        k = tick.step
        K: list[np.ndarray] = []
        live = [j + 1 for j in nb if alive[j]]
        heard = 0
        rec = None
        sync = None if not self.lockstep else 0
        for stage in range(s if not final else 1):
            xs = st.stage_state(X, K, stage) if stage else X
            st.view[me - 1] = xs
            if self.lockstep or stage == 0:
                peer.publish("state", encode(Kind.STATE, fl, me, k, float(st.times[k]), xs, stage=stage, send_time=time.time()))
            got = _receive(peer, st, live, "state", k, stage if sync is not None else None, wait, self.stats)
            heard = len(got)
            _track_lost(peer, st, nb, alive, got, self.lockstep, self.stats, self.events, me, k, spec.on_lost == "drop")
            if spec.hops == 2:
                relay = st.view[nb].reshape(-1) if nb else np.zeros(0)
                if self.lockstep or stage == 0:
                    peer.publish("relay", encode(Kind.RELAY, fl, me, k, float(st.times[k]), relay, stage=stage,
                                                 send_time=time.time()))  # fmt: skip
                _receive(peer, st, live, "relay", k, stage if sync is not None else None, wait, None, me, spec)
            if stage == 0:
                rec = st.record(k, P[0], V[0], A[0])
                st.event(k, P[0], V[0], A[0])
            if final:
                break
            K.append(st.derivative(k, stage, P[stage], V[stage], A[stage]))
        assert rec is not None
        Xn = st.combine(X, K) if not final else np.full(nx, np.nan)
        diverged = (not final) and not bool(np.all(np.abs(Xn) < spec.divergence_threshold))
        row = np.concatenate([[k, st.times[k]], X, rec.tau, rec.tau_applied, rec.z1d, rec.z1d_dot, rec.u, Xn, [heard]])
        append_record(self.log, row)
        if not (final or diverged):
            # the checkpoint right after the record, before the "done" message goes out: a process killed between
            # the two (a restart then resumes from the step before the record's) has microseconds to fall in, not
            # the time a publish takes
            st.view[me - 1] = Xn
            self.ckpt.write(k + 1, _checkpoint(st, self.stats))
        done = np.concatenate([[float(diverged)], np.nan_to_num(Xn, nan=0.0, posinf=0.0, neginf=0.0)])
        peer.publish("done", encode(Kind.DONE, fl, me, k, float(st.times[k]), done, send_time=time.time()))
        return Xn, diverged


def _receive(peer: Peer, st: AgentStepper, live: list[int], topic: str, k: int, stage: int | None, wait: float,
             stats: LinkStats | None, me: int = 0, spec: FleetSpec | None = None) -> dict[int, Message]:  # fmt: skip
    """Fill the view from the neighbours' messages of (k, stage) (lockstep) or their latest (real time); what came."""
    if stage is not None:
        stamped = peer.mail.take_stamped(live, topic, k, stage, wait)
        got = {j: m for j, (m, _) in stamped.items()}
        arrived = {j: a for j, (_, a) in stamped.items()}
    else:
        with peer.mail.cond:
            items = {j: peer.mail.latest[(j, topic)] for j in live if (j, topic) in peer.mail.latest}
            for slot in [q for q in peer.mail.messages if q[1] == topic]:
                del peer.mail.messages[slot]
        got = {j: m for j, (m, _) in items.items()}
        arrived = {j: a for j, (_, a) in items.items()}
    consumed = time.time()
    for j, msg in got.items():
        if topic == "state":
            st.view[j - 1] = msg.values
            if stats is not None:
                stats.add(j, msg, arrived[j], consumed)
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
