"""Cooperative path following on the vehicles' own sensors (``[path_following.sensing6]``): the fleet flies on
its navigation estimates, the recorded errors are the truth's, a sensor fault is found by the vehicle that has
it, runs are deterministic, and bad input names its key."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.errors import SimulationError
from shoal.io import netcdf3
from shoal.metrics.path_following import cross_track_error
from shoal.scenarios.path_section import build_path_scenario
from shoal.study.path_following import PathFollowingResult, run_path_following
from shoal.study.path_outputs import metric_rows, summary

runner = CliRunner()

#: A depth bias of 0.5 m on vehicle 2 from 40 s, found by its sensor FDI.
DEPTH_FAULT = [{"agent": 2, "sensor": "depth", "kind": "bias", "onset": 40.0, "magnitude": 0.5}]


@pytest.fixture(scope="module")
def nav_raw(path_scenario_raw: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    """Three REMUS 100 on a straight path at 5 m depth for 80 s (the shared scenario, shortened)."""
    return partial(path_scenario_raw, depth=5, t_final=80.0, record_every=5)


@pytest.fixture(scope="module")
def nav_run(nav_raw: Callable[..., dict[str, Any]]) -> Callable[..., PathFollowingResult]:
    """The module's runs, by a key of keyword changes (each run once)."""
    cases: dict[str, dict[str, Any]] = {
        "truth": {},
        "sensors": {"sensing6": {}},
        "fault": {"sensing6": {"fdi": {}}, "sensor_faults": DEPTH_FAULT},
        "fault, no fdi": {"sensing6": {}, "sensor_faults": DEPTH_FAULT},
        "seed 5": {"sensing6": {}, "sensing_seed": 5},
    }

    @cache
    def _run(case: str) -> PathFollowingResult:
        return run_path_following(build_path_scenario(nav_raw(**cases[case]), "test"))

    return _run


def _rows(r: PathFollowingResult) -> dict[tuple[str, str, str], float]:
    return {(row["agent"], row["dof"], row["metric"]): row["value"] for row in metric_rows(r)}


def test_the_fleet_flies_on_its_estimates_and_stays_coordinated(nav_run: Callable[..., PathFollowingResult]) -> None:
    truth, nav = nav_run("truth"), nav_run("sensors")
    assert truth.navigation is None and truth.eta_est is None
    assert nav.navigation is not None and nav.eta_est is not None
    assert nav.eta_est.shape == nav.eta.shape
    # what they flew on is not the truth, but close to it (metre-level fixes, a DVL at 1 cm/s)
    gap = np.linalg.norm(nav.eta_est[..., 0:3] - nav.eta[..., 0:3], axis=-1)
    assert 0.01 < float(np.max(gap)) < 5.0
    # flying on the estimate moves the true track off the path by about the navigation error, no more
    r_t, r_n = _rows(truth), _rows(nav)
    assert r_n[("fleet", "y_e", "cross_track_rms")] > r_t[("fleet", "y_e", "cross_track_rms")]
    assert r_n[("fleet", "y_e", "cross_track_rms")] < 2.0
    assert 0.05 < r_n[("fleet", "xyz", "position_estimation_rms")] < 2.0
    assert np.ptp(nav.progress[-1]) < 3.0  # the fleet still coordinates along the path
    assert not any(rec.alarms for rec in nav.navigation)  # no sensor FDI asked for


def test_the_recorded_path_errors_are_the_truths(nav_run: Callable[..., PathFollowingResult]) -> None:
    """``cross`` is the guidance's cross-track error at the true position: equal to an independent projection of the
    true positions on each vehicle's path copy (a straight path: one leg, no leg-switch ambiguity)."""
    r = nav_run("sensors")
    sc = r.scenario
    for i in range(sc.n):
        path = sc.waypoints + sc.offsets[i]
        independent = cross_track_error(path, r.eta[:, i, 0:3])
        assert np.allclose(np.abs(r.cross[:, i]), np.abs(independent), atol=1e-9)
        seen = cross_track_error(path, r.eta_est[:, i, 0:3]) if r.eta_est is not None else independent
        assert not np.allclose(np.abs(r.cross[:, i]), np.abs(seen), atol=1e-3)  # not the estimate's


def test_a_depth_bias_is_found_by_the_vehicle_that_has_it(nav_run: Callable[..., PathFollowingResult]) -> None:
    r = nav_run("fault")
    assert r.navigation is not None
    alarms = [rec.alarms for rec in r.navigation]
    assert set(alarms[1]) == {"depth"} and not alarms[0] and not alarms[2]
    t_alarm, estimate = alarms[1]["depth"]
    assert 40.0 < t_alarm < 50.0
    assert estimate[0] == pytest.approx(0.5, abs=0.15)
    assert r.navigation[1].excluded == ("depth",)
    rows = _rows(r)
    assert rows[("2", "depth", "sensor_alarm_at")] == pytest.approx(t_alarm)
    assert ("1", "depth", "sensor_alarm_at") not in rows
    s = summary(r)
    assert s["navigation"]["sensor_alarms"] == {"2": {"depth": t_alarm}}
    assert s["navigation"]["excluded"] == {"2": ["depth"]}
    # excluded, the biased sensor no longer pulls the vehicle off its depth; without the FDI it flies 0.5 m shallow
    clean, blind = nav_run("sensors"), nav_run("fault, no fdi")
    late = r.t >= 60.0
    assert np.max(np.abs(r.eta[late, 1, 2] - clean.eta[late, 1, 2])) < 0.1
    assert np.min(clean.eta[late, 1, 2] - blind.eta[late, 1, 2]) > 0.4
    assert np.max(np.abs(blind.eta[late, 0, 2] - clean.eta[late, 0, 2])) < 0.1  # the others' depth untouched


def test_navigating_runs_are_deterministic_and_keyed_by_their_seed(
    nav_raw: Callable[..., dict[str, Any]], nav_run: Callable[..., PathFollowingResult]
) -> None:
    a = nav_run("sensors")
    b = run_path_following(build_path_scenario(nav_raw(sensing6={}), "again"))
    for name in ("eta", "eta_est", "command", "progress", "cross"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.eta_est, nav_run("seed 5").eta_est)
    # each vehicle its own draws: no two vehicles' estimation errors are the same series
    assert a.navigation is not None
    errs = [rec.error()[:, 0] for rec in a.navigation]
    assert not np.allclose(errs[0], errs[1]) and not np.allclose(errs[1], errs[2])


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"sensor_faults": DEPTH_FAULT}, "path_following.sensor_faults"),
        ({"sensing6": {"depth": {"sigma_m": -1.0}}}, "path_following.sensing6.depth.sigma_m"),
        ({"sensing6": {"dvl": {"bias_walk": 0.1}}}, "path_following.sensing6.dvl.bias_walk"),
        ({"sensing6": {"sonar": {}}}, "path_following.sensing6.sonar"),
        ({"sensing6": {}, "sensor_faults": [{**DEPTH_FAULT[0], "agent": 4}]}, "path_following.sensor_faults[0].agent"),
        ({"sensing6": {}, "sensor_faults": [{**DEPTH_FAULT[0], "sensor": "range"}]}, "path_following.sensor_faults[0].sensor"),
        ({"sensing6": {}, "sensing_seed": -1}, "path_following.sensing_seed"),
        ({"sensing6": {"fdi": {"warmup_s": "soon"}}}, "path_following.sensing6.fdi.warmup_s"),
    ],
)
def test_bad_sensing_input_names_the_key(
    change: dict[str, Any],
    key: str,
    tmp_path: Path,
    nav_raw: Callable[..., dict[str, Any]],
    refuses_path_input: Callable[..., None],
) -> None:
    refuses_path_input(nav_raw(**change), key, tmp_path)


def test_path_follow_writes_the_estimates(tmp_path: Path, nav_raw: Callable[..., dict[str, Any]]) -> None:
    raw = nav_raw(sensing6={"fdi": {}}, sensor_faults=DEPTH_FAULT, t_final=60.0)
    path = tmp_path / "nav.toml"
    path.write_text(tomli_w.dumps(raw), encoding="utf-8")
    out = tmp_path / "out"
    res = runner.invoke(app, ["path-follow", str(path), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "sensor alarms" in res.output and "depth at" in res.output
    assert (out / "figures" / "navigation.png").stat().st_size > 10_000
    res = runner.invoke(app, ["report", str(out)])  # the run's page: its facts, metrics and five figures
    assert res.exit_code == 0, res.output
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "<h1>Path following: test/pf</h1>" in page and page.count("<img") == 5
    assert "position_estimation_rms (xyz; m)" in page and "vehicle 2: depth at" in page
    ds = netcdf3.read(out / "timeseries.nc")
    eta, est = ds.variables["eta"].data, ds.variables["eta_est"].data
    assert est.shape == eta.shape and not np.array_equal(est, eta)
    text = (out / "metrics.csv").read_text(encoding="utf-8")
    assert "position_estimation_rms" in text and "nees_in_band_95" in text and "sensor_alarm_at" in text


def test_in_a_current_the_filters_model_must_know_it(tmp_path: Path, nav_raw: Callable[..., dict[str, Any]]) -> None:
    """In a 0.3 m/s cross current the model-aided filters that know it raise no alarm; in still water their
    prediction is off by the current, the sensor FDI excludes the attitude, gyro and DVL of a healthy vehicle and
    its filter diverges: a one-line error naming the vehicle, never a traceback (docs/navigation-6dof.md)."""
    common = {"current": [0.3, 90.0], "sensing6": {"fdi": {}}}
    known = run_path_following(build_path_scenario(nav_raw(**common), "known"))
    assert known.navigation is not None and not any(rec.alarms for rec in known.navigation)
    raw = nav_raw(**common, sensing_current="unknown")
    with pytest.raises(SimulationError, match=r"vehicle \d's navigation filter diverged at t = .* s \(sensors it had excluded"):
        run_path_following(build_path_scenario(raw, "unknown"))
    path = tmp_path / "unknown.toml"
    path.write_text(tomli_w.dumps(raw), encoding="utf-8")
    res = runner.invoke(app, ["path-follow", str(path), "--no-figures", "--out", str(tmp_path / "o")])
    assert res.exit_code != 0 and "diverged" in res.output and "Traceback" not in res.output


def test_the_bundled_survey_on_sensors_is_the_survey_with_sensors() -> None:
    from shoal.scenarios.path_section import load_path_scenario

    nav, plain = load_path_scenario("remus/survey-navigation"), load_path_scenario("remus/survey")
    assert nav.navigation is not None and nav.navigation.fdi is not None and plain.navigation is None
    (fault,) = nav.navigation.suite.faults
    assert (fault.agent, fault.sensor, fault.kind, fault.onset, fault.magnitude) == (2, "depth", "bias", 300.0, 0.5)
    assert nav.sensing_current == "known"
    mine = {k: v for k, v in nav.raw["path_following"].items() if k not in ("sensing6", "sensor_faults")}
    assert mine == plain.raw["path_following"]
    for table in ("graph", "network"):
        assert nav.raw[table] == plain.raw[table], table


def test_the_recording_carries_the_estimates_beside_the_truth(tmp_path: Path, nav_raw: Callable[..., dict[str, Any]]) -> None:
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "nav.toml"
    path.write_text(tomli_w.dumps(nav_raw(sensing6={}, t_final=10.0)), encoding="utf-8")
    out = tmp_path / "out"
    res = runner.invoke(app, ["path-follow", str(path), "--no-figures", "--mcap", "--out", str(out)])
    assert res.exit_code == 0, res.output
    v = netcdf3.read(out / "timeseries.nc").variables
    est, nu_est = v["eta_est"].data, v["nu_est"].data
    with (out / "recording.mcap").open("rb") as fh:
        msgs = list(make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    poses = [m for _, ch, _, m in msgs if ch.topic == "/shoal/test_pf/vehicle_2_estimate/pose"]
    twists = [m for _, ch, _, m in msgs if ch.topic == "/shoal/test_pf/vehicle_2_estimate/velocity"]
    assert len(poses) == est.shape[0] == len(twists)
    last = poses[-1].pose.position
    assert (last.x, last.y, last.z) == tuple(est[-1, 1, 0:3])
    assert twists[-1].twist.linear.x == nu_est[-1, 1, 0]
    frames = {tf.child_frame_id for _, ch, _, m in msgs if ch.topic == "/tf" for tf in m.transforms}
    assert {"vehicle_1/base_link_frd", "vehicle_1_estimate/base_link_frd"} <= frames
