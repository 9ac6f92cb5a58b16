"""Start a fleet run's processes, supervise them, and assemble the run from their logs.

:func:`run_fleet` is to a fleet what :func:`shoal.study.runner.run_built` is to one
process: it takes the same :class:`~shoal.scenarios.build.BuiltRun` and returns the same
:class:`~shoal.io.outcome.RunOutcome` (the same Result, metrics and formation error), so
``shoal fleet`` writes the outputs of ``shoal run`` with the same writers.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shoal.errors import ShoalError
from shoal.fleet.agent import AgentStepper, in_neighbours
from shoal.fleet.spec import FleetSpec, Mode, OnLost, read_records, vehicle_record_size, write_spec
from shoal.fleet.transport import free_ports
from shoal.io.outcome import RunOutcome
from shoal.metrics.definitions import compute_metrics, formation_distance_error
from shoal.sim.integrators import ExplicitRK
from shoal.sim.result import Result, divergence_message

EVENT_COLUMNS = "wall_time,process,event,step,peer"
LINK_COLUMNS = "receiver,sender,messages,steps_missing,loss,latency_p50_ms,latency_p90_ms,latency_p99_ms,latency_max_ms"


class FleetError(ShoalError):
    """A fleet run could not start or finish (the reason says which process and why)."""


@dataclass(frozen=True)
class Failure:
    """A vehicle process killed at simulation time ``kill_at`` and, optionally, restarted at ``restart_at``."""

    agent: int
    kill_at: float
    restart_at: float | None = None


@dataclass
class FleetRun:
    """A finished fleet run: the outcome and what its processes logged."""

    outcome: RunOutcome
    log_dir: Path
    events: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)
    startup_s: float = 0.0
    wall_s: float = 0.0


def _hops(problem: Any) -> int:
    """How far a vehicle must see (1: its neighbours' states; 2: also what they heard).

    The controller declares it (``hops``); a law that does not gets 2, the safe choice.
    """
    return int(getattr(problem.controller, "hops", 2))


def fleet_unsupported_reason(run: Any) -> str | None:
    """Why ``shoal fleet`` cannot run ``run``, or None."""
    integ = run.integrator
    if not isinstance(integ, ExplicitRK) or integ.adaptive or not integ.dt > 0:
        return "a fleet steps a fixed-step explicit Runge-Kutta integrator; use simulation.integrator = 'rk4'"
    return None


def run_fleet(
    run: Any,
    log_dir: Path,
    *,
    mode: Mode = "lockstep",
    real_time_factor: float | None = None,
    failures: Sequence[Failure] = (),
    link_timeout: float = 10.0,
    start_timeout: float = 60.0,
    on_lost: OnLost = "drop",
    timeout: float = 600.0,
    fleet_id: str | None = None,
    progress: Callable[[float], None] | None = None,
    extra_processes: Callable[[FleetSpec], list[subprocess.Popen[bytes]]] | None = None,
) -> FleetRun:
    """Run ``run`` (a :class:`~shoal.scenarios.build.BuiltRun`) as one process per vehicle plus the leader.

    Parameters
    ----------
    run
        The built run.
    log_dir
        Where the processes write their logs (created).
    mode
        ``"lockstep"`` (reproduces ``shoal run``) or ``"realtime"``.
    real_time_factor
        Simulated seconds per wall-clock second (real time: default 1; lockstep: unpaced unless given).
    failures
        Vehicle processes to kill (and restart) during the run.
    link_timeout, start_timeout
        Seconds to wait for a silent live sender, and for the processes to start.
    on_lost
        ``"drop"``: a lost neighbour's links carry weight 0 in its receivers' control laws
        until it is heard again; ``"hold"``: its receivers keep its last state
        (:attr:`~shoal.fleet.spec.FleetSpec.on_lost`).
    timeout
        Wall-clock limit of the whole run; past it every process is killed and FleetError raised.
    fleet_id
        Key namespace (default: a fresh random id).
    progress
        Called with the fraction done.
    extra_processes
        Started beside the fleet once its spec is written (tests: a process that publishes garbage).
    """
    why = fleet_unsupported_reason(run)
    if why is not None:
        raise FleetError(why)
    if on_lost not in ("hold", "drop"):
        raise FleetError(f"on_lost must be 'hold' or 'drop', got {on_lost!r}")
    problem = run.problem
    n = problem.plant.fleet.n_agents
    log_dir.mkdir(parents=True, exist_ok=True)
    for old in log_dir.glob("*"):
        if old.is_file():
            old.unlink()
    spec = FleetSpec(
        problem=problem,
        integrator=run.integrator,
        fleet_id=fleet_id or f"f{uuid.uuid4().hex[:12]}",
        ports=tuple(free_ports(n + 1)),
        neighbours=tuple(tuple(nb) for nb in in_neighbours(problem)),
        hops=_hops(problem),
        divergence_threshold=float(run.divergence_threshold),
        mode=mode,
        real_time_factor=float(real_time_factor or 1.0),
        paced=real_time_factor is not None,
        link_timeout=float(link_timeout),
        start_timeout=float(start_timeout),
        on_lost=on_lost,
    )
    spec_path = log_dir / "spec.pkl"
    write_spec(spec_path, spec)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[2]), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)

    def start(args: list[str], name: str) -> subprocess.Popen[bytes]:
        err = open(log_dir / f"{name}.log", "ab")
        try:
            return subprocess.Popen([sys.executable, "-m", *args], env=env, stdout=err, stderr=err)
        finally:
            err.close()

    t_start = time.perf_counter()
    procs: dict[int, subprocess.Popen[bytes]] = {}
    extra: list[subprocess.Popen[bytes]] = []
    startup = 0.0
    try:
        procs[0] = start(["shoal.fleet.leader", str(spec_path)], "leader")
        for i in range(1, n + 1):
            procs[i] = start(["shoal.fleet.vehicle", str(spec_path), str(i)], f"vehicle_{i}")
        if extra_processes is not None:
            extra = extra_processes(spec)
        pending = sorted(failures, key=lambda f: f.kill_at)
        restarts: list[Failure] = []
        h = run.integrator.dt
        n_steps = round((problem.t_final - problem.t0) / h)
        leader_log = log_dir / "leader.bin"
        deadline = time.monotonic() + timeout
        while procs[0].poll() is None:
            if time.monotonic() > deadline:
                raise FleetError(f"the fleet run did not finish within {timeout:g} s (logs in {log_dir})")
            size = leader_log.stat().st_size if leader_log.is_file() else 0
            k = size // (8 * (5 + n)) - 1
            if k >= 0 and not startup:
                startup = time.perf_counter() - t_start
            t = problem.t0 + max(k, 0) * h
            for f in [f for f in pending if k >= 0 and t >= f.kill_at]:
                procs[f.agent].kill()
                procs[f.agent].wait(10)
                pending.remove(f)
                if f.restart_at is not None:
                    restarts.append(f)
            for f in [f for f in restarts if f.restart_at is not None and t >= f.restart_at]:
                procs[f.agent] = start(["shoal.fleet.vehicle", str(spec_path), str(f.agent), "--resume"], f"vehicle_{f.agent}")
                restarts.remove(f)
            if progress is not None and k >= 0:
                progress(min(1.0, k / max(n_steps, 1)))
            time.sleep(0.01)
        if procs[0].returncode != 0:
            raise FleetError(f"the leader process ended with status {procs[0].returncode} (see {log_dir / 'leader.log'})")
        for p in procs.values():
            try:
                p.wait(max(1.0, start_timeout / 4))
            except subprocess.TimeoutExpired:
                p.kill()
    finally:
        for p in [*procs.values(), *extra]:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    wall = time.perf_counter() - t_start
    outcome = assemble(run, spec, log_dir, wall)
    return FleetRun(outcome, log_dir, _lines(log_dir, "events_*.csv"), _lines(log_dir, "links_*.csv"), startup, wall)


def _lines(log_dir: Path, pattern: str) -> list[str]:
    out: list[str] = []
    for p in sorted(log_dir.glob(pattern)):
        out.extend(line for line in p.read_text(encoding="utf-8").splitlines() if line.strip())
    return out


def assemble(run: Any, spec: FleetSpec, log_dir: Path, wall: float = 0.0) -> RunOutcome:
    """The run's Result (the numpy engine's record layout) and metrics, from the processes' logs.

    A step a vehicle did not log (its process was down) holds its last logged record: what
    its neighbours last saw of it.  The events say when.
    """
    problem = run.problem
    n = spec.n_agents
    st = AgentStepper(problem, spec.integrator, 0)
    nx = st.n_x
    lead = read_records(log_dir / "leader.bin", 5 + n)
    steps_total = st.n_steps
    size = vehicle_record_size(nx)
    recs = [read_records(log_dir / f"agent_{i}.bin", size) for i in range(1, n + 1)]
    if not lead.shape[0]:
        raise FleetError(f"the fleet logged no step (see the process logs in {log_dir})")
    done = int(lead[-1, 0])  # the clock's last tick: a vehicle that died holds its last record to it
    diverged = any(",diverged," in line for line in _lines(log_dir, "events_0.csv"))
    if done < steps_total and not diverged:
        raise FleetError(f"the clock stopped at step {done} of {steps_total} (see {log_dir / 'leader.log'})")
    table = np.full((done + 1, n, size), np.nan)
    for i, r in enumerate(recs):
        r = r[r[:, 0] <= done]
        table[r[:, 0].astype(int), i] = r
    for k in range(1, done + 1):  # a process that was down: hold its last record
        gap = np.isnan(table[k, :, 0])
        table[k, gap] = table[k - 1, gap]
    every = run.record_every
    keep = [k for k in range(done + 1) if k % every == 0]
    T = table[keep]
    X = T[:, :, 2 : 2 + nx]
    o = 2 + nx
    d = 3
    diverged_at = float(st.times[done + 1]) if diverged else None  # step ``done`` left the bound (not recorded)
    status = "ok" if diverged_at is None else "diverged"
    message = "" if diverged_at is None else divergence_message(spec.divergence_threshold, diverged_at)
    lp = lead[: done + 1, 2:5][keep]
    meta: dict[str, object] = {**problem.metadata, "integrator": spec.integrator.name, "dt": spec.integrator.dt,
                               "record_every": every, "engine": f"fleet-{spec.mode}", "fleet_id": spec.fleet_id}  # fmt: skip
    result = Result(
        scheme=str(problem.controller.scheme),
        t=np.asarray(st.times[keep], dtype=float),
        eta=X[:, :, 0:d].copy(),
        nu=X[:, :, d : 2 * d].copy(),
        tau=T[:, :, o : o + 3].copy(),
        tau_applied=T[:, :, o + 3 : o + 6].copy(),
        z1d=T[:, :, o + 6 : o + 9].copy(),
        z1d_dot=T[:, :, o + 9 : o + 12].copy(),
        u=T[:, :, o + 12 : o + 15].copy(),
        leader=lp.copy(),
        sigma=np.asarray(problem.sigma, dtype=float),
        status=status,  # type: ignore[arg-type]
        t_diverged=diverged_at,
        message=message,
        metadata=meta,
    )
    metrics = compute_metrics(result, run.metrics) if result.status == "ok" else {}
    shape = formation_distance_error(result, run.adjacency) if run.adjacency is not None and result.t.size else None
    return RunOutcome(run.case, run.scheme, run.label, result, metrics, wall, shape, run.metrics)
