"""Figures of one case: tracking errors, control efforts, trajectories in the plane.

Colours are fixed per scheme (errors/efforts) and per agent (trajectories),
so figures of different runs compare at a glance.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shoal.metrics.definitions import MetricSpec, effort
from shoal.sim.result import DOF_EARTH, DOF_FORCE, UNITS_EARTH
from shoal.study.runner import RunOutcome

SCHEME_COLOURS = {
    "semi_desired": "#1f77b4",
    "centralized": "#d62728",
    "decentralized": "#2ca02c",
    "semi_states": "#ff7f0e",
    "md_centralized": "#9467bd",
    "md_decentralized": "#8c564b",
    "md_semi": "#e377c2",
}
SCHEME_LABELS = {
    "semi_desired": "Semi-decentralized (desired)",
    "centralized": "Centralized",
    "decentralized": "Decentralized",
    "semi_states": "Semi-decentralized (states)",
    "md_centralized": "MD centralized",
    "md_decentralized": "MD decentralized",
    "md_semi": "MD semi-decentralized",
}
EFFORT_UNITS = {"tau_body": ("N", "N", "N m"), "tau_earth": ("N", "N", "N m"), "u": ("m/s²", "m/s²", "rad/s²")}


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 110})
    return plt


def _label(o: RunOutcome) -> str:
    return o.label if o.label and o.label != o.scheme else SCHEME_LABELS.get(o.scheme, o.scheme)


def plot_case(outcomes: Sequence[RunOutcome], spec: MetricSpec, out_dir: Path, case: str = "") -> list[Path]:
    """Write the error, effort and trajectory figures of one case; return the paths."""
    plt = _plt()
    out_dir.mkdir(parents=True, exist_ok=True)
    tag = f"case{case}_" if case else ""
    paths: list[Path] = []
    outcomes = [o for o in outcomes if o.result.t.size > 0]
    if not outcomes:
        return paths
    n = max(o.result.n_agents for o in outcomes)
    for kind in ("errors", "efforts"):
        fig, axes = plt.subplots(n, 3, figsize=(10, 1.7 * n + 0.8), sharex=True, squeeze=False)
        for o in outcomes:
            r = o.result
            data = r.error(spec.error_reference) if kind == "errors" else effort(r, spec)
            colour = SCHEME_COLOURS.get(o.scheme)
            for a in range(r.n_agents):
                for d in range(3):
                    axes[a, d].plot(r.t, data[:, a, d], color=colour, lw=1.0, label=_label(o))
        for a in range(n):
            for d in range(3):
                ax = axes[a, d]
                if kind == "errors":
                    ax.set_ylabel(f"agent {a + 1}\ne_{DOF_EARTH[d]} ({UNITS_EARTH[d]})")
                else:
                    unit = EFFORT_UNITS[spec.effort_signal][d]
                    ax.set_ylabel(f"agent {a + 1}\n{DOF_FORCE[d]} ({unit})")
        for d in range(3):
            axes[-1, d].set_xlabel("time (s)")
        handles, labels = axes[0, 0].get_legend_handles_labels()
        top = 1.0 - 0.6 / (1.7 * n + 0.8)
        fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, top), ncol=min(4, len(labels)), frameon=False)
        what = "Tracking errors" if kind == "errors" else "Control efforts"
        ref = "z1 - z1d" if spec.error_reference == "desired" else "z1 - (z0 + sigma)"
        fig.suptitle(f"{what}{' (' + ref + ')' if kind == 'errors' else ''}{' — case ' + case if case else ''}", y=0.998)
        fig.tight_layout(rect=(0, 0, 1, top - 0.005))
        p = out_dir / f"{tag}{kind}.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    cols = len(outcomes)
    fig, axes = plt.subplots(1, cols, figsize=(4.2 * cols, 4.2), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for k, o in enumerate(outcomes):
        ax = axes[0, k]
        r = o.result
        ax.plot(r.leader[:, 1], r.leader[:, 0], "k--", lw=1.0, label="virtual leader")
        for a in range(r.n_agents):
            ax.plot(r.eta[:, a, 1], r.eta[:, a, 0], color=cmap(a % 10), lw=1.0, label=f"agent {a + 1}")
            ax.plot(r.eta[-1, a, 1], r.eta[-1, a, 0], "o", color=cmap(a % 10), ms=4)
        ax.set_xlabel("y, east (m)")
        ax.set_ylabel("x, north (m)")
        ax.set_title(_label(o) + ("" if r.status == "ok" else f" [{r.status} at t={r.t_diverged:.1f} s]"))
        ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    p = out_dir / f"{tag}trajectories.png"
    fig.savefig(p)
    plt.close(fig)
    paths.append(p)
    return paths


def finite_or_none(x: float) -> float | None:
    """x, or None when not finite (for JSON-friendly summaries)."""
    return float(x) if np.isfinite(x) else None


def plot_tolerance(rows: Sequence[Any], path: Path, title: str) -> Path:
    """Bar chart of tolerance boundaries per condition, one bar per integration setting.

    A boundary at the end of the searched range is drawn hatched up to that
    end and labelled "no limit found"; a run that does not recover even at
    the start is labelled "not recovered"; the thesis' published limit, where
    there is one, is a black tick (an arrow for "no limit").
    """
    plt = _plt()
    conds = list(dict.fromkeys(r.condition for r in rows))
    res = list(dict.fromkeys(r.dt for r in rows))
    fig, ax = plt.subplots(figsize=(1.6 * len(conds) + 3, 3.6))
    width = 0.8 / max(1, len(res))
    top = max((float(r.searched_range[1]) for r in rows), default=1.0)
    for k, lab in enumerate(res):
        for i, c in enumerate(conds):
            match = [r for r in rows if r.condition == c and r.dt == lab]
            if not match:
                continue
            r = match[0]
            x = i + k * width
            result = getattr(r, "result", "limit" if r.recovered_at_boundary else "not recovered")
            colour = f"C{k}"
            if result == "no limit found":
                ax.bar(x, r.searched_range[1], width, color="none", edgecolor=colour, hatch="//", label=lab if i == 0 else None)
                ax.text(x, r.searched_range[1], "no limit\nfound", ha="center", va="bottom", fontsize=7)
            elif result == "not recovered":
                ax.bar(x, 0.0, width, color=colour, label=lab if i == 0 else None)
                ax.text(x, 0.0, "not\nrecovered", ha="center", va="bottom", fontsize=7)
            else:
                ax.bar(x, r.boundary, width, color=colour, label=lab if i == 0 else None)
    for i, c in enumerate(conds):
        thesis = next((r.thesis for r in rows if r.condition == c and getattr(r, "thesis", None) is not None), None)
        if thesis is None:
            continue
        span = (i - width / 2, i + width * (len(res) - 0.5))
        if np.isfinite(thesis.value):
            ax.hlines(thesis.value, *span, colors="k", linewidth=2, label="thesis" if i == 0 else None)
        else:
            ax.annotate("thesis: no limit", (sum(span) / 2, top), xytext=(sum(span) / 2, 0.75 * top), ha="center",
                        fontsize=7, arrowprops={"arrowstyle": "->"}, bbox={"fc": "white", "ec": "none"})  # fmt: skip
    ax.set_ylim(0, 1.2 * top)
    ax.set_xticks(np.arange(len(conds)) + width * (len(res) - 1) / 2)
    ax.set_xticklabels(conds, rotation=15)
    ax.set_ylabel(rows[0].parameter if rows else "")
    ax.set_title(title)
    ax.legend(frameon=False, fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
