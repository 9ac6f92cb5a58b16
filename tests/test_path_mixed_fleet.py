"""Issue 25, the rest: 3-D acoustic ranges, the MCAP recording and animation of path following, mixed fleets
with a surface leader and relay, and a weak-propeller vehicle kept in the formation at a lower speed."""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.network.channel import build_network
from shoal.network.params import LinkParams, NetworkParams

runner = CliRunner()


@pytest.fixture(scope="module")
def pf_raw(path_scenario_raw: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    """The raw scenarios of this module: the shared three-REMUS scenario with its path at 5 m depth."""
    return partial(path_scenario_raw, depth=5)


# ---------------------------------------------------------------- 3-D acoustic ranges
def _ramp_received(positions: np.ndarray) -> float:
    """Agent 1 hears agent 2, whose value is t: what agent 1 holds at t = 1 s (continuous, range delay only)."""
    params = NetworkParams(model="acoustic", default=LinkParams(sound_speed=1500.0))
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    net = build_network(params, (a, np.zeros(2)), 0.01, 1, max_distance=200.0)
    st = None
    for k in range(101):
        t = k * 0.01
        v = np.full((3, 1), t)
        if st is None:
            st = net.start(t, v, np.ones_like(v), positions)
        else:
            net.commit(st, t, v, np.ones_like(v), positions)
    assert st is not None
    sent, _, w = net.received(st, 1.0, np.full((3, 1), 1.0), positions)
    link = int(np.flatnonzero((net.receiver == 0) & (net.sender == 1))[0])
    assert w[link] > 0
    return float(sent[link, 0])


def test_a_vehicle_100_m_below_another_gets_the_delay_of_100_m() -> None:
    below = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 100.0], [0.0, 0.0, 0.0]])
    assert _ramp_received(below) == pytest.approx(1.0 - 100.0 / 1500.0, abs=1e-9)
    # horizontal positions (3-DOF runs): the same vehicles are at range 0
    assert _ramp_received(below[:, :2]) == pytest.approx(1.0, abs=1e-12)
    # 3-D: 60 m across and 80 m down is 100 m
    slant = np.array([[0.0, 0.0, 0.0], [60.0, 0.0, 80.0], [0.0, 0.0, 0.0]])
    assert _ramp_received(slant) == pytest.approx(1.0 - 100.0 / 1500.0, abs=1e-9)


# ---------------------------------------------------------------- MCAP recording and animation
def _zyx_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return rz @ ry @ rx


def _quat_matrix(q: Any) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_shoal_run_mcap_carries_the_full_pose_and_the_frames(tmp_path: Path, pf_raw: Callable[..., dict[str, Any]]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from shoal.io import netcdf3

    f = tmp_path / "pf.toml"
    f.write_text(tomli_w.dumps(pf_raw(t_final=30.0)))
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", str(f), "--out", str(out), "--no-figures", "--mcap", "--json"])
    assert res.exit_code == 0, res.output
    eta = netcdf3.read(out / "timeseries.nc").variables["eta"].data
    k, n = eta.shape[:2]
    with (out / "recording.mcap").open("rb") as fh:
        msgs = list(make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    topics: dict[str, list[Any]] = {}
    for _, channel, _, ros_msg in msgs:
        topics.setdefault(channel.topic, []).append(ros_msg)
    assert len(topics["/tf_static"]) == 1 and topics["/tf_static"][0].transforms[0].child_frame_id == "map_ned"
    assert len(topics["/tf"]) == k and len(msgs) == 1 + k + 2 * k * n
    poses = topics["/shoal/test_pf/vehicle_2/pose"]
    assert len(poses) == k
    for j in (0, k // 2, k - 1):  # the dive: pitch and roll are not zero
        q, p = poses[j].pose.orientation, poses[j].pose.position
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-12)
        assert np.allclose(_quat_matrix(q), _zyx_matrix(*eta[j, 1, 3:6]), atol=1e-12)
        assert (p.x, p.y, p.z) == tuple(eta[j, 1, 0:3])
        tf = topics["/tf"][j].transforms[1]
        assert tf.header.frame_id == "map_ned" and tf.child_frame_id == "vehicle_2/base_link_frd"
        assert tf.transform.translation.z == eta[j, 1, 2] and tf.transform.rotation.w == q.w
    assert np.max(np.abs(eta[:, :, 4])) > 0.01  # the pose carried a real pitch
    res = runner.invoke(app, ["animate", str(out)])
    assert res.exit_code == 0, res.output
    gif = out / "fleet.gif"
    assert gif.is_file() and gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    bad = runner.invoke(app, ["animate", str(out), "--out", str(tmp_path / "x.mp4")])
    assert bad.exit_code == 2 and ".gif" in bad.output


def test_euler_quaternion_is_the_yaw_quaternion_without_roll_and_pitch() -> None:
    from shoal.io.mcap_recording import _yaw_quaternion, euler_quaternion

    assert euler_quaternion(0.0, 0.0, 1.1) == pytest.approx(_yaw_quaternion(1.1))


# ---------------------------------------------------------------- mixed fleets: a surface leader and relay
_NET = {"model": "acoustic", "sound_speed": 1500.0, "delay": 0.2, "broadcast_period": 1.0, "hold": "extrapolate", "seed": 5}


@pytest.fixture(scope="module")
def mixed(pf_raw: Callable[..., dict[str, Any]]) -> Callable[..., Any]:
    """Run the mixed fleet: a surface leader (CyberShip II, ``surface`` changes its keys), ``relay`` if given."""
    from shoal.scenarios.path_section import build_path_scenario
    from shoal.study.path_following import run_path_following

    def _mixed(relay: dict[str, Any] | None = None, **surface: Any) -> Any:
        raw = pf_raw(t_final=120.0, network=_NET, surface={"vehicle": "cybership2", "initial_progress": 5.0, **surface})
        if relay is not None:
            raw["path_following"]["relay"] = relay
        return run_path_following(build_path_scenario(raw, "test"))

    return _mixed


def _coordination_rms(r: Any) -> float:
    from shoal.metrics.path_following import coordination_errors

    c = coordination_errors(r.progress, r.active)[r.t >= 40.0]
    return float(np.sqrt(np.mean(c**2)))


def test_a_surface_leader_leads_the_remus_formation_through_the_relay(mixed: Callable[..., Any]) -> None:
    r = mixed({"delay": 0.0, "loss": 0.0})
    sv = r.surface
    assert sv is not None
    assert np.array_equal(r.leader, sv["progress"])  # the leader's message is the surface vehicle's progress
    assert np.all(sv["eta"][:, 2:5] == 0.0)  # at the surface, level
    assert np.max(np.abs(sv["cross"])) < 0.5 and abs(sv["progress"][-1] - sv["timetable"][-1]) < 1.0
    spread = np.ptp(r.progress, axis=1)
    assert spread[0] == pytest.approx(20.0) and spread[-1] < 1.0
    assert np.max(np.abs(r.progress[-1] - r.leader[-1])) < 2.0
    # every REMUS link went through the relay: both hops carried packets, none lost
    assert r.network["relay_uplink_sent"] > 0 and r.network["relay_downlink_sent"] > 0
    assert r.network["relay_uplink_lost"] == 0.0 and r.network["relay_downlink_lost"] == 0.0


def test_the_remus_follow_the_measured_progress_not_the_timetable(mixed: Callable[..., Any]) -> None:
    r = mixed(max_force=2.8)  # CyberShip II's drag at 1.2 m/s: it cannot keep the timetable's 1.5 m/s
    sv = r.surface
    assert sv is not None
    assert sv["timetable"][-1] - sv["progress"][-1] > 30.0
    assert np.max(np.abs(r.progress[-1] - sv["progress"][-1])) < 12.0
    assert np.all(sv["timetable"][-1] - r.progress[-1] > 25.0)


def test_relay_loss_and_delay_raise_the_coordination_error(mixed: Callable[..., Any]) -> None:
    clean = mixed({"delay": 0.0, "loss": 0.0})
    lossy = mixed({"delay": 0.0, "loss": 0.5})
    late = mixed({"delay": 5.0, "loss": 0.0})
    assert _coordination_rms(lossy) > 2.0 * _coordination_rms(clean)
    assert _coordination_rms(late) > 2.0 * _coordination_rms(clean)
    for hop in ("uplink", "downlink"):  # the loss is drawn on each hop
        assert 0.4 < lossy.network[f"relay_{hop}_loss_fraction"] < 0.6
    # without a relay the REMUS hear each other directly; the relay with nothing added is close to that
    direct = mixed()
    assert "relay_uplink_sent" not in direct.network
    assert abs(_coordination_rms(direct) - _coordination_rms(clean)) < 0.2


def test_the_bundled_relay_survey_loads() -> None:
    from shoal.scenarios.path_section import load_path_scenario

    sc = load_path_scenario("remus/survey-relay")
    assert sc.surface is not None and sc.surface.vehicle.name == "cybership2" and sc.n == 4
    assert sc.relay is not None and sc.relay.edges == ((0, 1), (1, 2), (2, 3))


def test_the_recording_and_outputs_carry_the_surface_leader(tmp_path: Path, mixed: Callable[..., Any]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from shoal.io import netcdf3
    from shoal.study.path_outputs import animate_path_run, write_path_outputs

    r = mixed({"delay": 0.5})
    write_path_outputs(r, tmp_path, figures=False, mcap=True)
    ds = netcdf3.read(tmp_path / "timeseries.nc")
    assert ds.variables["surface_eta"].data.shape == (r.t.size, 6)
    with (tmp_path / "recording.mcap").open("rb") as fh:
        topics = [c.topic for _, c, _, _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert topics.count("/shoal/test_pf/surface/pose") == r.t.size
    assert animate_path_run(tmp_path, max_frames=5).is_file()


SURFACE_BAD = [
    ({"surface": {"vehicle": "dinghy"}}, "path_following.surface.vehicle"),
    ({"surface": {"vehicle": "cybership2", "lookahead": 0.0}}, "path_following.surface.lookahead"),
    ({"surface": {"vehicle": "cybership2", "max_force": -1.0}}, "path_following.surface.max_force"),
    ({"surface": {"vehicle": "cybership2", "wheels": 4}}, "path_following.surface.wheels"),
    ({"surface": {"vehicle": "cybership2"}, "scheme": "decentralized"}, "path_following.scheme"),
    ({"relay": {"delay": 0.5}}, "path_following.relay"),
    ({"surface": {"vehicle": "cybership2"}, "relay": {"edges": [[1, 1]]}}, "path_following.relay.edges[0]"),
    ({"surface": {"vehicle": "cybership2"}, "relay": {"edges": [[1, 7]]}}, "path_following.relay.edges[0]"),
    ({"surface": {"vehicle": "cybership2"}, "relay": {"loss": 1.0}}, "path_following.relay.loss"),
    ({"surface": {"vehicle": "cybership2"}, "relay": {"delay": -1.0}}, "path_following.relay.delay"),
    (
        {"surface": {"vehicle": "cybership2"}, "path": {"waypoints": [[0, 0, 5], [0, 0, 30], [100, 0, 30]]}},
        "path_following.surface.vehicle",
    ),
]


@pytest.mark.parametrize(("change", "key"), SURFACE_BAD)
def test_bad_mixed_fleet_input_names_the_key(
    change: dict[str, Any],
    key: str,
    tmp_path: Path,
    pf_raw: Callable[..., dict[str, Any]],
    refuses_path_input: Callable[..., None],
) -> None:
    refuses_path_input(pf_raw(**change), key, tmp_path, command="run")


# ---------------------------------------------------------------- a weak propeller kept at a lower fleet speed
def test_a_weak_propeller_is_kept_in_the_formation_at_a_lower_fleet_speed(pf_raw: Callable[..., dict[str, Any]]) -> None:
    from shoal.scenarios.path_section import build_path_scenario
    from shoal.study.path_following import run_path_following

    fault = {"vehicle": 2, "actuator": "propeller", "kind": "loe", "onset": 70.0, "severity": 0.75}

    def run(**ftc: Any) -> Any:
        raw = pf_raw(t_final=260.0, fdi={"arm_time": 40.0}, faults=[fault], ftc=ftc)
        return run_path_following(build_path_scenario(raw, "test"))

    # what the faulty vehicle can reach: its top speed at full shaft speed, measured alone (no FDI, no coordination)
    top = pf_raw(
        t_final=150.0,
        speed=2.4,
        fdi={"model": "none"},
        faults=[{**fault, "onset": 0.0}],
        graph={"edges": [], "pinned": [1, 2, 3]},
    )
    top["path_following"]["coordination"] = {"gain": 0.2, "speed_max": 3.0}
    alone = run_path_following(build_path_scenario(top, "test"))
    assert alone.actual[-1, 1, 2] == pytest.approx(1525.0) and alone.nu[-1, 1, 0] < alone.nu[-1, 0, 0] - 0.5
    kept = run(propeller="slow_down")
    assert kept.isolated == ("", "propeller", "") and kept.active.all()
    assert kept.nominal == pytest.approx(0.9 * alone.nu[-1, 1, 0], abs=0.05)  # speed_margin 0.9
    late = kept.t >= 220.0
    assert np.max(np.ptp(kept.progress[late], axis=1)) < 2.0  # the three keep abreast
    leader_rate = np.diff(kept.leader[late]) / np.diff(kept.t[late])
    assert np.allclose(leader_rate, kept.nominal, atol=0.01)
    dropped = run()  # the default drops it
    assert dropped.nominal == 1.5 and not dropped.active[-1, 1]
    too_slow = run(propeller="slow_down", speed_margin=0.3)  # 0.38 m/s is under speed_min: it drops out
    assert not too_slow.active[-1, 1] and too_slow.nominal == 1.5
