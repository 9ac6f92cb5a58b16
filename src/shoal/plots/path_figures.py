"""Figures of a path-following run of 6-DOF vehicles (plain arrays in, PNG files out).

:func:`path_figures` draws, from the arrays of a run (``shoal.study.path_outputs`` builds them):

- ``paths.png``: the 3-D paths and their projections (plan, north-depth, east-depth), the path
  copies dashed, each vehicle's position at the end marked, a vehicle out of the formation grey;
- ``depth_attitude.png``: depth, roll, pitch and heading over time;
- ``actuators.png``: rudder, stern plane and propeller commands (thin) and actual states, the
  limits dotted, and the fraction of vehicles saturated;
- ``coordination.png``: the along-track coordination error ``s_i - mean s``, the progress
  against the leader's ``s_i - s_0``, the speed references and the cross-track errors (the
  errors only while a vehicle is in the formation);
- ``navigation.png`` (vehicles on their own sensors, a ``nav`` entry in the data): each vehicle's
  horizontal position, depth and heading estimation errors with their 3-sigma bounds (dotted)
  and its NEES with the 95 % band, its sensor alarms as dashed lines in its colour.

An isolated fault is marked by a vertical line in every time plot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shoal.plots.canvas import grid_figure, save, style

__all__ = ["path_animation", "path_figures"]


def _colours(n: int) -> list[str]:
    return [f"C{i % 10}" for i in range(n)]


def _marks(ax: Any, data: dict[str, Any]) -> None:
    for t in np.asarray(data["isolated_at"], dtype=float):
        if np.isfinite(t):
            ax.axvline(t, color="0.4", lw=0.8, ls=":")


def _paths(data: dict[str, Any], path: Path) -> Path:
    from matplotlib.figure import Figure

    eta, wp, off = data["eta"], data["waypoints"], data["offsets"]
    n = eta.shape[1]
    fig = Figure(figsize=(11.0, 8.5), dpi=110)
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    plan, north, east = fig.add_subplot(2, 2, 2), fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    for i, c in enumerate(_colours(n)):
        copy = wp + off[i]
        x, y, z = eta[:, i, 0], eta[:, i, 1], eta[:, i, 2]
        colour = c if data["active"][-1, i] else "0.5"
        ax3.plot(y, x, z, color=colour, lw=1.0, label=f"vehicle {i + 1}")
        ax3.plot(copy[:, 1], copy[:, 0], copy[:, 2], color=colour, lw=0.5, ls="--")
        plan.plot(copy[:, 1], copy[:, 0], color=colour, lw=0.5, ls="--")
        plan.plot(y, x, color=colour, lw=1.0)
        plan.plot(y[-1], x[-1], "o", color=colour, ms=4)
        north.plot(x, z, color=colour, lw=1.0)
        east.plot(y, z, color=colour, lw=1.0)
    sv = data.get("surface_eta")
    if sv is not None:  # a mixed fleet's surface leader, at depth 0
        ax3.plot(sv[:, 1], sv[:, 0], sv[:, 2], color="k", lw=1.2, label="surface leader")
        plan.plot(sv[:, 1], sv[:, 0], color="k", lw=1.2)
        north.plot(sv[:, 0], sv[:, 2], color="k", lw=1.2)
        east.plot(sv[:, 1], sv[:, 2], color="k", lw=1.2)
    ax3.set(xlabel="east y (m)", ylabel="north x (m)", zlabel="depth z (m)", title="3-D paths")
    ax3.invert_zaxis()
    ax3.legend(fontsize=7, loc="upper left")
    plan.set(xlabel="east y (m)", ylabel="north x (m)", title="plan (dashed: path copies)")
    plan.set_aspect("equal", adjustable="datalim")
    north.set(xlabel="north x (m)", ylabel="depth z (m)", title="north-depth")
    east.set(xlabel="east y (m)", ylabel="depth z (m)", title="east-depth")
    for ax in (north, east):
        ax.invert_yaxis()
    for ax in (plan, north, east):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{data['title']}: paths")
    fig.tight_layout()
    return save(fig, path)


def _series(data: dict[str, Any], path: Path, title: str, panels: Sequence[tuple[str, Any, float | None]]) -> Path:
    t = data["t"]
    fig, axes = grid_figure(len(panels), 1, width=9.0, row_height=1.7, sharey=False)
    n = panels[0][1].shape[1]
    for ax, (label, y, limit) in zip(axes[:, 0], panels, strict=True):
        for i, c in enumerate(_colours(n)):
            ax.plot(t, y[:, i], color=c, lw=0.9, label=f"vehicle {i + 1}")
        if limit is not None:
            for sign in (1, -1):
                ax.axhline(sign * limit, color="k", lw=0.6, ls=":")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        _marks(ax, data)
    axes[0, 0].set_title(f"{data['title']}: {title}")
    axes[0, 0].legend(fontsize=7, ncol=min(n, 5), loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    return save(fig, path)


def _actuators(data: dict[str, Any], path: Path) -> Path:
    t, cmd, act = data["t"], data["command"], data["actual"]
    lim_r, lim_s, lim_n = data["limits"]
    n = cmd.shape[1]
    fig, axes = grid_figure(4, 1, width=9.0, row_height=1.7, sharey=False)
    rows = [("rudder (deg)", np.degrees, lim_r), ("stern plane (deg)", np.degrees, lim_s), ("propeller (rpm)", None, lim_n)]
    for j, (label, conv, limit) in enumerate(rows):
        ax = axes[j, 0]
        for i, c in enumerate(_colours(n)):
            c_j, a_j = cmd[:, i, j], act[:, i, j]
            if conv is not None:
                c_j, a_j = conv(c_j), conv(a_j)
            ax.plot(t, c_j, color=c, lw=0.5, alpha=0.6)
            ax.plot(t, a_j, color=c, lw=1.0, label=f"vehicle {i + 1}")
        for sign in (1, -1):
            ax.axhline(sign * limit, color="k", lw=0.6, ls=":")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        _marks(ax, data)
    lims = np.array([np.radians(lim_r), np.radians(lim_s), lim_n])
    sat = np.abs(cmd) >= lims * (1 - 1e-12)
    ax = axes[3, 0]
    for j, name in enumerate(("rudder", "stern plane", "propeller")):
        ax.plot(t, sat[:, :, j].mean(axis=1), lw=1.0, label=name)
    ax.set(ylabel="saturated share", xlabel="t (s)", ylim=(-0.05, 1.05))
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    axes[0, 0].set_title(f"{data['title']}: actuators (thin: command, thick: actual; dotted: limits)")
    axes[0, 0].legend(fontsize=7, ncol=min(n, 5), loc="upper right")
    return save(fig, path)


def path_figures(data: dict[str, Any], folder: Path) -> list[Path]:
    """Draw the four figures of a run in ``folder``; the paths written."""
    eta = data["eta"]
    lead = data["progress"] - data["leader"][:, None]
    with style():
        out = [_paths(data, folder / "paths.png")]
        att = [
            ("depth z (m)", eta[:, :, 2], None),
            ("roll (deg)", np.degrees(eta[:, :, 3]), None),
            ("pitch (deg)", np.degrees(eta[:, :, 4]), None),
            ("heading (deg)", np.degrees(np.unwrap(eta[:, :, 5], axis=0)), None),
        ]
        out.append(_series(data, folder / "depth_attitude.png", "depth and attitude", att))
        out.append(_actuators(data, folder / "actuators.png"))
        coord = [
            ("s_i - mean s (m)", np.where(data["active"], data["coordination"], np.nan), None),
            ("s_i - s_0 (m)", np.where(data["active"], lead, np.nan), None),
            ("speed ref (m/s)", data["speed_ref"], None),
            ("cross-track (m)", np.where(data["active"], data["cross"], np.nan), None),
        ]
        out.append(_series(data, folder / "coordination.png", "coordination on the path variable", coord))
        if data.get("nav") is not None:
            out.append(_navigation(data, folder / "navigation.png"))
    return out


def _navigation(data: dict[str, Any], path: Path) -> Path:
    """``navigation.png``: what each vehicle's filter got wrong, against what it believed (3 sigma), and its NEES."""
    nav = data["nav"]
    t, err, std = nav["t"], nav["error"], nav["std"]  # (K,), (K, N, 16), (K, N, 16)
    n = err.shape[1]
    fig, axes = grid_figure(4, 1, width=9.0, row_height=1.7, sharey=False)
    horizontal = np.hypot(err[:, :, 0], err[:, :, 1])
    rows = [
        ("horizontal (m)", horizontal, 3.0 * np.hypot(std[:, :, 0], std[:, :, 1]), False),
        ("depth (m)", err[:, :, 2], 3.0 * std[:, :, 2], True),
        ("heading (deg)", np.degrees(err[:, :, 5]), 3.0 * np.degrees(std[:, :, 5]), True),
    ]
    for ax, (label, y, bound, signed) in zip(axes[:3, 0], rows, strict=True):
        for i, c in enumerate(_colours(n)):
            ax.plot(t, y[:, i], color=c, lw=0.8, label=f"vehicle {i + 1}")
            ax.plot(t, bound[:, i], color=c, lw=0.5, ls=":")
            if signed:
                ax.plot(t, -bound[:, i], color=c, lw=0.5, ls=":")
        ax.set_ylabel(label)
    ax = axes[3, 0]
    for i, c in enumerate(_colours(n)):
        ax.plot(t, np.maximum(nav["nees"][:, i], 1e-3), color=c, lw=0.6)
    for level in nav["band"]:
        ax.axhline(level, color="k", lw=0.6, ls=":")
    ax.set(yscale="log", ylabel="NEES (16 states)", xlabel="t (s)")
    for ax in axes[:, 0]:
        ax.grid(alpha=0.3)
        for i, c in enumerate(_colours(n)):
            for t_alarm in nav["alarms"][i]:
                ax.axvline(t_alarm, color=c, lw=0.9, ls="--")
    axes[0, 0].set_title(f"{data['title']}: navigation errors (dotted: 3 sigma; dashed: sensor alarms)")
    axes[0, 0].legend(fontsize=7, ncol=min(n, 5), loc="upper right")
    return save(fig, path)


def _hull(north: float, east: float, psi: float, length: float) -> np.ndarray:
    """A hull outline (bow at +x body) at a plan position, rotated by the heading; (east, north) vertices."""
    body = np.array([(0.5, 0.0), (0.25, 0.12), (-0.5, 0.12), (-0.5, -0.12), (0.25, -0.12)]) * length
    c, s = np.cos(psi), np.sin(psi)
    n = north + c * body[:, 0] - s * body[:, 1]
    e = east + s * body[:, 0] + c * body[:, 1]
    return np.column_stack([e, n])


def path_animation(data: dict[str, Any], path: Path, *, fps: int = 15, max_frames: int = 120, dpi: int = 70) -> Path:
    """An animated GIF of the 3-D paths: the plan with hulls along the heading and trails, and depth over time.

    ``data`` holds ``title``, ``t`` (K,), ``eta`` (K, N, 6) and ``active`` (K, N) (a vehicle out
    of the formation is drawn grey), and optionally ``labels`` (N names for the legend). Written
    through Pillow, atomically; returns ``path``.
    """
    from matplotlib import animation
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    t, eta, active = np.asarray(data["t"]), np.asarray(data["eta"]), np.asarray(data["active"])
    n = eta.shape[1]
    frames = np.unique(np.linspace(0, t.size - 1, min(max_frames, t.size)).round().astype(int))
    fig = Figure(figsize=(9.0, 4.6))
    plan, depth = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1.0]})
    span = max(float(np.ptp(eta[:, :, 0])), float(np.ptp(eta[:, :, 1])), 1.0)
    pad = 0.05 * span
    plan.set_xlim(float(eta[:, :, 1].min()) - pad, float(eta[:, :, 1].max()) + pad)
    plan.set_ylim(float(eta[:, :, 0].min()) - pad, float(eta[:, :, 0].max()) + pad)
    plan.set_aspect("equal", adjustable="box")
    plan.set(xlabel="east y (m)", ylabel="north x (m)", title="plan")
    depth.set(xlabel="t (s)", ylabel="depth z (m)", xlim=(float(t[0]), float(t[-1])), title="depth")
    z = eta[:, :, 2]
    depth.set_ylim(float(z.max()) + 1.0, min(float(z.min()), 0.0) - 1.0)
    for ax in (plan, depth):
        ax.grid(alpha=0.3)
    colours = _colours(n)
    trails = [plan.plot([], [], color=c, lw=1.0, alpha=0.7)[0] for c in colours]
    hulls = [Polygon(_hull(0.0, 0.0, 0.0, 0.04 * span), closed=True, fc=c, ec="k", lw=0.5) for c in colours]
    for h in hulls:
        plan.add_patch(h)
    labels = data.get("labels") or [f"vehicle {i + 1}" for i in range(n)]
    depths = [depth.plot([], [], color=c, lw=1.0, label=labels[i])[0] for i, c in enumerate(colours)]
    depth.legend(fontsize=7, loc="lower right")
    title = fig.suptitle("")

    def draw(k: int) -> list[Any]:
        for i in range(n):
            grey = "0.6" if not active[k, i] else colours[i]
            trails[i].set_data(eta[: k + 1, i, 1], eta[: k + 1, i, 0])
            hulls[i].set_xy(_hull(eta[k, i, 0], eta[k, i, 1], eta[k, i, 5], 0.04 * span))
            hulls[i].set_facecolor(grey)
            depths[i].set_data(t[: k + 1], z[: k + 1, i])
        title.set_text(f"{data['title']}   t = {t[k]:7.1f} s")
        return [*trails, *hulls, *depths, title]

    anim = animation.FuncAnimation(fig, draw, frames=[int(f) for f in frames], blit=False, interval=1000 / fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        anim.save(str(tmp), writer=animation.PillowWriter(fps=fps), dpi=dpi)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
