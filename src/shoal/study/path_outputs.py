"""Outputs of a path-following run: ``timeseries.nc``, ``metrics.csv``, ``summary.json`` and figures.

``metrics.csv`` has the columns of ``shoal run``'s (``case, scheme, agent, dof, metric, value,
unit``); ``agent`` is the vehicle (1-based) or ``fleet``; the metrics (taken from
``metrics_from`` on, and only while a vehicle is in the formation):

- ``cross_track_rms``, ``cross_track_max`` (dof ``y_e``, m): the guidance's cross-track error on
  the vehicle's own path copy (at the true position, also where the vehicle navigates on its sensors);
- ``depth_error_rms``, ``depth_error_max`` (dof ``z``, m): depth minus the path's depth;
- ``coordination_rms``, ``coordination_max`` (dof ``s``, m): the along-track coordination error
  ``s_i - mean_j s_j`` over the vehicles in the formation; for ``fleet``, the spread
  ``max_i s_i - min_i s_i``;
- ``leader_progress_error_rms`` (dof ``s``, m): ``s_i - s_0`` (the timetable);
- ``saturation_fraction`` (dof ``rudder``, ``stern_plane``, ``propeller``): the fraction of the
  steps each command was at its limit (the whole run);
- ``isolated_at`` (dof the actuator isolated, s) and ``detection_delay`` (s after the fault's onset);
- with ``[path_following.sensing6]`` (every step from ``metrics_from`` on, in or out of the
  formation): ``position_estimation_rms`` (dof ``xyz``, m: the 3-D position error of the vehicle's
  navigation), ``heading_estimation_rms`` (dof ``psi``, deg), ``nees_in_band_95`` (dof ``all``:
  the share of steps whose 16-state NEES lies in the two-sided 95 % chi-square band) and
  ``sensor_alarm_at`` (dof the sensor, s) for each alarm of its sensor FDI; ``fleet`` has the
  position error over every vehicle.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shoal.io import netcdf3
from shoal.io.atomic import atomic_write_bytes, atomic_write_text
from shoal.metrics.path_following import coordination_errors
from shoal.report.path_report import is_path_run_dir
from shoal.study.path_following import PathFollowingResult

__all__ = ["animate_path_run", "is_path_run_dir", "metric_rows", "summary", "timeseries_bytes", "write_path_outputs"]

ACTUATORS = ("rudder", "stern_plane", "propeller")
DOF6 = ("x", "y", "z", "phi", "theta", "psi")
NU6 = ("u", "v", "w", "p", "q", "r")


def _masked(r: PathFollowingResult) -> np.ndarray:
    return r.active & (r.t[:, None] >= r.scenario.metrics_from)


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _max(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else float("nan")


def metric_rows(r: PathFollowingResult) -> list[dict[str, Any]]:
    """The rows of ``metrics.csv`` (see the module's description)."""
    sc, m = r.scenario, _masked(r)
    coord = coordination_errors(r.progress, r.active)
    lead = r.progress - r.leader[:, None]
    rows: list[dict[str, Any]] = []

    def add(agent: str, dof: str, metric: str, value: float, unit: str) -> None:
        rows.append({"case": "", "scheme": sc.scheme, "agent": agent, "dof": dof, "metric": metric, "value": value, "unit": unit})

    for i in range(sc.n):
        a, k = str(i + 1), m[:, i]
        add(a, "y_e", "cross_track_rms", _rms(r.cross[k, i]), "m")
        add(a, "y_e", "cross_track_max", _max(r.cross[k, i]), "m")
        add(a, "z", "depth_error_rms", _rms(r.depth_error[k, i]), "m")
        add(a, "z", "depth_error_max", _max(r.depth_error[k, i]), "m")
        add(a, "s", "coordination_rms", _rms(coord[k, i]), "m")
        add(a, "s", "coordination_max", _max(coord[k, i]), "m")
        add(a, "s", "leader_progress_error_rms", _rms(lead[k, i]), "m")
        for j, name in enumerate(ACTUATORS):
            add(a, name, "saturation_fraction", float(r.saturation[i, j]), "1")
        if r.isolated[i]:
            add(a, r.isolated[i], "isolated_at", float(r.isolated_at[i]), "s")
            onset = [f.onset for f in sc.faults if f.vehicle == i]
            if onset:
                add(a, r.isolated[i], "detection_delay", float(r.isolated_at[i] - onset[0]), "s")
    k = np.asarray(m.any(axis=1), dtype=bool)
    spread = np.array([np.ptp(r.progress[j, r.active[j]]) if r.active[j].any() else np.nan for j in range(r.t.size)])
    for key, fn in (("cross_track_rms", _rms), ("cross_track_max", _max)):
        add("fleet", "y_e", key, fn(r.cross[m]), "m")
    add("fleet", "z", "depth_error_rms", _rms(r.depth_error[m]), "m")
    add("fleet", "z", "depth_error_max", _max(r.depth_error[m]), "m")
    add("fleet", "s", "coordination_rms", _rms(coord[m]), "m")
    add("fleet", "s", "coordination_max", _max(coord[m]), "m")
    add("fleet", "s", "spread_max", _max(spread[k]), "m")
    add("fleet", "s", "spread_final", float(spread[-1]), "m")
    _navigation_rows(r, add)
    if r.surface is not None:  # the surface leader of a mixed fleet: on its track, and on time
        k = r.t >= sc.metrics_from
        add("surface", "y_e", "cross_track_rms", _rms(r.surface["cross"][k]), "m")
        add("surface", "y_e", "cross_track_max", _max(r.surface["cross"][k]), "m")
        add("surface", "s", "timetable_error_rms", _rms((r.surface["progress"] - r.surface["timetable"])[k]), "m")
    return rows


def _navigation_rows(r: PathFollowingResult, add: Callable[[str, str, str, float, str], None]) -> None:
    """The navigation's rows of ``metrics.csv`` (none where the vehicles use the true state)."""
    if r.navigation is None:
        return
    sc = r.scenario
    every: list[np.ndarray] = []
    for i, rec in enumerate(r.navigation):
        a = str(i + 1)
        k0 = min(int(np.ceil(sc.metrics_from / sc.dt - 1e-9)), rec.x.shape[0] - 1)
        err = rec.error()[k0:]
        pos = np.linalg.norm(err[:, 0:3], axis=1)
        every.append(pos)
        add(a, "xyz", "position_estimation_rms", _rms(pos), "m")
        add(a, "psi", "heading_estimation_rms", float(np.degrees(_rms(err[:, 5]))), "deg")
        add(a, "all", "nees_in_band_95", rec.nees_in_band(0.95, start=max(k0, 1)), "1")
        for sensor, (t_alarm, _) in rec.alarms.items():
            add(a, sensor, "sensor_alarm_at", float(t_alarm), "s")
    add("fleet", "xyz", "position_estimation_rms", _rms(np.concatenate(every)), "m")


def _navigation_summary(r: PathFollowingResult, rows: dict[tuple[str, str], float]) -> dict[str, Any] | None:
    """The navigation's part of ``summary.json`` (``None`` where the vehicles use the true state)."""
    if r.navigation is None:
        return None
    alarms = {str(i + 1): {s: a[0] for s, a in rec.alarms.items()} for i, rec in enumerate(r.navigation) if rec.alarms}
    excluded = {str(i + 1): list(rec.excluded) for i, rec in enumerate(r.navigation) if rec.excluded}
    return {"position_estimation_rms": rows[("fleet", "position_estimation_rms")], "sensor_alarms": alarms, "excluded": excluded}


def summary(r: PathFollowingResult) -> dict[str, Any]:
    """What the run did, in a few numbers (``summary.json`` and the CLI's table)."""
    sc = r.scenario
    rows = {(row["agent"], row["metric"]): row["value"] for row in metric_rows(r)}
    return {
        "scenario": sc.name,
        "scheme": sc.scheme,
        "vehicles": sc.n,
        "t_final": float(r.t[-1]),
        "steps": r.steps,
        "vehicle_steps_per_s": sc.n * (r.steps + 1) / r.wall_s if r.wall_s > 0 else float("nan"),
        "in_formation_at_end": [int(i) + 1 for i in np.flatnonzero(r.active[-1])],
        "isolated": {str(i + 1): {"actuator": a, "t": float(r.isolated_at[i])} for i, a in enumerate(r.isolated) if a},
        "cross_track_max": rows[("fleet", "cross_track_max")],
        "depth_error_max": rows[("fleet", "depth_error_max")],
        "coordination_max": rows[("fleet", "coordination_max")],
        "spread_final": rows[("fleet", "spread_final")],
        "network": r.network,
        "surface": None if sc.surface is None else sc.surface.vehicle.name,
        "nominal_speed": r.nominal,
        "navigation": _navigation_summary(r, rows),
    }


def timeseries_bytes(r: PathFollowingResult) -> bytes:
    """``timeseries.nc``: the full pose and velocity, commands, actual actuators, saturation, references, errors."""
    sc = r.scenario
    v = netcdf3.Variable
    tv, tva, tvd = ("time", "vehicle"), ("time", "vehicle", "actuator"), ("time", "vehicle", "dof")
    var: dict[str, netcdf3.Variable] = {
        "time": v(("time",), r.t, {"units": "s", "long_name": "time"}),
        "vehicle": v(("vehicle",), np.arange(1, sc.n + 1), {"long_name": "vehicle id (1-based)"}),
        "vehicle_name": v(("vehicle",), np.array([x.name for x in sc.vehicles]), {"long_name": "6-DOF catalog vehicle"}),
        "dof": v(("dof",), np.array(DOF6), {"long_name": "pose component (m, m, m, rad, rad, rad; NED, z down)"}),
        "actuator": v(("actuator",), np.array(ACTUATORS), {"long_name": "actuator (rad, rad, rpm)"}),
        "eta": v(tvd, r.eta, {"long_name": "pose x, y, z, phi, theta, psi (NED, Euler angles)"}),
        "nu": v(tvd, r.nu, {"long_name": "body velocity u, v, w, p, q, r (m/s, rad/s)"}),
        "command": v(tva, r.command, {"long_name": "actuator commands: rudder (rad), stern plane (rad), propeller (rpm)"}),
        "actual": v(tva, r.actual, {"long_name": "actuator states after faults"}),
        "saturated": v(tva, r.saturated.astype(np.int64), {"long_name": "1 where the command is at its limit"}),
        "speed_ref": v(tv, r.speed_ref, {"units": "m/s", "long_name": "surge-speed reference of the coordination"}),
        "progress": v(tv, r.progress, {"units": "m", "long_name": "path variable s_i (progress along the own path copy)"}),
        "target": v(tv, r.target, {"units": "m", "long_name": "virtual target gamma_i (semi_desired)"}),
        "cross_track": v(tv, r.cross, {"units": "m", "long_name": "cross-track error y_e (positive right of the leg)"}),
        "depth_error": v(tv, r.depth_error, {"units": "m", "long_name": "depth minus the path's depth"}),
        "psi_d": v(tv, r.psi_d, {"units": "rad", "long_name": "heading reference of the guidance"}),
        "z_d": v(tv, r.z_d, {"units": "m", "long_name": "depth reference of the guidance"}),
        "leader_progress": v(("time",), r.leader, {"units": "m", "long_name": "virtual leader's progress s_0"}),
        "in_formation": v(tv, r.active.astype(np.int64), {"long_name": "1 while the vehicle is in the formation"}),
        "coordination_error": v(tv, coordination_errors(r.progress, r.active), {"units": "m", "long_name": "s_i - mean s"}),
    }
    if r.eta_est is not None and r.nu_est is not None:
        var["eta_est"] = v(tvd, r.eta_est, {"long_name": "pose the vehicle's navigation estimated (what it flew on)"})
        var["nu_est"] = v(tvd, r.nu_est, {"long_name": "body velocity the vehicle's navigation estimated"})
    if r.surface is not None:
        sv = r.surface
        var |= {
            "surface_eta": v(("time", "dof"), sv["eta"], {"long_name": "surface leader pose (z, phi, theta = 0)"}),
            "surface_nu": v(("time", "dof"), sv["nu"], {"long_name": "surface leader velocity (w, p, q = 0)"}),
            "surface_progress": v(("time",), sv["progress"], {"units": "m", "long_name": "surface leader's progress"}),
            "surface_cross_track": v(("time",), sv["cross"], {"units": "m", "long_name": "surface leader's cross-track"}),
            "surface_speed_ref": v(("time",), sv["speed_ref"], {"units": "m/s", "long_name": "surface leader's speed ref"}),
            "timetable": v(("time",), sv["timetable"], {"units": "m", "long_name": "nominal progress U_0 t"}),
        }
    enc = netcdf3.encode(var)
    attrs = {"scenario": sc.name, "scheme": sc.scheme, "kind": "path_following", "source": sc.source}
    return netcdf3.to_bytes(netcdf3.dims_of(enc, ("time", "vehicle")), enc, attrs)


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["case", "scheme", "agent", "dof", "metric", "value", "unit"], lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({**row, "value": repr(float(row["value"]))})
    return buf.getvalue()


def write_path_outputs(r: PathFollowingResult, out: Path, *, figures: bool = True, mcap: bool = False) -> list[Path]:
    """Write the run's files in ``out`` (created if needed); the paths written.

    With ``mcap``, also ``recording.mcap``: every vehicle's full 6-DOF pose and body velocity with
    the frames a ROS 2 viewer needs (:func:`shoal.io.mcap_recording.write_pose6_mcap`); vehicles on their
    own sensors add their estimates as frames ``vehicle_<i>_estimate``.
    """
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "timeseries.nc", out / "metrics.csv", out / "summary.json"]
    atomic_write_bytes(written[0], timeseries_bytes(r))
    atomic_write_text(written[1], _csv(metric_rows(r)))
    atomic_write_text(written[2], json.dumps(summary(r), indent=2, default=float) + "\n")
    if mcap:
        from shoal.io.mcap_recording import write_pose6_mcap

        eta, nu, names = r.eta, r.nu, [f"vehicle_{i + 1}" for i in range(r.scenario.n)]
        if r.surface is not None:  # the surface leader rides along as one more frame
            eta = np.concatenate([eta, r.surface["eta"][:, None]], axis=1)
            nu = np.concatenate([nu, r.surface["nu"][:, None]], axis=1)
            names.append("surface")
        if r.eta_est is not None and r.nu_est is not None:  # what each vehicle believed, beside where it was
            eta, nu = np.concatenate([eta, r.eta_est], axis=1), np.concatenate([nu, r.nu_est], axis=1)
            names += [f"vehicle_{i + 1}_estimate" for i in range(r.scenario.n)]
        written.append(write_pose6_mcap(out / "recording.mcap", r.scenario.name, r.t, eta, nu, names=names))
    if figures:
        from shoal.plots.path_figures import path_figures

        written += path_figures(_figure_data(r), out / "figures")
    return written


def animate_path_run(run_dir: Path, out: Path | None = None, *, fps: int = 15, max_frames: int = 120) -> Path:
    """``fleet.gif`` of a path-following run directory (``shoal animate``): plan with hulls and trails, depth."""
    from shoal.plots.path_figures import path_animation

    ds = netcdf3.read(Path(run_dir) / "timeseries.nc")
    v = ds.variables
    eta, active = np.asarray(v["eta"].data, dtype=float), np.asarray(v["in_formation"].data) > 0
    if "surface_eta" in v:  # a mixed fleet: the surface leader is drawn last
        eta = np.concatenate([eta, np.asarray(v["surface_eta"].data, dtype=float)[:, None]], axis=1)
        active = np.concatenate([active, np.ones((active.shape[0], 1), dtype=bool)], axis=1)
    data = {
        "title": str(ds.attrs.get("scenario", "")),
        "t": np.asarray(v["time"].data, dtype=float),
        "eta": eta,
        "active": active,
        "labels": [f"vehicle {i + 1}" for i in range(v["eta"].data.shape[1])] + (["surface"] if "surface_eta" in v else []),
    }
    return path_animation(data, out if out is not None else Path(run_dir) / "fleet.gif", fps=fps, max_frames=max_frames)


def _figure_data(r: PathFollowingResult) -> dict[str, Any]:
    sc = r.scenario
    return {
        "title": sc.name,
        "t": r.t,
        "eta": r.eta,
        "command": r.command,
        "actual": r.actual,
        "waypoints": sc.waypoints,
        "offsets": sc.offsets,
        "progress": r.progress,
        "leader": r.leader,
        "active": r.active,
        "speed_ref": r.speed_ref,
        "cross": r.cross,
        "depth_error": r.depth_error,
        "coordination": coordination_errors(r.progress, r.active),
        "limits": (
            sc.autopilot.heading.rudder_limit_deg,
            sc.autopilot.depth.stern_limit_deg,
            sc.autopilot.speed.rpm_limit,
        ),
        "isolated_at": r.isolated_at,
        "surface_eta": None if r.surface is None else r.surface["eta"],
        "nav": _navigation_figure_data(r),
    }


def _navigation_figure_data(r: PathFollowingResult) -> dict[str, Any] | None:
    """The navigation records of every vehicle as stacked arrays (every step), for ``navigation.png``."""
    if r.navigation is None:
        return None
    from shoal.math import chi2

    recs = r.navigation
    k = recs[0].x.shape[0]
    return {
        "t": np.arange(k) * r.scenario.dt,
        "error": np.stack([rec.error() for rec in recs], axis=1),
        "std": np.stack([rec.std for rec in recs], axis=1),
        "nees": np.stack([rec.nees for rec in recs], axis=1),
        "band": chi2.band(0.95, recs[0].x.shape[1]),
        "alarms": [[a[0] for a in rec.alarms.values()] for rec in recs],
    }
