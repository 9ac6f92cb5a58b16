"""Long-format tables of metrics (the ``metrics.csv`` layout), their units, and the team summary."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shoal.io.fdi_table import FDI_UNITS
from shoal.io.outcome import RunOutcome
from shoal.metrics.definitions import team_rms
from shoal.models.navigation import wrap
from shoal.sim.result import DOF_EARTH, UNITS_EARTH

METRICS_COLUMNS = ("case", "scheme", "agent", "dof", "metric", "value", "unit")
#: The columns of ``runs.csv`` (and of ``runs`` in ``shoal run --json``): times in s, ``engine`` the engine that
#: ran the simulation and ``engine_reason`` why (from the run's metadata; empty where it says nothing).
RUNS_COLUMNS = ("case", "scheme", "label", "status", "t_diverged_s", "message", "wall_s", "engine", "engine_reason")
#: The columns of ``network.csv``: the packet counts of each run over a packetised network (totals over its links).
NETWORK_COLUMNS = (
    "case",
    "scheme",
    "label",
    "link",
    "from_agent",
    "to_agent",
    "packets_sent",
    "packets_delivered",
    "packets_lost",
    "loss_fraction",
    "mean_latency_s",
    "max_latency_s",
    "mean_data_age_s",
    "max_data_age_s",
)
#: The run metadata key of each ``network.csv`` column (what the network code records).
NETWORK_METADATA = {
    "packets_sent": "network_packets_sent",
    "packets_delivered": "network_packets_delivered",
    "packets_lost": "network_packets_lost",
    "mean_latency_s": "network_mean_latency_s",
    "mean_data_age_s": "network_mean_data_age_s",
}

#: The symbol of each control-effort signal (``metrics.effort_signal``): what "control effort" measures.
EFFORT_SYMBOLS = {"tau_body": "tau", "tau_earth": "tau_eta", "u": "u"}
#: Units of each control-effort signal per dof (x/surge, y/sway, psi/yaw).
EFFORT_UNITS = {"tau_body": ("N", "N", "N m"), "tau_earth": ("N", "N", "N m"), "u": ("m/s^2", "m/s^2", "rad/s^2")}
TIME_METRICS = ("settling_time", "recovery_time")
EFFORT_METRICS = ("max_abs_control_effort", "max_abs_control_effort_after_fault")

#: The dof groups of the team summary: position (x, y; m) and heading (psi; rad) are never pooled.
DOF_GROUPS = (("position", (0, 1)), ("heading", (2,)))


#: The dof group (as the ``dofs`` column names it: ``"x, y"`` or ``"psi"``) of each dof name, earth or body frame.
DOF_GROUP_OF = {
    name: ", ".join(DOF_EARTH[i] for i in dofs)
    for _, dofs in DOF_GROUPS
    for d in dofs
    for name in (DOF_EARTH[d], ("surge", "sway", "yaw")[d])
}


#: The unit of each metric of a path-following run's ``metrics.csv`` (its dofs are ``y_e``, ``z``, ``s``, the actuators,
#: not the formation's x, y, psi: :func:`group_unit` reads these for them).
PATH_METRIC_UNITS = {
    **dict.fromkeys(("cross_track_rms", "cross_track_max", "depth_error_rms", "depth_error_max", "coordination_rms"), "m"),
    **dict.fromkeys(("coordination_max", "leader_progress_error_rms", "spread_max", "spread_final"), "m"),
    **dict.fromkeys(("timetable_error_rms", "position_estimation_rms"), "m"),
    **dict.fromkeys(("isolated_at", "detection_delay", "sensor_alarm_at"), "s"),
    **dict.fromkeys(("saturation_fraction", "nees_in_band_95"), "1"),
    "heading_estimation_rms": "deg",
}
PATH_METRIC_UNITS |= {f"surface_{m}": PATH_METRIC_UNITS[m] for m in ("cross_track_rms", "cross_track_max", "timetable_error_rms")}


def effort_signal_of(raw: dict[str, Any] | None) -> str:
    """The ``[metrics] effort_signal`` of a raw scenario mapping (default ``tau_body``)."""
    metrics = (raw or {}).get("metrics")
    signal = metrics.get("effort_signal") if isinstance(metrics, dict) else None
    return str(signal) if signal else "tau_body"


def group_unit(metric: str, group: str, effort_signal: str = "tau_body") -> str:
    """The unit of ``metric`` over the dof group ``group`` (``"x, y"`` or ``"psi"``): one unit, never mixed.

    Examples
    --------
    >>> group_unit("max_error", "x, y"), group_unit("max_error", "psi"), group_unit("settling_time", "psi")
    ('m', 'rad', 's')
    """
    name = group.split(",")[0].strip()
    if metric in PATH_METRIC_UNITS or name not in DOF_EARTH:  # a path-following run's metrics and dofs (y_e, z, s, ...)
        return PATH_METRIC_UNITS.get(metric, "")
    return metric_unit(metric, DOF_EARTH.index(name), effort_signal)


def metric_unit(metric: str, dof: int, effort_signal: str = "tau_body") -> str:
    """The unit of ``metric`` for dof index ``dof`` (0 x, 1 y, 2 psi).

    Examples
    --------
    >>> metric_unit("max_error", 2), metric_unit("settling_time", 0), metric_unit("max_abs_control_effort", 0, "u")
    ('rad', 's', 'm/s^2')
    """
    if metric in TIME_METRICS:
        return "s"
    if metric in FDI_UNITS:
        return FDI_UNITS[metric]
    if metric in EFFORT_METRICS:
        return EFFORT_UNITS.get(effort_signal, ("", "", ""))[dof]
    return UNITS_EARTH[dof]


def metric_label(metric: str, effort_signal: str = "tau_body") -> str:
    """A short human-readable name of ``metric``; the control effort names its signal (``max |u|``).

    Examples
    --------
    >>> metric_label("max_abs_control_effort", "tau_earth"), metric_label("recovery_time")
    ('max |tau_eta|', 'recovery time')
    """
    symbol = EFFORT_SYMBOLS.get(effort_signal, "control effort")
    labels = {
        "settling_time": "settling time",
        "steady_state_error": "steady-state error",
        "max_error": "max error",
        "max_abs_control_effort": f"max |{symbol}|",
        "max_error_after_fault": "max error after fault",
        "recovery_time": "recovery time",
        "max_abs_control_effort_after_fault": f"max |{symbol}| after fault",
    }
    return labels.get(metric, metric.replace("_", " "))


def metrics_rows(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """Rows ``case, scheme, agent, dof, metric, value, unit``.

    ``agent`` is 1-based, or ``team`` for the RMS over agents of each dof (as
    the thesis' team-level tables; NaN entries, e.g. an error that never
    settles, are left out of the RMS).  ``unit`` is the value's unit (the
    control effort's follows ``metrics.effort_signal``).  Diverged runs
    contribute no rows: their status is in ``runs.csv``.  Runs with sensors add the
    navigation rows of :func:`navigation_rows`.
    """
    rows: list[dict[str, Any]] = []
    for o in outcomes:
        if not o.ok:
            continue
        signal = o.metric_spec.effort_signal
        for metric, values in o.metrics.items():
            n = values.shape[0]
            units = [metric_unit(metric, d, signal) for d in range(len(DOF_EARTH))]
            for a in range(n):
                for d, dof in enumerate(DOF_EARTH):
                    rows.append(
                        {
                            "case": o.case,
                            "scheme": o.scheme,
                            "agent": str(a + 1),
                            "dof": dof,
                            "metric": metric,
                            "value": float(values[a, d]),
                            "unit": units[d],
                        }
                    )
            team = team_rms(values, axis=0)
            for d, dof in enumerate(DOF_EARTH):
                rows.append(
                    {
                        "case": o.case,
                        "scheme": o.scheme,
                        "agent": "team",
                        "dof": dof,
                        "metric": metric,
                        "value": float(team[d]),
                        "unit": units[d],
                    }
                )
        rows += navigation_rows(o)
    return rows


#: The navigation metrics of a run with sensors: the RMS estimation error of the pose (dof x, y, psi; m, m, rad) and
#: the share of samples whose NEES lies in the two-sided 95 % chi-square band (dof ``all``: every estimated state).
NAVIGATION_METRICS = ("rms_estimation_error", "nees_in_band_95")


def navigation_rows(o: RunOutcome) -> list[dict[str, Any]]:
    """The navigation rows of one run (none without a recorded estimate): per agent and ``team`` (RMS over agents of the
    error; mean of the NEES share), on the recorded samples as :func:`shoal.sensing.consistency.rms_estimation_error` and
    :func:`~shoal.sensing.consistency.nees_consistency` compute them (from the result alone: the outputs import no block)."""
    nav = getattr(o.result, "navigation", None)
    if nav is None:
        return []
    d = o.result.eta.shape[-1]
    e = nav["mean"][1:, :, :d] - o.result.eta[1:]
    e[..., 2] = wrap(e[..., 2])
    err = np.sqrt(np.mean(e**2, axis=0))[:, : len(DOF_EARTH)]
    dim = int((nav["std"][-1] > 0.0).sum(axis=-1).max())
    from shoal.math import chi2  # scipy.stats.chi2's numbers without importing scipy.stats (~0.6 s)

    lo, hi = chi2.ppf([0.025, 0.975], dim)
    nees = nav["nees"][1:]
    share = np.mean((nees >= lo) & (nees <= hi), axis=0)
    base = {"case": o.case, "scheme": o.scheme}
    rows: list[dict[str, Any]] = []
    team = team_rms(err, axis=0)
    for a, vals in [*[(str(i + 1), err[i]) for i in range(err.shape[0])], ("team", team)]:
        for k, dof in enumerate(DOF_EARTH):
            rows.append({**base, "agent": a, "dof": dof, "metric": NAVIGATION_METRICS[0], "value": float(vals[k]),
                         "unit": UNITS_EARTH[k]})  # fmt: skip
    for a, v in [*[(str(i + 1), share[i]) for i in range(share.shape[0])], ("team", float(np.mean(share)))]:
        rows.append({**base, "agent": a, "dof": "all", "metric": NAVIGATION_METRICS[1], "value": float(v), "unit": "1"})
    return rows


def run_rows(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """One row per run (``RUNS_COLUMNS``): status, divergence time (s), wall time (s), engine.

    Times are numbers (``None`` when the run did not diverge), so ``--json``
    gives numbers and ``runs.csv`` an empty cell.
    """
    return [
        {
            "case": o.case,
            "scheme": o.scheme,
            "label": o.label,
            "status": o.result.status,
            "t_diverged_s": None if o.result.t_diverged is None else float(o.result.t_diverged),
            "message": o.result.message,
            "wall_s": round(float(o.elapsed), 3),
            "engine": str(o.result.metadata.get("engine", "")),
            "engine_reason": str(o.result.metadata.get("engine_reason", "")),
        }
        for o in outcomes
    ]


def network_rows(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """Rows of ``network.csv`` (``NETWORK_COLUMNS``) for every run that exchanged packets; empty without a
    packetised network.

    Per run, a row ``link = "all"`` with the totals over the links of its first exchanged channel,
    then one row per link ``"j->i"`` (``from_agent`` j to ``to_agent`` i, 0 the leader), as the
    network records them in the run's metadata (``network_packets_sent``, ``network_link_sent``, ...);
    ``loss_fraction`` is lost / sent; a latency is NaN where nothing was delivered; the data age is
    that of what the receiver held at the step times (what its controller used), mean and largest.
    """
    rows = []
    for o in outcomes:
        meta = o.result.metadata
        if NETWORK_METADATA["packets_sent"] not in meta:
            continue
        base: dict[str, Any] = {"case": o.case, "scheme": o.scheme, "label": o.label}
        row: dict[str, Any] = {**base, "link": "all", "from_agent": None, "to_agent": None, "max_latency_s": None,
                               "max_data_age_s": None}  # fmt: skip
        for col, key in NETWORK_METADATA.items():
            v = meta.get(key)
            row[col] = None if v is None else (float(v) if col.endswith("_s") else int(v))
        rows.append(_loss_fraction(row))
        links = zip(*(meta.get(f"network_link_{k}", []) for k in _LINK_KEYS), strict=False)
        for j, i, sent, lost, delivered, mean, top, age, oldest in links:
            rows.append(_loss_fraction({
                **base, "link": f"{j}->{i}", "from_agent": int(j), "to_agent": int(i), "packets_sent": int(sent),
                "packets_delivered": int(delivered), "packets_lost": int(lost), "mean_latency_s": float(mean),
                "max_latency_s": float(top), "mean_data_age_s": float(age), "max_data_age_s": float(oldest),
            }))  # fmt: skip
    return rows


#: the per-link entries of the metadata (``network_link_<key>``), in the order :func:`network_rows` reads them
_LINK_KEYS = ("from", "to", "sent", "lost", "delivered", "mean_latency_s", "max_latency_s", "mean_data_age_s",
              "max_data_age_s")  # fmt: skip


def _loss_fraction(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with its ``loss_fraction`` (lost / sent; None where nothing was sent)."""
    sent, lost = row["packets_sent"], row["packets_lost"]
    row["loss_fraction"] = float(lost / sent) if sent and lost is not None else None
    return row


def team_table(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """The team summary: per run and dof group, each metric's RMS over agents and the group's dofs.

    One row per (case, scheme, group) with ``group`` ``"position"`` (x and y,
    lengths in m) or ``"heading"`` (psi, in rad), so no value pools metres
    with radians.  Every row has ``case, scheme, label, status, t_diverged,
    group, dofs, effort_signal`` and one value per metric (NaN where the metric
    is undefined, e.g. an error that never settles); diverged runs have no
    metric values.
    """
    out = []
    for o in outcomes:
        for group, dofs in DOF_GROUPS:
            row: dict[str, Any] = {
                "case": o.case,
                "scheme": o.scheme,
                "label": o.label,
                "status": o.result.status,
                "t_diverged": o.result.t_diverged,
                "group": group,
                "dofs": ", ".join(DOF_EARTH[d] for d in dofs),
                "effort_signal": o.metric_spec.effort_signal,
            }
            if o.ok:
                for metric, values in o.metrics.items():
                    part = np.asarray(values)[:, list(dofs)].reshape(-1)
                    row[metric] = float(team_rms(part, axis=0)) if np.isfinite(part).any() else float("nan")
            out.append(row)
    return out
