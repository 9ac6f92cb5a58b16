"""The fleet moving in the plane: ``shoal animate RUN_DIR``.

Agents (coloured as in the trajectory figures) drawn as hull-shaped polygons
pointing along their heading psi, with short trails, the virtual leader, the
formation links (edges of the scenario graph) coloured by their distance
error ``| |p_i - p_j| - |sigma_i - sigma_j| |`` and faulty vehicles marked
from their fault onset (read from ``scenario.toml``).  GIF through Pillow;
MP4 only when ffmpeg is installed.  A ``progress(done, total)`` callback
reports every frame written (the CLI draws a progress bar with it).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import numpy as np

from shoal.errors import ShoalError
from shoal.plots.style import agent_colour
from shoal.report.data import RunDir, RunRecord, load_run_dir

#: Outline of a hull in body coordinates (bow at +x), unit length from stern to bow tip.
HULL_OUTLINE: Final = ((0.5, 0.0), (0.25, 0.14), (-0.45, 0.14), (-0.5, 0.0), (-0.45, -0.14), (0.25, -0.14))
#: Drawn hull length, as a fraction of the larger side of the plotted area.
HULL_FRACTION: Final = 0.05

#: progress(frames_written, frames_total)
FrameProgress = Callable[[int, int], None]


class AnimationError(ShoalError, ValueError):
    """An animation cannot be made (unknown case or scheme, no ffmpeg for MP4, ...)."""


def pick_run(run_dir: RunDir, case: str | None = None, scheme: str | None = None) -> RunRecord:
    """The run of ``case`` (default: the first) and ``scheme`` (id or label; default: the first)."""
    cases = run_dir.case_labels()
    if not run_dir.runs:
        raise AnimationError(f"{run_dir.path}: no runs recorded (runs.csv is empty)")
    if case is None:
        case = cases[0]
    if case not in cases:
        raise AnimationError(f"unknown case {case!r}; the cases are {', '.join(repr(c) for c in cases)}")
    runs = run_dir.runs_of(case)
    if scheme is None:
        return runs[0]
    for r in runs:
        if scheme in (r.scheme, r.label):
            return r
    raise AnimationError(f"unknown scheme {scheme!r} in case {case!r}; the schemes are {', '.join(r.scheme for r in runs)}")


def hull_polygon(north: float, east: float, psi: float, length: float) -> np.ndarray:
    """Corners (K, 2) of a hull at (north, east) heading ``psi`` in plot coordinates (east, north).

    The hull's bow points along psi (0 = north, pi/2 = east, as in the NED frame).
    """
    body = np.asarray(HULL_OUTLINE) * length
    c, s = np.cos(psi), np.sin(psi)
    x = north + c * body[:, 0] - s * body[:, 1]
    y = east + s * body[:, 0] + c * body[:, 1]
    return np.stack([y, x], axis=1)


def link_pairs(edges: tuple[tuple[int, int, float], ...]) -> list[tuple[int, int]]:
    """Unordered agent pairs (1-based) joined by at least one graph edge."""
    return sorted({(min(i, j), max(i, j)) for j, i, _ in edges})


def animate(
    run_dir: Path | str | RunDir,
    out: Path | None = None,
    case: str | None = None,
    scheme: str | None = None,
    *,
    fps: int = 20,
    max_frames: int = 150,
    trail: float = 8.0,
    dpi: int = 80,
    progress: FrameProgress | None = None,
) -> Path:
    """Write an animation of one run (``.gif`` or ``.mp4``); return its path.

    ``max_frames`` bounds the number of frames (the recorded samples are
    decimated evenly), ``trail`` is the length of the trails in seconds;
    ``progress(done, total)`` is called after every frame written.
    """
    rd = run_dir if isinstance(run_dir, RunDir) else load_run_dir(run_dir)
    run = pick_run(rd, case, scheme)
    path = Path(out) if out is not None else rd.path / "fleet.gif"
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise AnimationError(f"--out must end in .gif or .mp4, got {path.name!r}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise AnimationError(
            "writing .mp4 needs ffmpeg, which is not installed (e.g. `apt-get install ffmpeg`); write a .gif instead"
        )
    info = rd.cases[run.case]
    t = rd.time(run)
    if t.size < 2:
        raise AnimationError(f"run {run.scheme} of case {run.case!r} recorded fewer than two samples")
    eta = rd.series(run, "eta")
    lead = rd.series(run, "leader")
    sigma = info.offsets
    pairs = link_pairs(info.edges)
    onsets = info.fault_onsets()

    from matplotlib import animation
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    n = eta.shape[1]
    frames = np.unique(np.linspace(0, t.size - 1, min(max_frames, t.size)).round().astype(int))
    dt = float(np.median(np.diff(t)))
    n_trail = max(1, round(trail / dt))
    # distance errors of every link at every sample: | |p_i - p_j| - |sigma_i - sigma_j| |
    if pairs:
        ii = np.array([p[0] - 1 for p in pairs])
        jj = np.array([p[1] - 1 for p in pairs])
        d = np.linalg.norm(eta[:, ii, :2] - eta[:, jj, :2], axis=-1)
        d0 = np.linalg.norm(sigma[ii, :2] - sigma[jj, :2], axis=-1)
        link_err = np.abs(d - d0[None, :])
        vmax = float(np.nanpercentile(link_err, 98)) or 1.0
    else:
        ii = jj = np.zeros(0, dtype=int)
        link_err = np.zeros((t.size, 0))
        vmax = 1.0
    fig = Figure(figsize=(6.4, 6.0))
    ax = fig.subplots()
    xs = np.concatenate([eta[:, :, 1].ravel(), lead[:, 1]])
    ys = np.concatenate([eta[:, :, 0].ravel(), lead[:, 0]])
    span = max(float(np.nanmax(xs) - np.nanmin(xs)), float(np.nanmax(ys) - np.nanmin(ys)), 1.0)
    pad = 0.05 * span + HULL_FRACTION * span / 2
    ax.set_xlim(float(np.nanmin(xs)) - pad, float(np.nanmax(xs)) + pad)
    ax.set_ylim(float(np.nanmin(ys)) - pad, float(np.nanmax(ys)) + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("y, east (m)")
    ax.set_ylabel("x, north (m)")
    ax.grid(True, alpha=0.3)
    ax.plot(lead[:, 1], lead[:, 0], color="0.75", lw=0.8, ls="--", zorder=1)
    links = LineCollection([], cmap="viridis", linewidths=2.0, zorder=2)
    links.set_clim(0.0, vmax)
    ax.add_collection(links)
    cb = fig.colorbar(links, ax=ax, fraction=0.046, pad=0.03)
    cb.set_label("link distance error (m)")
    trails = [ax.plot([], [], color=agent_colour(a + 1), lw=1.0, alpha=0.6, zorder=3)[0] for a in range(n)]
    hull_len = HULL_FRACTION * span
    hulls = [
        Polygon(hull_polygon(0, 0, 0, hull_len), closed=True, fc=agent_colour(a + 1), ec="black", lw=0.6, zorder=4)
        for a in range(n)
    ]
    for hull in hulls:
        ax.add_patch(hull)
    for a in range(n):
        ax.plot([], [], marker=(3, 0, -90), ls="none", color=agent_colour(a + 1), ms=8, label=f"agent {a + 1}")
    faults = [ax.plot([], [], "x", color="#c62828", ms=13, mew=2.4, zorder=5)[0] for _ in range(n)]
    labels = [ax.text(0, 0, str(a + 1), fontsize=8, zorder=6, ha="left", va="bottom") for a in range(n)]
    (leader_dot,) = ax.plot([], [], "s", color="black", ms=8, zorder=4, label="virtual leader")
    ax.plot([], [], "x", color="#c62828", ms=9, mew=2, label="faulty (from onset)")
    ax.legend(loc="upper left", fontsize=7, ncol=2, framealpha=0.8)
    title = ax.set_title("")
    name = f"{rd.name}" + (f" case {run.case}" if run.case else "") + f" · {run.label}"

    def draw(k: int) -> list[Any]:
        lo = max(0, k - n_trail)
        if pairs:
            segs = np.stack([eta[k, ii][:, [1, 0]], eta[k, jj][:, [1, 0]]], axis=1)
            links.set_segments(list(segs))
            links.set_array(link_err[k])
        for a in range(n):
            trails[a].set_data(eta[lo : k + 1, a, 1], eta[lo : k + 1, a, 0])
            hulls[a].set_xy(hull_polygon(eta[k, a, 0], eta[k, a, 1], eta[k, a, 2], hull_len))
            labels[a].set_position((eta[k, a, 1], eta[k, a, 0]))
            faulty = (a + 1) in onsets and t[k] >= onsets[a + 1]
            faults[a].set_data([eta[k, a, 1]] if faulty else [], [eta[k, a, 0]] if faulty else [])
        leader_dot.set_data([lead[k, 1]], [lead[k, 0]])
        title.set_text(f"{name}   t = {t[k]:6.2f} s")
        return [links, *trails, *hulls, *faults, *labels, leader_dot, title]

    anim = animation.FuncAnimation(fig, draw, frames=[int(f) for f in frames], blit=False, interval=1000 / fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    writer: animation.AbstractMovieWriter
    writer = animation.PillowWriter(fps=fps) if suffix == ".gif" else animation.FFMpegWriter(fps=fps)
    report = None if progress is None else (lambda i, total: progress(i + 1, total))
    try:
        anim.save(str(tmp), writer=writer, dpi=dpi, progress_callback=report)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
