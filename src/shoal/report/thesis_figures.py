"""The thesis' figures redrawn from shoal runs, named by figure number.

:data:`THESIS_FIGURES` lists, for every figure of sections 3.7 and 4.3 that
shows data, which scenario, case(s), agents, quantity and schemes its caption
describes; :func:`render_thesis_figures` draws those whose runs are given and
writes ``figure-3.12.png`` etc.  Layout: one row per agent, one column per dof
(x, y, psi); one line per scheme in its fixed colour (``SCHEME_COLOURS``), so
every figure compares at a glance with the others and with ``figures/``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from shoal.io.outcome import RunOutcome
from shoal.plots.figures import EFFORT_UNITS, SCHEME_COLOURS, SCHEME_LABELS
from shoal.sim.result import DOF_EARTH, DOF_FORCE, UNITS_EARTH

Kind = Literal["errors", "efforts", "positions", "positions_zoom"]
CASE_STYLES = ("-", "--", ":", "-.")


@dataclass(frozen=True)
class FigureSpec:
    """What one thesis figure shows (from its caption)."""

    number: str  #: "3.12"
    scenario: str  #: bundled scenario name, "thesis/3.7.2"
    kind: Kind
    agents: tuple[int, ...] | Literal["faulty", "all"]
    case: str = ""  #: case label ("" for a scenario without cases)
    caption: str = ""
    #: scenario 3.2 (Figs 3.35-3.37): the centralized run of the first case plus the semi-decentralized run of every case
    overlay_cases: bool = False

    @property
    def filename(self) -> str:
        """``figure-3.12.png``."""
        return f"figure-{self.number}.png"


def _specs() -> tuple[FigureSpec, ...]:
    out: list[FigureSpec] = []
    pairs = ((1, 2), (3, 4), (5, 6))
    triples = ((1, 2, 3), (4, 5, 6))

    def add(
        num: str,
        scen: str,
        kind: Kind,
        agents: tuple[int, ...] | Literal["faulty", "all"],
        case: str = "",
        caption: str = "",
        overlay: bool = False,
    ) -> None:
        out.append(FigureSpec(num, f"thesis/{scen}", kind, agents, case, caption, overlay))

    semi = "semi-decentralized schemes using states of agents and desired trajectories"
    for k, p in enumerate(pairs):
        add(f"3.{3 + k}", "3.7.1", "errors", p, caption=f"Error signals of agents #{p[0]} and #{p[1]}, fault-free, {semi}")
    for a in range(1, 7):
        add(f"3.{5 + a}", "3.7.1", "efforts", (a,), caption=f"Control efforts of agent #{a}, fault-free, {semi}")
    three = "semi-decentralized, centralized and decentralized DSC-based schemes"
    for k, p in enumerate(pairs):
        add(f"3.{12 + k}", "3.7.2", "errors", p, caption=f"Error signals of agents #{p[0]} and #{p[1]}, fault-free, {three}")
    for a in range(1, 7):
        add(f"3.{14 + a}", "3.7.2", "efforts", (a,), caption=f"Control effort of agent #{a}, fault-free, {three}")
    md = "semi-decentralized DSC-based and centralized, decentralized, semi-decentralized model-dependent schemes"
    for k, p in enumerate(pairs):
        add(f"3.{21 + 2 * k}", "3.7.3", "positions", p, caption=f"Position trajectories of agents #{p[0]} and #{p[1]}, {md}")
        add(
            f"3.{22 + 2 * k}", "3.7.3", "positions_zoom", p, caption=f"Zoomed position trajectories of agents #{p[0]} and #{p[1]}"
        )
    for k, p in enumerate(pairs):
        add(f"3.{27 + k}", "3.7.3", "efforts", p, caption=f"Control input signals of agents #{p[0]} and #{p[1]}, {md}")
    for k, ag in enumerate(((1, 2, 3), (1, 2, 4), (2, 3, 5), (2, 4, 6), (3, 5, 7))):
        names = ", ".join(f"#{a}" for a in ag)
        add(f"3.{30 + k}", "3.7.4.1", "errors", ag, str(k + 1), f"Error signals of agents {names}, scenario 3.1, case {k + 1}")
    for k, p in enumerate(pairs):
        add(
            f"3.{35 + k}",
            "3.7.4.2",
            "errors",
            p,
            "1",
            f"Error signals of agents #{p[0]} and #{p[1]}, centralized and three semi-decentralized cases of scenario 3.2",
            overlay=True,
        )
    for base, scen, sc in ((38, "3.7.4.3", "3.3"), (44, "3.7.4.4", "3.4")):
        for c in range(3):
            for h, tr in enumerate(triples):
                add(
                    f"3.{base + 2 * c + h}",
                    scen,
                    "errors",
                    tr,
                    str(c + 1),
                    f"Error signals of agents #{tr[0]}, #{tr[1]}, #{tr[2]}, semi-decentralized and centralized, "
                    f"scenario {sc}, case {c + 1}",
                )
    for c in range(6):
        add(
            f"4.{2 + c}",
            "4.3.1",
            "errors",
            (1, 3, 5),
            str(c + 1),
            f"Tracking errors of agents #1, #3, #5, Section 4.3.1, case {c + 1}",
        )
    ftc = "faulty situation, all fault-tolerant DSC-based schemes"
    for k, p in enumerate(pairs):
        add(f"4.{8 + k}", "4.3.2", "errors", p, caption=f"Tracking errors of agents #{p[0]} and #{p[1]}, {ftc}")
        add(f"4.{11 + k}", "4.3.2", "efforts", p, caption=f"Control input signals of agents #{p[0]} and #{p[1]}, {ftc}")
    for c in range(3):
        for h, tr in enumerate(triples):
            add(
                f"4.{14 + 2 * c + h}",
                "4.3.3.1",
                "errors",
                tr,
                str(c + 1),
                f"Tracking errors of agents #{tr[0]}, #{tr[1]}, #{tr[2]}, scenario 4.1, case {c + 1}",
            )
    for c in range(3, 6):
        for h, p in enumerate(((1, 2), (3, 4))):
            add(
                f"4.{20 + 2 * (c - 3) + h}",
                "4.3.3.1",
                "errors",
                p,
                str(c + 1),
                f"Tracking errors of agents #{p[0]} and #{p[1]}, scenario 4.1, case {c + 1}",
            )
    for c in range(6):
        add(
            f"4.{26 + c}",
            "4.3.3.3",
            "errors",
            "faulty",
            str(c + 1),
            f"Tracking errors of the faulty agents, scenario 4.3, case {c + 1}",
        )
    for c in range(3):
        for h, tr in enumerate(triples):
            add(
                f"4.{32 + 2 * c + h}",
                "4.3.3.4",
                "errors",
                tr,
                str(c + 1),
                f"Tracking errors of agents #{tr[0]}, #{tr[1]}, #{tr[2]}, scenario 4.4, case {c + 1}",
            )
    for c in (4, 5):
        add(f"4.{34 + c}", "4.3.3.4", "errors", "all", str(c), f"Tracking errors of all agents, scenario 4.4, case {c}")
    return tuple(sorted(out, key=lambda f: tuple(int(x) for x in f.number.split("."))))


#: Every thesis figure with data (sections 3.7 and 4.3), in figure order.
THESIS_FIGURES: tuple[FigureSpec, ...] = _specs()


def _metric_choice(scenario: str) -> tuple[str, str]:
    """(error_reference, effort_signal) of a bundled scenario (defaults if it cannot be loaded)."""
    try:
        from shoal.scenarios.loader import load_scenario

        m = load_scenario(scenario).spec.metrics
        return m.error_reference, m.effort_signal
    except Exception:  # a scenario that is not bundled: the thesis' choices
        return "formation", "u"


def _faulty_agents(scenario: str, case: str, outcomes: Sequence[RunOutcome]) -> tuple[int, ...]:
    """Faulty agents of a case: from the bundled scenario, else where delivered thrust differs from commanded."""
    try:
        from shoal.scenarios.loader import load_scenario

        for c in load_scenario(scenario).cases:
            if c.label == case:
                return tuple(sorted({f.agent for f in c.spec.faults}))
    except Exception:
        pass
    if not outcomes:
        return ()
    r = outcomes[0].result
    diff = np.nanmax(np.abs(r.tau_applied - r.tau), axis=(0, 2)) if r.t.size else np.zeros(r.n_agents)
    return tuple(int(a) + 1 for a in np.flatnonzero(diff > 1e-9))


def _label(o: RunOutcome) -> str:
    return o.label if o.label and o.label != o.scheme else SCHEME_LABELS.get(o.scheme, o.scheme)


def _lines(spec: FigureSpec, outcomes: Sequence[RunOutcome]) -> list[tuple[RunOutcome, str, str, str]]:
    """(outcome, legend label, colour, line style) of every line in the figure."""
    if spec.overlay_cases:
        cases = list(dict.fromkeys(o.case for o in outcomes))
        lines = [
            (o, "Centralized", SCHEME_COLOURS["centralized"], "-")
            for o in outcomes
            if o.scheme == "centralized" and o.case == (cases[0] if cases else "")
        ]
        for k, c in enumerate(cases):
            for o in outcomes:
                if o.case == c and o.scheme != "centralized":
                    lines.append((o, f"{_label(o)}, case {c}", SCHEME_COLOURS.get(o.scheme, "C0"), CASE_STYLES[k % 4]))
        return lines
    return [
        (o, _label(o), SCHEME_COLOURS.get(o.scheme, f"C{k}"), "-")
        for k, o in enumerate(x for x in outcomes if x.case == spec.case)
    ]


def draw_figure(spec: FigureSpec, outcomes: Sequence[RunOutcome], path: Path) -> Path | None:
    """Draw one thesis figure from the runs of its scenario; None when its runs are missing."""
    from shoal.plots.figures import _plt

    lines = [ln for ln in _lines(spec, outcomes) if ln[0].result.t.size > 0]
    if not lines:
        return None
    err_ref, effort_signal = _metric_choice(spec.scenario)
    n = lines[0][0].result.n_agents
    if spec.agents == "faulty":
        agents = _faulty_agents(spec.scenario, spec.case, [ln[0] for ln in lines])
    elif spec.agents == "all":
        agents = tuple(range(1, n + 1))
    else:
        agents = tuple(a for a in spec.agents if a <= n)
    if not agents:
        return None
    plt = _plt()
    rows = len(agents)
    fig, axes = plt.subplots(rows, 3, figsize=(10, 1.9 * rows + 1.1), sharex=True, squeeze=False)
    for o, label, colour, style in lines:
        r = o.result
        if spec.kind == "errors":
            data = r.error(err_ref)  # type: ignore[arg-type]
        elif spec.kind == "efforts":
            data = {"tau_body": r.tau, "tau_earth": r.tau_earth, "u": r.u}[effort_signal]
        else:
            data = r.eta
        for k, a in enumerate(agents):
            if a > r.n_agents:
                continue
            for d in range(3):
                axes[k, d].plot(r.t, data[:, a - 1, d], color=colour, ls=style, lw=1.1, label=label)
    if spec.kind in ("positions", "positions_zoom"):
        r = lines[0][0].result
        target = r.leader[:, None, :] + r.sigma[None, :, :]
        for k, a in enumerate(agents):
            for d in range(3):
                axes[k, d].plot(r.t, target[:, a - 1, d], color="black", ls="--", lw=0.9, label="reference z0 + σ")
    t_fault = lines[0][0].result.metadata.get("t_fault")
    for k, a in enumerate(agents):
        for d in range(3):
            ax = axes[k, d]
            if t_fault is not None:
                ax.axvline(float(t_fault), color="0.4", ls=":", lw=0.9)
            if spec.kind == "errors":
                ax.set_ylabel(f"agent #{a}\n$e_{{{DOF_EARTH[d].replace('psi', chr(92) + 'psi')}}}$ ({UNITS_EARTH[d]})")
            elif spec.kind == "efforts":
                ax.set_ylabel(f"agent #{a}\n{_effort_name(effort_signal, d)} ({EFFORT_UNITS[effort_signal][d]})")
            else:
                ax.set_ylabel(f"agent #{a}\n{('x', 'y', 'ψ')[d]} ({UNITS_EARTH[d]})")
    for d in range(3):
        axes[-1, d].set_xlabel("time (s)")
    if spec.kind == "positions_zoom":
        t_end = float(lines[0][0].result.t[-1])
        for ax in axes.ravel():
            ax.set_xlim(0.0, min(10.0, t_end))
            ax.relim()
    handles, labels = axes[0, 0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=False))
    height = 1.9 * rows + 1.1
    top = 1.0 - 0.5 / height
    fig.legend(
        list(uniq.values()),
        list(uniq.keys()),
        loc="lower center",
        bbox_to_anchor=(0.5, top),
        ncol=min(4, len(uniq)),
        frameon=False,
        fontsize=8,
    )
    fig.suptitle(f"Figure {spec.number}: {spec.caption}", fontsize=9, y=0.997)
    fig.tight_layout(rect=(0, 0, 1, top - 0.005))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def _effort_name(signal: str, d: int) -> str:
    if signal == "u":
        return ("$u_x$", "$u_y$", "$u_\\psi$")[d]
    return DOF_FORCE[d] if signal == "tau_body" else ("$\\tau_x$", "$\\tau_y$", "$\\tau_\\psi$")[d]


def render_thesis_figures(
    outcomes_by_scenario: Mapping[str, Sequence[RunOutcome]], out_dir: Path, numbers: Sequence[str] | None = None
) -> list[Path]:
    """Draw every thesis figure whose scenario's runs are in ``outcomes_by_scenario`` (keyed by
    bundled name, ``"thesis/3.7.2"`` or ``"3.7.2"``) into ``out_dir/figure-N.png``; return the paths written.

    ``numbers`` restricts the figures (``["3.12", "4.8"]``).
    """
    by = {k if k.startswith("thesis/") else f"thesis/{k}": v for k, v in outcomes_by_scenario.items()}
    written = []
    for spec in THESIS_FIGURES:
        if numbers is not None and spec.number not in numbers:
            continue
        outcomes = by.get(spec.scenario)
        if not outcomes:
            continue
        p = draw_figure(spec, outcomes, Path(out_dir) / spec.filename)
        if p is not None:
            written.append(p)
    return written
