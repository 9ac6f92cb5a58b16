"""One process per vehicle over Zenoh: lockstep reproduces ``shoal run``; failures; real time; the MCAP recording.

Every fleet here is short (0.5-3 s of simulated time, 6 vehicles) and every process is
killed by the launcher's ``finally`` if a test fails (no process outlives its test).
"""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shoal.fleet.agent import AgentStepper, in_neighbours
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim.simulate import simulate
from shoal.study.runner import all_runs, run_built

SHORT = ["--set", "simulation.t_final=0.5", "--set", "metrics.steady_window=0.1"]
#: ``shoal run`` on the numpy engine: the fleet's lockstep vehicles step as it does, to the bit (``auto`` may take a
#: compiled kernel that an earlier test loaded into this process, equal to about 1e-15 only)
NUMPY = ["--set", "simulation.engine=numpy"]


def _one_scheme(tmp_path: Path) -> str:
    """thesis/3.7.2 with only its semi-decentralized scheme (the one whose vehicles need two hops)."""
    from importlib.resources import files

    text = (files("shoal.scenarios.data") / "thesis" / "3.7.2.toml").read_text(encoding="utf-8")
    start, end = text.index("schemes = ["), text.index("]\n", text.index("schemes = [")) + 2
    path = tmp_path / "semi.toml"
    path.write_text(text[:start] + 'schemes = [{ id = "semi_desired", label = "Semi-decentralized" }]\n' + text[end:])
    return str(path)


def _runs(t_final: float, name: str = "thesis/3.7.2", onset: float | None = None) -> list[Any]:
    raw = dict(load_scenario(name).raw)
    raw["simulation"] = {**raw.get("simulation", {}), "t_final": t_final}
    raw["metrics"] = {**raw.get("metrics", {}), "steady_window": t_final / 4}
    if onset is not None:  # every fault (and so its diagnosis and reconfiguration) inside the short run
        raw = json.loads(re.sub(r'"onset": [0-9.eE+-]+', f'"onset": {onset}', json.dumps(raw)))
        raw["fdi"] = {**raw.get("fdi", {}), "delay": min(float(raw.get("fdi", {}).get("delay", 0.0)), onset / 2)}
    return all_runs(load_raw(raw, "short"))


@pytest.mark.parametrize(
    ("name", "onset"), [("thesis/3.7.2", None), ("thesis/3.7.3", None), ("comm/delay", None), ("thesis/4.3.2", 0.05)]
)
def test_per_agent_stepping_is_the_engine_row_by_row(name: str, onset: float | None) -> None:
    """Each agent integrated alone from its neighbours' (and their neighbours') stage states is the numpy engine.

    Covers every scheme of chapter 3, a network block (each receiver runs the network model
    on what it received) and the fault-tolerant laws with faults.
    """
    from shoal.fleet.launch import _hops

    runs = _runs(0.1, name, onset)
    if name.startswith("comm/"):  # two schemes of the last case (the largest delay) are enough
        runs = [r for r in runs if r.problem.has_network and r.case == runs[-1].case][-2:]
        assert runs
    for run in runs:
        p = run.problem
        ref = simulate(p, integrator=run.integrator, engine="numpy")
        n = p.plant.fleet.n_agents
        nb = in_neighbours(p)
        hops = _hops(p)
        ag = [AgentStepper(p, run.integrator, i) for i in range(n)]
        X = _step_all(ag, [a.own for a in ag], 0, ag[0].n_steps, nb, hops, p)
        np.testing.assert_allclose(np.array(X)[:, :3], ref.eta[-1], rtol=0, atol=1e-12, err_msg=run.label)


def _step_all(ag: list[Any], X: list[Any], k0: int, k1: int, nb: list[list[int]], hops: int, p: Any) -> list[Any]:
    """Steps k0..k1-1 of every agent's stepper, exchanging stage states as lockstep does."""
    n, c, h, times, s = len(ag), ag[0].c, ag[0].h, ag[0].times, ag[0].n_stages
    nodes = p.reference.sample((times[:-1, None] + c[None, :] * h).ravel())
    P, V, A = (x.reshape(-1, s, 3) for x in (nodes.p, nodes.v, nodes.a))
    for k in range(k0, k1):
        K: list[list[Any]] = [[] for _ in range(n)]
        for st in range(s):
            xs = [ag[i].stage_state(X[i], K[i], st) for i in range(n)]
            for i in range(n):
                ag[i].view[i] = xs[i]
                for j in nb[i]:
                    ag[i].view[j] = xs[j]
                    for m in nb[j] if hops == 2 else []:
                        ag[i].view[m] = xs[m]
            for i in range(n):
                if st == 0:
                    ag[i].event(k, P[k, 0], V[k, 0], A[k, 0])
                K[i].append(ag[i].derivative(k, st, P[k, st], V[k, st], A[k, st]))
        X = [ag[i].combine(X[i], K[i]) for i in range(n)]
        for i in range(n):
            ag[i].view[i] = X[i]
    return X


@pytest.mark.parametrize(("name", "onset", "at"), [("comm/delay", None, 4), ("thesis/4.3.2", 0.05, 6)])
def test_agent_checkpoint_resumes_to_the_bit(name: str, onset: float | None, at: int) -> None:
    """A vehicle's checkpoint (view, network block, actuator stage; pickled) restored in a fresh stepper goes on
    exactly as the uninterrupted stepper (a network's delay lines, a fault's switch after the checkpoint)."""
    import pickle

    from shoal.fleet.launch import _hops

    runs = _runs(0.1, name, onset)
    run = [r for r in runs if r.problem.has_network][-1] if name.startswith("comm/") else runs[-1]
    p = run.problem
    n, nb, hops = p.plant.fleet.n_agents, in_neighbours(p), _hops(p)
    ag = [AgentStepper(p, run.integrator, i) for i in range(n)]
    X = _step_all(ag, [a.own for a in ag], 0, at, nb, hops, p)  # 4.3.2: between the fault's events (steps 5, 8)
    snaps = pickle.loads(pickle.dumps([a.snapshot() for a in ag]))
    whole = _step_all(ag, X, at, ag[0].n_steps, nb, hops, p)
    fresh = [AgentStepper(p, run.integrator, i) for i in range(n)]
    for a, snap in zip(fresh, snaps, strict=True):
        a.restore(snap)
    resumed = _step_all(fresh, X, at, ag[0].n_steps, nb, hops, p)
    np.testing.assert_array_equal(np.array(resumed), np.array(whole))


def test_a_torn_checkpoint_is_skipped_and_the_step_before_kept(tmp_path: Path) -> None:
    from shoal.fleet.spec import CheckpointWriter, checkpoint_path, read_checkpoints

    w = CheckpointWriter(tmp_path, 2)
    w.write(7, {"x": np.arange(3.0)})
    w.write(8, {"x": np.arange(4.0)})
    w.write(9, {"x": np.arange(5.0)})  # overwrites step 7's file: shorter payloads leave old bytes behind, ignored
    w.close()
    got = read_checkpoints(tmp_path, 2)
    assert sorted(got) == [8, 9] and np.array_equal(got[9]["x"], np.arange(5.0))
    path = checkpoint_path(tmp_path, 2, 9)
    raw = bytearray(path.read_bytes())
    raw[60] ^= 0xFF  # a write cut short or a flipped byte
    path.write_bytes(bytes(raw))
    assert sorted(read_checkpoints(tmp_path, 2)) == [8]


def _without(controller: Any, gone: int) -> Any:
    """``controller`` with every graph rebuilt without agent ``gone``'s links (``gone`` pinned, so it stays valid)."""
    from dataclasses import fields, is_dataclass, replace

    from shoal.graphs.graph import CommGraph

    changes: dict[str, Any] = {}
    for f in fields(controller):
        v = getattr(controller, f.name)
        if isinstance(v, CommGraph):
            A = np.array(v.adjacency)
            A[:, gone] = A[gone, :] = 0.0
            a0 = np.array(v.pinning)
            a0[gone] = max(a0[gone], 1.0)
            changes[f.name] = CommGraph(A, a0, v.name)
        elif f.init and is_dataclass(v) and not isinstance(v, type):
            changes[f.name] = _without(v, gone)
    return replace(controller, **changes) if changes else controller


@pytest.mark.parametrize("name", ["thesis/3.7.2", "comm/delay"])
def test_dropped_vehicle_is_the_engine_on_the_graph_without_its_links(name: str) -> None:
    """--on-lost drop: agents that drop vehicle 5 step as the numpy engine on the graph without 5's links (1e-9)."""
    from dataclasses import replace

    from shoal.fleet.launch import _hops

    runs = _runs(0.2, name)
    if name.startswith("comm/"):  # a network: the network block gives the links weight 0
        runs = [r for r in runs if r.problem.has_network and r.case == runs[-1].case][-1:]
        assert runs
    gone = 4
    changed = 0
    for run in runs:
        p = run.problem
        ref = simulate(replace(p, controller=_without(p.controller, gone)), integrator=run.integrator, engine="numpy")
        n = p.plant.fleet.n_agents
        nb = in_neighbours(p)
        hops = _hops(p)
        ag = [AgentStepper(p, run.integrator, i) for i in range(n)]
        for a in ag:
            a.drop_links([gone])
        c, h, times, s = ag[0].c, ag[0].h, ag[0].times, ag[0].n_stages
        nodes = p.reference.sample((times[:-1, None] + c[None, :] * h).ravel())
        P, V, A = (x.reshape(-1, s, 3) for x in (nodes.p, nodes.v, nodes.a))
        X = [a.own for a in ag]
        keep = [i for i in range(n) if i != gone]
        for k in range(ag[0].n_steps):
            K: list[list[Any]] = [[] for _ in range(n)]
            for st in range(s):
                xs = [ag[i].stage_state(X[i], K[i], st) if i != gone else X[i] for i in range(n)]
                for i in keep:
                    ag[i].view[i] = xs[i]
                    for j in nb[i]:
                        ag[i].view[j] = xs[j]
                        for m in nb[j] if hops == 2 else []:
                            ag[i].view[m] = xs[m]
                for i in keep:
                    K[i].append(ag[i].derivative(k, st, P[k, st], V[k, st], A[k, st]))
            X = [ag[i].combine(X[i], K[i]) if i != gone else X[i] for i in range(n)]
        got = np.array(X)[keep, :3]
        np.testing.assert_allclose(got, ref.eta[-1, keep], rtol=0, atol=1e-9, err_msg=run.label)
        full = simulate(p, integrator=run.integrator, engine="numpy")
        changed += bool(np.abs(full.eta[-1, keep] - ref.eta[-1, keep]).max() > 1e-6)
    assert changed, "dropping vehicle 5 changes its neighbours in a law that reads the graph"


def test_unreachable_from_leader_on_a_path() -> None:
    """A path 1-2-3-4 pinned at 1: losing 2 cuts 3 and 4 off the leader; a ring loses no one."""
    from dataclasses import dataclass

    from shoal.fleet.dropout import unreachable_from_leader
    from shoal.graphs.graph import CommGraph, ring

    @dataclass(frozen=True)
    class Law:  # any controller that holds a graph
        graph: CommGraph

    A = np.zeros((4, 4))
    for i in range(3):
        A[i, i + 1] = A[i + 1, i] = 1.0
    path = Law(CommGraph(A, np.array([1.0, 0, 0, 0])))
    assert unreachable_from_leader(path, 4, [1]) == [2, 3]
    assert unreachable_from_leader(path, 4, [3]) == []
    assert unreachable_from_leader(path, 4, []) == []
    assert unreachable_from_leader(Law(ring(6, pinned=(1,))), 6, [4]) == []
    assert unreachable_from_leader(Law(ring(6, pinned=(1,))), 6, [1, 5]) == [2, 3, 4]


def _metrics(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_fleet_lockstep_reproduces_shoal_run_and_records_mcap(tmp_path: Path) -> None:
    """shoal fleet (one process per vehicle) == shoal run to 1e-9 in every metric; the MCAP matches timeseries.nc."""
    pytest.importorskip("zenoh")
    pytest.importorskip("mcap_ros2")
    import xarray as xr
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from typer.testing import CliRunner

    from shoal.cli.main import app

    cli = CliRunner()
    scenario = _one_scheme(tmp_path)
    a = cli.invoke(app, ["run", scenario, *SHORT, "--out", str(tmp_path / "run"), "--no-figures", "--no-report", "-q",
                         "--mcap", *NUMPY])  # fmt: skip
    assert a.exit_code == 0, a.output
    b = cli.invoke(app, ["fleet", scenario, *SHORT, "--out", str(tmp_path / "fleet"), "--no-figures", "--no-report",
                         "-q"])  # fmt: skip
    assert b.exit_code == 0, b.output
    ra, rb = _metrics(tmp_path / "run" / "metrics.csv"), _metrics(tmp_path / "fleet" / "metrics.csv")
    assert len(ra) == len(rb) > 0
    for x, y in zip(ra, rb, strict=True):
        for col, v in x.items():
            try:
                fa, fb = float(v), float(y[col])
            except ValueError:
                assert v == y[col], col
                continue
            assert (math.isnan(fa) and math.isnan(fb)) or abs(fa - fb) <= 1e-9 * max(1.0, abs(fa)), (col, fa, fb)
    with xr.open_dataset(tmp_path / "run" / "timeseries.nc") as da, xr.open_dataset(tmp_path / "fleet" / "timeseries.nc") as db:
        np.testing.assert_allclose(db["eta"].values, da["eta"].values, rtol=0, atol=1e-9)
        eta = db["eta"].isel(run=0).values
        tau = db["tau"].isel(run=0).values
        t = db["time"].values
    for rec in ("run", "fleet"):
        poses: dict[str, list[tuple[int, float, float]]] = {}
        thrust: dict[str, list[float]] = {}
        tf: dict[str, list[tuple[str, float, float, float]]] = {}
        with open(tmp_path / rec / "recording.mcap", "rb") as fh:
            for _, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                if channel.topic == "/tf":  # map_ned -> every vehicle's body frame, each step
                    for x in msg.transforms:
                        q = x.transform.rotation
                        tf.setdefault(x.child_frame_id, []).append(
                            (x.header.frame_id, x.transform.translation.x, x.transform.translation.y,
                             2.0 * math.atan2(q.z, q.w))
                        )  # fmt: skip
                if channel.topic.endswith("/pose"):
                    poses.setdefault(channel.topic, []).append((message.log_time, msg.pose.position.x, msg.pose.position.y))
                elif channel.topic.endswith("/thrust"):
                    thrust.setdefault(channel.topic, []).append(msg.wrench.force.x)
        for i in range(eta.shape[1]):
            got = np.asarray(poses[f"/shoal/Semi_decentralized/agent_{i + 1}/pose"])
            np.testing.assert_allclose(got[:, 0] * 1e-9, t, atol=1e-9)
            np.testing.assert_allclose(got[:, 1], eta[:, i, 0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(got[:, 2], eta[:, i, 1], rtol=0, atol=1e-9)
            np.testing.assert_allclose(thrust[f"/shoal/Semi_decentralized/agent_{i + 1}/thrust"], tau[:, i, 0], atol=1e-9)
            body = np.asarray([x[1:] for x in tf[f"agent_{i + 1}/base_link_frd"]])
            assert {x[0] for x in tf[f"agent_{i + 1}/base_link_frd"]} == {"map_ned"}
            np.testing.assert_allclose(body, eta[:, i, :3], rtol=0, atol=1e-9)
    links = _metrics(tmp_path / "fleet" / "links.csv")
    assert {(r["receiver"], r["sender"]) for r in links} >= {("1", "2"), ("1", "6"), ("2", "1")}
    assert all(int(r["steps_missing"]) == 0 for r in links)
    for r in links:  # both latencies, named: the transport's and the value's age when it was used
        assert 0.0 <= float(r["transport_p50_ms"]) <= float(r["transport_max_ms"])
        assert float(r["age_max_ms"]) >= float(r["transport_max_ms"]) - 1e-3
    assert ",vehicle_lost," not in (tmp_path / "fleet" / "fleet_events.csv").read_text()
    assert (tmp_path / "fleet" / "rejected.csv").read_text().strip() == "case,label,receiver,sender,reason,frames"
    assert not list((tmp_path / "fleet" / "fleet").glob("*/fleet.key"))  # the run key goes with the run


def test_bad_fleet_options_are_one_line_errors(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from shoal.cli.main import app

    r = CliRunner().invoke(app, ["fleet", "thesis/3.7.2", "--mode", "fast", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--mode" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["fleet", "thesis/3.7.2", "--on-lost", "forget", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--on-lost" in r.output and "Traceback" not in r.output


def test_cli_warns_of_a_vehicle_cut_off_from_the_leader(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An ``unreachable_from_leader`` event of a fleet run goes to fleet_events.csv and a warning on stderr."""
    pytest.importorskip("zenoh")
    from typer.testing import CliRunner

    import shoal.fleet.launch as launch
    from shoal.cli.main import app

    def fake(run: Any, log_dir: Path, **kw: Any) -> Any:  # the clock's events, without the processes
        assert kw["on_lost"] == "hold"
        events = ["1.0,0,vehicle_lost,30,3", "1.0,0,unreachable_from_leader,30,4"]
        return launch.FleetRun(run_built(run), log_dir, events)

    monkeypatch.setattr(launch, "run_fleet", fake)
    out = tmp_path / "f"
    short = ["--set", "simulation.t_final=0.05", "--set", "metrics.steady_window=0.01"]
    r = CliRunner().invoke(app, ["fleet", _one_scheme(tmp_path), *short, "--on-lost", "hold",
                                 "--out", str(out), "--no-figures", "--no-report", "--no-mcap", "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "vehicle 4 has no path from the leader from step 30" in r.output
    assert "unreachable_from_leader,30,4" in (out / "fleet_events.csv").read_text()


def test_killed_vehicle_is_a_lost_link_and_rejoins_from_its_last_state(tmp_path: Path) -> None:
    """Kill vehicles 3 and 5 mid-run: their neighbours drop the lost links, the run goes on; 3, restarted, rejoins.

    With ``--on-lost drop`` (the default) the vehicles left keep formation with the leader.
    """
    pytest.importorskip("zenoh")
    from shoal.fleet.launch import Failure, run_fleet
    from shoal.fleet.spec import read_records, vehicle_record_size

    run = _runs(4.0)[0]
    failures = [Failure(3, kill_at=0.3, restart_at=0.6), Failure(5, kill_at=0.5, crash=True)]
    fr = run_fleet(run, tmp_path / "logs", real_time_factor=1.0, failures=failures, timeout=120)
    assert [c[0] for c in fr.crashed] == [5]  # 5 crashed (3 was stopped on purpose and restarted)
    kinds = [(e.split(",")[2], e.split(",")[-1]) for e in fr.events]
    assert ("vehicle_lost", "3") in kinds and ("vehicle_rejoined", "3") in kinds
    assert any(k == "restarted" for k, _ in kinds)
    assert ("vehicle_lost", "5") in kinds and ("vehicle_rejoined", "5") not in kinds
    assert ("link_lost", "5") in kinds  # seen by its neighbours (4 and 6)
    assert fr.outcome.result.status == "ok" and fr.outcome.result.t[-1] == pytest.approx(4.0)
    assert np.all(np.isfinite(fr.outcome.result.eta))
    nx = 6 + run.problem.controller.n_states
    rec = read_records(tmp_path / "logs" / "agent_3.bin", vehicle_record_size(nx))
    steps = rec[:, 0].astype(int)
    gap = np.flatnonzero(np.diff(steps) > 1)
    assert gap.size == 1, "one outage, then the vehicle steps again"
    k = gap[0]
    # resumed from its last checkpoint: what it published after its last recorded step, or, were it killed in the
    # microseconds between that record and its checkpoint, the state that step started from
    resumed, published, started = rec[k + 1, 2 : 2 + nx], rec[k, 2 + nx + 15 : 2 + 2 * nx + 15], rec[k, 2 : 2 + nx]
    assert np.array_equal(resumed, published) or np.array_equal(resumed, started), (resumed, published, started)
    assert steps[-1] == round(4.0 / run.integrator.dt)
    assert ("link_restored", "3") in kinds  # vehicles 2 and 4 hear 3 again: its links weigh again
    assert not any(k == "unreachable_from_leader" for k, _ in kinds)  # a ring without one vehicle is a path
    # --on-lost drop (default): vehicle 5's links carry weight 0, so the rest keep formation with the leader.
    # Measured (docs/fleet.md): vehicles 1, 2, 4, 6 end <= 0.07 m from their formation points, vehicle 3 (down
    # about 1 s, restarted) 0.19 m; with --on-lost hold vehicles 4 and 6 end ~12 m off (they hold vehicle 5)
    err = np.linalg.norm(fr.outcome.result.error("formation")[-1, :, :2], axis=1)
    assert err[[0, 1, 3, 5]].max() < 0.5, err
    assert err[2] < 1.0, err


def test_a_peer_without_the_key_moves_nothing(tmp_path: Path) -> None:
    """A peer that knows the format and the fleet id but not the run key: forged, replayed and garbage frames are
    rejected, counted per sender and reason, logged once each, and the run is shoal run's."""
    pytest.importorskip("zenoh")
    from shoal.fleet.launch import run_fleet
    from shoal.fleet.outputs import rejection_summary

    run = _runs(0.5)[0]
    rogue = Path(__file__).with_name("fleet_rogue.py")

    def extra(spec: Any) -> list[subprocess.Popen[bytes]]:
        return [subprocess.Popen([sys.executable, str(rogue), str(tmp_path / "logs" / "spec.pkl"), "30"])]

    fr = run_fleet(run, tmp_path / "logs", extra_processes=extra, timeout=120)
    ref = run_built(run)
    np.testing.assert_allclose(fr.outcome.result.eta, ref.result.eta, rtol=0, atol=1e-9)
    for m, v in ref.metrics.items():
        np.testing.assert_allclose(fr.outcome.metrics[m], v, rtol=0, atol=1e-9)
    total = {(s, r): n for s, r, n in rejection_summary(fr.rejected)}
    for reason in ("bad_mac", "replayed", "magic", "version", "other_fleet"):
        assert total.get(("2", reason), 0) > 0, (reason, total)  # on vehicle 2's key (its neighbours 1 and 3)
    assert total.get(("0", "bad_mac"), 0) > 0 and total.get(("0", "replayed"), 0) > 0  # on the clock's key
    assert sum(total.values()) > 100
    assert not any(",vehicle_lost," in e or ",link_lost," in e for e in fr.events)
    log = (tmp_path / "logs" / "vehicle_1.log").read_text()
    logged = [line for line in log.splitlines() if "rejected a message" in line]
    rows = [r.split(",") for r in fr.rejected if r.startswith("1,")]
    assert len(logged) == len(rows), (logged, rows)  # one line per sender and reason, however many frames


def test_real_time_mode_records_latency_and_loss_per_link(tmp_path: Path) -> None:
    pytest.importorskip("zenoh")
    from shoal.fleet.launch import run_fleet

    run = _runs(1.0)[0]
    fr = run_fleet(run, tmp_path / "logs", mode="realtime", real_time_factor=4.0, late="skip", timeout=120)
    assert fr.outcome.result.status == "ok"
    lag = {r.split(",")[0]: r.split(",") for r in fr.lag}  # process, ticks, skipped, lag p50 / p99 / max
    assert set(lag) == {str(p) for p in range(7)}
    for r in lag.values():
        assert int(r[1]) > 0 and int(r[2]) >= 0 and 0.0 <= float(r[3]) <= float(r[5]), r
        assert int(r[1]) + int(r[2]) <= 101
    assert not any(",vehicle_lost," in e for e in fr.events)
    # neighbours' latest states, held over a step and as late as the processes run: not shoal run's numbers
    assert fr.outcome.result.t[-1] == pytest.approx(1.0) and np.all(np.isfinite(fr.outcome.result.eta))
    rows = [r.split(",") for r in fr.links]
    assert {(r[0], r[1]) for r in rows} >= {("1", "2"), ("1", "6")}
    for r in rows:
        assert int(r[2]) > 0 and 0.0 <= float(r[4]) <= 1.0 and 0.0 <= float(r[5]) <= float(r[8])


def test_leader_crash_has_its_exit_code_and_resume_gives_the_uninterrupted_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """shoal fleet whose leader is killed mid-run exits 4; ``shoal fleet --resume`` then continues from every
    vehicle's checkpoint, and the result is the uninterrupted lockstep run's (shoal run's) to the bit."""
    pytest.importorskip("zenoh")
    import xarray as xr
    from typer.testing import CliRunner

    import shoal.fleet.launch as launch
    from shoal.cli.main import app

    cli = CliRunner()
    scenario = _one_scheme(tmp_path)
    short = ["--set", "simulation.t_final=0.3", "--set", "metrics.steady_window=0.1"]
    quiet = ["--no-figures", "--no-report", "--no-mcap", "-q"]
    real = launch.run_fleet

    def crashing(run: Any, log_dir: Path, **kw: Any) -> Any:
        return real(run, log_dir, failures=[launch.Failure(0, kill_at=0.12, crash=True)], **kw)

    monkeypatch.setattr(launch, "run_fleet", crashing)
    out = tmp_path / "fleet"
    r = cli.invoke(app, ["fleet", scenario, *short, "--out", str(out), *quiet])
    assert r.exit_code == launch.EXIT_PROCESS == 4, r.output
    assert "leader process was killed" in r.output and "Traceback" not in r.output
    (logs,) = (out / "fleet").iterdir()
    assert launch.fleet_state(logs) == "partial" and not (logs / "fleet.key").exists()
    monkeypatch.setattr(launch, "run_fleet", real)
    r = cli.invoke(app, ["fleet", scenario, *short, "--out", str(tmp_path / "x"), "--resume", *quiet])
    assert r.exit_code == 2 and "no fleet run to resume" in r.output
    other = ["--set", "simulation.t_final=0.2", "--set", "metrics.steady_window=0.1"]
    r = cli.invoke(app, ["fleet", scenario, *other, "--out", str(out), "--resume", *quiet])
    assert r.exit_code == 2 and "another run" in r.output, r.output
    r = cli.invoke(app, ["fleet", scenario, *short, "--out", str(out), "--resume", "--mode", "realtime", *quiet])
    assert r.exit_code == 2 and "--mode lockstep" in r.output, r.output
    r = cli.invoke(app, ["fleet", scenario, *short, "--out", str(out), "--resume", *quiet])
    assert r.exit_code == 0, r.output
    resumed = [e for e in (logs / "events_0.csv").read_text().splitlines() if ",resumed," in e]
    assert len(resumed) == 1 and 5 <= int(resumed[0].split(",")[3]) < 30  # from the step every vehicle had
    r = cli.invoke(app, ["run", scenario, *short, "--out", str(tmp_path / "run"), *quiet[:2], "-q", *NUMPY])
    assert r.exit_code == 0, r.output
    with xr.open_dataset(tmp_path / "run" / "timeseries.nc") as da, xr.open_dataset(out / "timeseries.nc") as db:
        for name in ("eta", "nu", "tau", "z1d", "u"):
            np.testing.assert_array_equal(db[name].values, da[name].values, err_msg=name)
    assert _metrics(tmp_path / "run" / "metrics.csv") == _metrics(out / "metrics.csv")
    r = cli.invoke(app, ["fleet", scenario, *short, "--out", str(out), "--resume", *quiet])  # finished: assembled again
    assert r.exit_code == 0 and _metrics(tmp_path / "run" / "metrics.csv") == _metrics(out / "metrics.csv")


def test_realtime_fleet_that_cannot_keep_up_stops_or_skips(tmp_path: Path) -> None:
    """--late stop: a vehicle more than --max-lag s behind the clock ends the run (exit code 5); --late skip catches up."""
    pytest.importorskip("zenoh")
    from shoal.fleet.launch import EXIT_LATE, FleetError, run_fleet

    run = _runs(2.0)[0]
    with pytest.raises(FleetError, match="behind the clock") as exc:
        run_fleet(run, tmp_path / "logs", mode="realtime", real_time_factor=200.0, late="stop", max_lag=0.05,
                  timeout=120)  # fmt: skip
    assert exc.value.exit_code == EXIT_LATE
    events = "".join(p.read_text() for p in (tmp_path / "logs").glob("events_*.csv"))
    assert ",behind_clock," in events
    # --late skip: the same fleet jumps to the newest tick when it is behind, and finishes
    fr = run_fleet(run, tmp_path / "skip", mode="realtime", real_time_factor=200.0, late="skip", max_lag=0.05, timeout=120)
    lag = [r.split(",") for r in fr.lag if not r.startswith("0,")]
    assert sum(int(r[2]) for r in lag) > 0, lag  # ticks skipped
    assert all(int(r[1]) + int(r[2]) <= 201 for r in lag)
    assert fr.outcome.result.t[-1] == pytest.approx(2.0) and np.all(np.isfinite(fr.outcome.result.eta))


def test_cli_exit_codes_of_crashed_processes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A crashed vehicle: outputs written, exit 4; a crashed leader: exit 4, one line; neither is 2 (invalid input)."""
    pytest.importorskip("zenoh")
    from typer.testing import CliRunner

    import shoal.fleet.launch as launch
    from shoal.cli.main import app

    def crashed_vehicle(run: Any, log_dir: Path, **kw: Any) -> Any:
        return launch.FleetRun(run_built(run), log_dir, crashed=[(3, 1, 0.02)], rejected=["1,2,bad_mac,40"])

    def crashed_leader(run: Any, log_dir: Path, **kw: Any) -> Any:
        raise launch.FleetError("the leader process ended with status 1", launch.EXIT_PROCESS)

    short = ["--set", "simulation.t_final=0.05", "--set", "metrics.steady_window=0.01"]
    scenario = _one_scheme(tmp_path)
    monkeypatch.setattr(launch, "run_fleet", crashed_vehicle)
    out = tmp_path / "a"
    r = CliRunner().invoke(app, ["fleet", scenario, *short, "--out", str(out), "--no-figures", "--no-report", "--no-mcap",
                                 "-q"])  # fmt: skip
    assert r.exit_code == 4, r.output
    assert "vehicle 3" in r.output and "crashed" in r.output and "rejected 40 frames" in r.output
    assert (out / "metrics.csv").is_file() and "1,2,bad_mac,40" in (out / "rejected.csv").read_text()
    monkeypatch.setattr(launch, "run_fleet", crashed_leader)
    r = CliRunner().invoke(app, ["fleet", scenario, *short, "--out", str(tmp_path / "b"), "--no-figures", "--no-report",
                                 "--no-mcap", "-q"])  # fmt: skip
    assert r.exit_code == 4 and "leader process" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["fleet", scenario, "--resume", "--out", str(tmp_path / "none")])
    assert r.exit_code == 2 and "no fleet run to resume" in r.output
    r = CliRunner().invoke(app, ["fleet", scenario, "--late", "never", "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "--late" in r.output
    r = CliRunner().invoke(app, ["fleet", "--help"], env={"COLUMNS": "200"})
    assert "4 a vehicle or the leader process crashed" in " ".join(r.output.split())


@pytest.mark.slow
def test_short_runs_without_failures_lose_no_vehicle(tmp_path: Path) -> None:
    """The last step of a run with no failure is no vehicle_lost (vehicles wait for the clock's stop tick)."""
    pytest.importorskip("zenoh")
    from shoal.fleet.launch import run_fleet

    run = _runs(0.05)[0]
    for k in range(3):
        fr = run_fleet(run, tmp_path / f"logs{k}", timeout=120)
        assert not any(",vehicle_lost," in e or ",link_lost," in e for e in fr.events), fr.events
        assert not fr.crashed and fr.outcome.result.status == "ok"
