"""Cooperative path following of REMUS 100 fleets: coordination per scheme, faults and FDI, reconfiguration,
the network, determinism, the scenario section and the CLI (bad input: one line naming the key, exit 2)."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.errors import ScenarioError
from shoal.formation import path_coordination as pc
from shoal.io import netcdf3
from shoal.metrics.path_following import coordination_errors
from shoal.scenarios.path_names import is_path_scenario_source, path_scenario_names
from shoal.scenarios.path_section import build_path_scenario, load_path_scenario
from shoal.study.path_following import PathFollowingResult, run_path_following
from shoal.study.path_outputs import metric_rows

runner = CliRunner()


@pytest.fixture(scope="module")
def pf_raw(path_scenario_raw: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    """The raw scenarios of this module: the shared three-REMUS scenario with its path at 2 m depth."""
    return partial(path_scenario_raw, depth=2)


@pytest.fixture(scope="module")
def run_pf(pf_raw: Callable[..., dict[str, Any]]) -> Callable[..., PathFollowingResult]:
    """Build and run the module's scenario with ``pf_raw``'s keyword changes."""

    def _run(**kw: Any) -> PathFollowingResult:
        return run_path_following(build_path_scenario(pf_raw(**kw), "test"))

    return _run


@pytest.fixture(scope="module")
def scheme_run(run_pf: Callable[..., PathFollowingResult]) -> Callable[[str], PathFollowingResult]:
    """The module's scenario run with one coordination scheme, run once per scheme in this module."""

    @cache
    def _scheme_run(scheme: str) -> PathFollowingResult:
        return run_pf(scheme=scheme)

    return _scheme_run


# ---------------------------------------------------------------- coordination
@pytest.mark.parametrize("scheme", pc.PATH_SCHEMES)
def test_coordination_error_converges_with_each_scheme(scheme: str, scheme_run: Callable[[str], PathFollowingResult]) -> None:
    r = scheme_run(scheme)
    spread = np.ptp(r.progress, axis=1)
    assert spread[0] == pytest.approx(20.0)
    assert spread[-1] < 0.1 * spread[0], spread[::10]
    assert np.max(spread[r.t >= 60.0]) < 0.25 * spread[0]
    # the fleet follows the timetable too (the virtual leader's progress)
    assert np.max(np.abs(r.progress[-1] - r.leader[-1])) < 2.0
    # and stays on its path copies
    assert np.max(np.abs(r.cross[r.t >= 40.0])) < 1.0


def test_the_schemes_differ_and_decentralized_uses_no_network(scheme_run: Callable[[str], PathFollowingResult]) -> None:
    runs = {s: scheme_run(s) for s in pc.PATH_SCHEMES}
    assert runs["decentralized"].network == {}
    for s in ("centralized", "semi_state", "semi_desired"):
        assert runs[s].network and runs[s].network["packets_lost"] == 0.0  # ideal network
    assert not np.allclose(runs["semi_state"].progress, runs["centralized"].progress)
    # semi_desired: the vehicles track virtual targets that themselves reach consensus
    t = runs["semi_desired"].target
    assert np.ptp(t[-1]) < 0.05 * np.ptp(t[0])


def test_progress_is_continuous_at_a_switch_of_legs() -> None:
    wp = np.array([[0.0, 0, 0], [100, 0, 0], [100, 50, 0], [0, 50, 0]])
    starts, total = pc.progress_starts(wp, 10.0)
    assert starts.tolist() == [0.0, 90.0, 130.0] and total == 230.0
    straight = np.array([[0.0, 0, 0], [100, 0, 0], [200, 0, 0]])
    assert pc.progress_starts(straight, 10.0)[0].tolist() == [0.0, 100.0]


def test_reduced_graph_pins_orphans_and_closes_the_gap() -> None:
    a = np.zeros((4, 4))
    for i, j in ((0, 1), (1, 2), (2, 3)):
        a[i, j] = a[j, i] = 1.0
    a0 = np.array([1.0, 0, 0, 0])
    active = np.array([True, False, True, True])
    ar, a0r = pc.reduced_graph(a, a0, active)
    assert ar[:, 1].sum() == 0 and ar[1].sum() == 0
    assert a0r.tolist() == [1.0, 0.0, 1.0, 1.0]  # 3 and 4 lost their path to the leader: pinned to it
    off = np.array([[0, -15.0, 0], [0, -5, 0], [0, 5, 0], [0, 15, 0]])
    new = pc.closed_gap_offsets(off, active)
    assert np.allclose(new[[0, 2, 3], 1], [-15.0, 0.0, 15.0]) and new[1, 1] == -5.0


# ---------------------------------------------------------------- faults, FDI, reconfiguration
def test_a_stuck_rudder_is_detected_and_the_fleet_reconfigures(run_pf: Callable[..., PathFollowingResult]) -> None:
    fault = {"vehicle": 3, "actuator": "rudder", "kind": "stuck", "onset": 30.0, "angle_deg": 8.0}
    r = run_pf(faults=[fault])
    assert r.isolated == ("", "", "rudder")
    assert 30.0 <= r.isolated_at[2] < 33.0
    after = r.t > r.isolated_at[2] + 1.0
    assert not r.active[after, 2].any() and r.active[:, :2].all()
    # the gap is closed: the two left spread over the formation's width
    assert r.offsets[:, 1].tolist() == [-10.0, 10.0, 10.0]
    # the others keep their coordination; the faulty one circles away
    assert np.ptp(r.progress[-1, :2]) < 1.0
    assert abs(r.progress[-1, 2] - r.progress[-1, 0]) > 20.0
    assert np.all(np.abs(np.degrees(r.actual[r.t > 31.0, 2, 0]) - 8.0) < 1e-9)  # the fin stays where it stuck
    # without reconfiguration the faulty vehicle stays in the sums and drags the others
    keep = run_pf(faults=[fault], ftc={"on_fault": "none"})
    assert keep.active.all() and keep.isolated[2] == "rudder"
    assert np.ptp(keep.progress[-1]) > 5.0


def test_a_stuck_rudder_at_its_onset_angle_is_found_when_the_command_moves(run_pf: Callable[..., PathFollowingResult]) -> None:
    fault = {"vehicle": 2, "actuator": "rudder", "kind": "stuck", "onset": 20.0}
    wp = [[0, 0, 2], [150, 0, 2], [150, 60, 2]]
    r = run_pf(faults=[fault], t_final=140.0, path={"waypoints": wp, "lookahead": 20.0})
    assert r.isolated[1] == "rudder" and r.isolated_at[1] > 20.0
    assert np.all(np.diff(r.actual[r.t > 20.5, 1, 0]) == 0.0)


def test_stern_plane_and_propeller_faults_are_isolated(run_pf: Callable[..., PathFollowingResult]) -> None:
    r = run_pf(faults=[{"vehicle": 2, "actuator": "stern_plane", "kind": "hard_over", "onset": 30.0, "angle_deg": -1.0}])
    assert r.isolated == ("", "stern_plane", "") and 30.0 <= r.isolated_at[1] < 32.0
    assert r.command[-1, 1, 2] == 0.0  # no depth control: the propeller stops
    loe = run_pf(
        t_final=160.0,
        fdi={"arm_time": 40.0},
        faults=[{"vehicle": 2, "actuator": "propeller", "kind": "loe", "onset": 70.0, "severity": 0.6}],
    )
    assert loe.isolated == ("", "propeller", "") and 70.0 < loe.isolated_at[1] < 100.0
    clean = run_pf(t_final=160.0, fdi={"arm_time": 40.0})
    assert clean.isolated == ("", "", "")  # no false alarm on a fault-free run


def test_the_fdi_model_isolates_after_its_delay(run_pf: Callable[..., PathFollowingResult]) -> None:
    r = run_pf(
        fdi={"model": "model", "delay": 4.0}, faults=[{"vehicle": 1, "actuator": "rudder", "kind": "stuck", "onset": 30.0}]
    )
    assert r.isolated[0] == "rudder" and r.isolated_at[0] == pytest.approx(34.0, abs=0.11)
    none = run_pf(fdi={"model": "none"}, faults=[{"vehicle": 1, "actuator": "rudder", "kind": "stuck", "onset": 30.0}])
    assert none.isolated == ("", "", "") and none.active.all()


# ---------------------------------------------------------------- network, determinism
def test_the_acoustic_network_delays_and_loses_and_runs_are_deterministic(
    run_pf: Callable[..., PathFollowingResult], scheme_run: Callable[[str], PathFollowingResult]
) -> None:
    net = {"model": "acoustic", "delay": 0.5, "loss": 0.2, "broadcast_period": 2.0, "hold": "extrapolate", "seed": 3}
    a, b = run_pf(network=net), run_pf(network=net)
    for name in ("eta", "nu", "command", "progress", "speed_ref"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert 0.1 < a.network["loss_fraction"] < 0.3
    ideal = scheme_run("semi_state")
    assert not np.allclose(a.progress, ideal.progress)
    assert np.ptp(a.progress[-1]) < 2.0  # still coordinated
    other = run_pf(network={**net, "seed": 4})
    assert not np.array_equal(other.progress, a.progress)


# ---------------------------------------------------------------- metrics
def test_coordination_errors_and_metric_rows(scheme_run: Callable[[str], PathFollowingResult]) -> None:
    s = np.array([[0.0, 2.0, 4.0], [1.0, 1.0, 7.0]])
    on = np.array([[True, True, True], [True, True, False]])
    e = coordination_errors(s, on)
    assert e[0].tolist() == [-2.0, 0.0, 2.0] and e[1, :2].tolist() == [0.0, 0.0] and np.isnan(e[1, 2])
    r = scheme_run("semi_state")
    rows = {(row["agent"], row["metric"], row["dof"]): row for row in metric_rows(r)}
    coord = coordination_errors(r.progress, r.active)
    assert rows[("2", "coordination_max", "s")]["value"] == pytest.approx(np.max(np.abs(coord[:, 1])))
    assert rows[("fleet", "spread_max", "s")]["value"] == pytest.approx(20.0)
    assert rows[("1", "cross_track_max", "y_e")]["unit"] == "m"
    assert 0.0 <= rows[("1", "saturation_fraction", "rudder")]["value"] <= 1.0
    assert rows[("1", "saturation_fraction", "propeller")]["value"] == pytest.approx(np.mean(r.saturated[:, 0, 2]), abs=0.05)


# ---------------------------------------------------------------- scenario section and bad input
def test_the_bundled_survey_loads() -> None:
    assert path_scenario_names() == ["remus/survey", "remus/survey-navigation", "remus/survey-relay"]
    sc = load_path_scenario("remus/survey")
    assert sc.n == 5 and sc.scheme == "semi_state" and sc.faults[0].actuator == "rudder"
    assert sc.network.model == "acoustic" and sc.guidance.adaptive
    assert is_path_scenario_source("remus/survey") and not is_path_scenario_source("thesis/3.7.2")
    res = runner.invoke(app, ["list", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["tables"]["path_following"]["rows"]
    assert (
        [r["name"] for r in rows] == ["remus/survey", "remus/survey-navigation", "remus/survey-relay"]
        and rows[0]["vehicles"] == 5
        and rows[0]["description"]
    )
    from shoal.conformance import _path_scenario_checks

    checks = list(_path_scenario_checks("remus/survey"))
    assert [c.passed for c in checks] == [True, True], checks


BAD = [
    ({"path": {"waypoints": [[0, 0, 5]]}}, "path_following.path.waypoints"),
    ({"path": {"waypoints": [[0, 0, 5], [100, 0, 5]], "lookahead": 0.0}}, "path_following.path.lookahead"),
    ({"path": {"waypoints": [[0, 0, 5], [100, 0, 5]], "lookahead": -3.0}}, "path_following.path.lookahead"),
    ({"autopilot": {"heading": {"rudder_limit_deg": -15.0}}}, "path_following.autopilot.heading.rudder_limit_deg"),
    ({"autopilot": {"speed": {"rpm_limit": -1525.0}}}, "path_following.autopilot.speed.rpm_limit"),
    ({"autopilot": {"depth": {"stern_limit_deg": 0.0}}}, "path_following.autopilot.depth.stern_limit_deg"),
    ({"autopilot": {"depth": {"kp_zz": 1.0}}}, "path_following.autopilot.depth.kp_zz"),
    ({"scheme": "swarm"}, "path_following.scheme"),
    ({"coordination": {"speed_min": 2.5}}, "path_following.coordination.speed_max"),
    ({"offsets": [[0, 0, 0]]}, "path_following.offsets"),
    ({"vehicles": ["remus100", "remus100", "torpedo"]}, "path_following.vehicles[2]"),
    ({"faults": [{"vehicle": 9, "actuator": "rudder", "kind": "stuck", "onset": 1.0}]}, "path_following.faults[0].vehicle"),
    ({"faults": [{"vehicle": 1, "actuator": "propeller", "kind": "stuck", "onset": 1.0}]}, "path_following.faults[0].kind"),
    ({"fdi": {"model": "oracle"}}, "path_following.fdi.model"),
]


@pytest.mark.parametrize(("change", "key"), BAD)
def test_bad_input_names_the_key(
    change: dict[str, Any],
    key: str,
    tmp_path: Path,
    pf_raw: Callable[..., dict[str, Any]],
    refuses_path_input: Callable[..., None],
) -> None:
    refuses_path_input(pf_raw(**change), key, tmp_path)


def test_a_semi_scheme_without_a_graph_is_refused(pf_raw: Callable[..., dict[str, Any]]) -> None:
    raw = pf_raw()
    del raw["graph"]
    with pytest.raises(ScenarioError, match="graph") as err:
        build_path_scenario(raw, "x.toml")
    assert err.value.key == "graph"
    raw["path_following"]["scheme"] = "decentralized"
    assert build_path_scenario(raw, "x.toml").graph.n_agents == 3


# ---------------------------------------------------------------- CLI
def test_shoal_run_and_path_follow_write_the_outputs(tmp_path: Path, pf_raw: Callable[..., dict[str, Any]]) -> None:
    f = tmp_path / "pf.toml"
    f.write_text(
        tomli_w.dumps(
            pf_raw(t_final=20.0, faults=[{"vehicle": 3, "actuator": "rudder", "kind": "stuck", "onset": 5.0, "angle_deg": 6.0}])
        )
    )
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", str(f), "--out", str(out), "--no-figures", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["isolated"]["3"]["actuator"] == "rudder" and summary["in_formation_at_end"] == [1, 2]
    ds = netcdf3.read(out / "timeseries.nc")
    assert ds.variables["eta"].data.shape == (21, 3, 6) and ds.variables["command"].data.shape == (21, 3, 3)
    assert {"nu", "actual", "saturated", "cross_track", "depth_error", "progress", "in_formation"} <= set(ds.variables)
    with (out / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {"coordination_max", "cross_track_rms", "depth_error_max", "saturation_fraction", "detection_delay"} <= {
        r["metric"] for r in rows
    }
    res = runner.invoke(app, ["path-follow", str(f), "--out", str(tmp_path / "pf"), "--scheme", "centralized", "--t-final", "10"])
    assert res.exit_code == 0, res.output
    assert {p.name for p in (tmp_path / "pf" / "figures").iterdir()} == {
        "paths.png",
        "depth_attitude.png",
        "actuators.png",
        "coordination.png",
    }
    bad = runner.invoke(app, ["path-follow", str(f), "--scheme", "nope", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "path_following.scheme" in bad.output
    bad = runner.invoke(app, ["path-follow", "thesis/3.7.2", "--out", str(tmp_path / "z")])
    assert bad.exit_code == 2 and "shoal run" in bad.output
    bad = runner.invoke(app, ["run", str(f), "--set", "a.b=1", "--out", str(tmp_path / "y")])
    assert bad.exit_code == 2 and "a: unknown key" in bad.output


def test_the_docs_show_the_bundled_scenario_as_shipped() -> None:
    import re
    import tomllib

    docs = (Path(__file__).parents[1] / "docs" / "cooperative-path-following.md").read_text(encoding="utf-8")
    block = next(b for b in re.findall(r"```toml\n(.*?)```", docs, re.S) if "remus/survey" in b)
    shown = tomllib.loads(block)
    shipped = load_path_scenario("remus/survey").raw
    for table in ("path_following", "graph", "network"):
        assert shown[table] == shipped[table], table


REFUSING = [["tolerance", "--vary", "detection_delay", "--out", "o"], ["tune", "--out", "o"]]


@pytest.mark.parametrize("command", REFUSING)
def test_formation_commands_refuse_a_path_following_scenario_naming_it(command: list[str], tmp_path: Path) -> None:
    """A bundled path-following name or a file with ``[path_following]`` given to a formation command: one line saying
    which commands run it (not 'unknown scenario' or a list of missing keys), exit 2."""
    from shoal.scenarios.loader import load_scenario

    f = tmp_path / "pf.toml"
    f.write_text(tomli_w.dumps(load_path_scenario("remus/survey").raw), encoding="utf-8")
    for source in ("remus/survey", str(f)):
        with pytest.raises(ScenarioError) as info:
            load_scenario(source)
        assert info.value.key == "path_following" and "shoal path-follow" in str(info.value)
        args = [str(tmp_path / "o") if a == "o" else a for a in command[1:]]
        res = runner.invoke(app, [command[0], source, *args])
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1 and "path-following scenario" in lines[0], res.output


def test_show_describes_a_path_following_scenario() -> None:
    res = runner.invoke(app, ["show", "remus/survey-navigation", "--diagram"])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "path following: 5 x remus100, scheme semi_state, 6 waypoints (1320 m)" in out
    assert "faults: vehicle 3 rudder stuck at 360 s" in out and "sensor faults: vehicle 2 depth bias at 300 s" in out
    assert "sensors -> EKF -> sensor FDI (exclusion) -> estimate" in out
    res = runner.invoke(app, ["show", "remus/survey-relay"])
    assert res.exit_code == 0 and "surface leader: cybership2" in res.output and "the true state" in res.output
    settings = ["--set", "path_following.speed=2", "--set", "path_following.faults[0].onset=300"]
    res = runner.invoke(app, ["show", "remus/survey", *settings])
    assert res.exit_code == 0 and "2 m/s" in res.output and "rudder stuck at 300 s" in res.output, res.output


def test_set_changes_a_path_following_run_and_a_bad_key_is_named(tmp_path: Path) -> None:
    out = tmp_path / "short"
    res = runner.invoke(app, ["run", "remus/survey", "--set", "path_following.t_final=4", "--set", "network.loss=0.5",
                              "--no-figures", "--out", str(out), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["t_final"] == 4.0 and s["steps"] == 80
    res = runner.invoke(app, ["path-follow", "remus/survey", "--set", "path_following.speeed=2", "--out", str(tmp_path / "x")])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and "path_following.speeed: unknown key (did you mean 'speed'?)" in lines[0]
