"""The MCAP recording read back with the standard ROS 2 MCAP reader and checked against timeseries.nc."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from shoal.io.mcap_recording import ros_name, write_mcap
from shoal.io.outputs import write_timeseries
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.study.runner import all_runs, run_built

pytest.importorskip("mcap_ros2")


def test_recording_matches_the_time_series(tmp_path: Path) -> None:
    import xarray as xr

    raw = dict(load_scenario("thesis/3.7.2").raw)
    raw["simulation"] = {**raw.get("simulation", {}), "t_final": 2.0, "record_every": 10}
    raw["metrics"] = {**raw.get("metrics", {}), "steady_window": 0.5}
    outcomes = [run_built(r) for r in all_runs(load_raw(raw, "short"))[:2]]
    write_timeseries(tmp_path / "timeseries.nc", outcomes)
    path = write_mcap(tmp_path / "run.mcap", outcomes)
    poses: dict[str, list[tuple[int, float, float, float]]] = {}
    thrust: dict[str, list[float]] = {}
    tf = []
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as fh:
        decoded = list(make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    for _, channel, message, msg in decoded:
        topic = channel.topic
        if topic.endswith("/pose"):
            p = msg.pose
            psi = 2.0 * math.atan2(p.orientation.z, p.orientation.w)
            poses.setdefault(topic, []).append((message.log_time, p.position.x, p.position.y, psi))
        elif topic.endswith("/thrust"):
            thrust.setdefault(topic, []).append(msg.wrench.force.x)
        elif topic == "/tf_static":
            tf.append(msg.transforms[0].child_frame_id)
    assert tf == ["map_ned"]
    with xr.open_dataset(tmp_path / "timeseries.nc") as ds:
        for run, o in enumerate(outcomes):
            eta = ds["eta"].isel(run=run).values
            t = ds["time"].values
            ok = np.isfinite(eta[:, 0, 0])
            base = "/shoal/" + ros_name(o.label)
            for i in range(o.result.n_agents):
                rec = np.asarray(poses[f"{base}/agent_{i + 1}/pose"])
                assert rec.shape[0] == ok.sum()
                np.testing.assert_allclose(rec[:, 0] * 1e-9, t[ok], atol=1e-9)
                np.testing.assert_allclose(rec[:, 1], eta[ok, i, 0], rtol=0, atol=0)
                np.testing.assert_allclose(rec[:, 2], eta[ok, i, 1], rtol=0, atol=0)
                wrapped = np.angle(np.exp(1j * (rec[:, 3] - eta[ok, i, 2])))
                np.testing.assert_allclose(wrapped, 0.0, atol=1e-12)
                np.testing.assert_allclose(thrust[f"{base}/agent_{i + 1}/thrust"], ds["tau"].isel(run=run).values[ok, i, 0])
