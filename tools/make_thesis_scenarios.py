"""Generate the bundled thesis scenario files (sections 3.7 and 4.3).

Run ``python tools/make_thesis_scenarios.py``; the output is committed under
``src/shoal/scenarios/data/thesis/``.  Keeping the set-ups here as Python
data makes the transcription reviewable in one place.

Every scenario uses the *default reading* (docs/thesis-notes.md, section 1):
all agents hear the virtual leader (a_i0 = 1), the errors are measured against
the formation point z0 + sigma_i, control effort = the auxiliary acceleration
u in chapter 3 and the earth-frame thrust tau_eta in chapter 4, and the
choices of ``DEFAULT_READING`` (the candidate with the best cross-validated
match, ``python tools/compare_readings.py``).  Every reading of ``READINGS``
is also written as an overlay, ``src/shoal/scenarios/data/overlays/NAME.toml``,
that any scenario can ``include = ["overlays/NAME"]``.  ``-literal`` variants
keep the set-up exactly as printed where the readings differ.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomli_w

DATA = Path(__file__).resolve().parents[1] / "src" / "shoal" / "scenarios" / "data"
OUT = DATA / "thesis"
OVERLAYS = DATA / "overlays"
M1, M2 = "thesis-model-1", "thesis-model-2"


def fleet(n: int) -> list[str]:
    """Agents 1-3 use model 1, agents 4-7 model 2 (thesis 3.7)."""
    return [M1 if i < 3 else M2 for i in range(n)]


def faults(spec: dict[int, float], onset: float = 20.0) -> list[dict[str, Any]]:
    return [{"agent": a, "kind": "loe", "severity": s, "onset": onset} for a, s in spec.items()]


def reports(spec: dict[int, float]) -> list[dict[str, Any]]:
    return [{"agent": a, "severity": s} for a, s in spec.items()]


CALIBRATED_METRICS = {
    "error_reference": "formation",
    "effort_signal": "u",
}
CONTROLLER = {"lambda1": 1.8, "lambda2": 2.9, "epsilon": 10.0, "xi1": 2.0, "xi2": 4.0}

#: The readings of the unstated choices, as overlays (docs/thesis-notes.md, section 1).
READINGS: dict[str, tuple[str, dict[str, Any]]] = {
    "reading-2026-12": (
        "The reading of December 2026, fitted by hand on Tables 3.16-3.21: uncertainty as an earth-frame "
        "acceleration, one smoothing constant 1.0, steady-state error = RMS over the last 10 s of a 60 s run.",
        {
            "uncertainty": {"frame": "earth_acceleration"},
            "controller": {"consensus_smoothing": 1.0},
            "schemes": {"centralized": {"controller": {"consensus_smoothing": 1.0}}},
            "metrics": {"steady_statistic": "rms", "steady_window": 10.0},
            "simulation": {"t_final": 60.0},
            "for_scenario": {
                "thesis/3.7.3": {"simulation": {"t_final": 100.0}},
                "thesis/4.3.3.2": {"simulation": {"t_final": 80.0}},
            },
        },
    ),
    "reading-cv": (
        "The default reading: the candidate with the best cross-validated match over chapters 3 and 4 "
        "(tools/compare_readings.py): uncertainty as a body-frame force, consensus smoothing 0.49 "
        "(centralized scheme 0.41), steady-state error = max over the last quarter (25 s) of a 100 s run.",
        {
            "uncertainty": {"frame": "body_force"},
            "controller": {"consensus_smoothing": 0.49},
            "schemes": {"centralized": {"controller": {"consensus_smoothing": 0.41}}},
            "metrics": {"steady_statistic": "max", "steady_window": 25.0},
            "simulation": {"t_final": 100.0},
            "for_scenario": {"thesis/4.3.3.2": {"simulation": {"t_final": 80.0}}},
        },
    ),
}
DEFAULT_READING = "reading-cv"


def ch3(
    name: str, title: str, description: str, section: str, tables: list[str], *, graph: str = "fig3.2", literal: bool = False
) -> dict[str, Any]:
    d = {
        "scenario": {
            "name": name,
            "title": title,
            "description": description,
            "thesis_section": section,
            "thesis_tables": tables,
        },
        "simulation": {"dt": 0.01},
        "fleet": {"vehicles": fleet(6), "initial_eta": "thesis-table-3.1", "initial_nu": "thesis-table-3.1"},
        "uncertainty": {"model": "thesis"},
        "graph": {"thesis": graph} if literal else {"thesis": graph, "pinned": "all"},
        "formation": {"shape": "thesis"},
        "reference": {"x": "15*sin(t/8)", "y": "t/3", "psi": "pi/6"},
        "controller": dict(CONTROLLER),
        "metrics": dict(CALIBRATED_METRICS),
    }
    if literal:
        d["scenario"]["notes"] = "Literal reading: the graph's pinning exactly as the text describes it."
    else:
        d["scenario"]["notes"] = (
            "Calibrated reading: every agent hears the leader (graph.pinned = 'all'); the text pins only some agents, "
            "but only uniform pinning reproduces the uniform steady-state errors of Tables 3.17-3.21."
        )
    return d


def s371() -> None:
    d = ch3(
        "thesis/3.7.1",
        "Consensus on actual states vs desired trajectories (semi-decentralized DSC)",
        "3.7.1: semi_states vs semi_desired, eta_ref = [9cos(t/9), t/3, pi/6], Table 3.1 initial states",
        "3.7.1",
        ["3.2", "3.3"],
    )
    d["reference"] = {"x": "9*cos(t/9)", "y": "t/3", "psi": "pi/6"}
    d["schemes"] = [
        {"id": "semi_desired", "label": "Desired trajectory"},
        {
            "id": "semi_states",
            "label": "States of agents",
            "controller": {"alpha1": 7.0, "alpha2": 7.0, "lambda1": 6.0, "lambda2": 11.0},
        },
    ]
    write("3.7.1", d, "Thesis 3.7.1: semi-decentralized DSC, consensus on actual states vs on desired trajectories.")


def s372() -> None:
    d = ch3(
        "thesis/3.7.2",
        "Centralized vs decentralized vs semi-decentralized DSC",
        "3.7.2: three DSC schemes, constant eta_ref = [5, 5, pi/6], zero initial states",
        "3.7.2",
        ["3.4", "3.5", "3.6", "3.7", "3.8", "3.9", "3.10"],
    )
    d["fleet"]["initial_eta"] = "zero"
    d["fleet"]["initial_nu"] = "zero"
    d["reference"] = {"x": "5", "y": "5", "psi": "pi/6"}
    d["schemes"] = [
        {"id": "semi_desired", "label": "Semi-decentralized"},
        {"id": "centralized", "label": "Centralized"},
        {"id": "decentralized", "label": "Decentralized"},
    ]
    write("3.7.2", d, "Thesis 3.7.2: quantitative comparison of centralized, decentralized and semi-decentralized DSC.")


def s373() -> None:
    d = ch3(
        "thesis/3.7.3",
        "Semi-decentralized DSC vs model-dependent coordinated tracking",
        "3.7.3: semi_desired vs MD centralized/decentralized/semi, eta_ref = [15sin(t/8), t/3, pi/6]",
        "3.7.3",
        ["3.11", "3.12", "3.13", "3.14"],
    )
    d["scenario"]["notes"] += (
        " MD gains: centralized a=15, b=30, c=30 on the Fig. 3.2 topology; decentralized the same on the leader-only "
        "graph; semi a=30, b=60, c=60 (leader weights not stated: taken equal to the neighbour weights)."
    )
    d["schemes"] = [
        {"id": "semi_desired", "label": "Semi-decentralized DSC-based"},
        {"id": "md_semi", "label": "Semi-decentralized MD-based", "md": {"a": 30.0, "b": 60.0, "c": 60.0}},
        {"id": "md_decentralized", "label": "Decentralized MD-based", "md": {"a": 15.0, "b": 30.0, "c": 30.0}},
        {"id": "md_centralized", "label": "Centralized MD-based", "md": {"a": 15.0, "b": 30.0, "c": 30.0}},
    ]
    write("3.7.3", d, "Thesis 3.7.3: semi-decentralized DSC vs the model-dependent coordinated tracking of Ren & Cao (2.6).")


def s3741(literal: bool) -> None:
    name = "thesis/3.7.4.1-literal" if literal else "thesis/3.7.4.1"
    desc = (
        "3.7.4.1 literal reading: psi_ref = 0 as printed, only agent 1 hears the leader"
        if literal
        else "3.7.4.1 (scenario 3.1): group sizes 3-7 on rings G1-G5, semi_desired vs centralized"
    )
    d = ch3(
        name,
        "Scenario 3.1: different group size",
        desc,
        "3.7.4.1",
        ["3.16", "3.17", "3.18", "3.19", "3.20", "3.21"],
        graph="G4",
        literal=literal,
    )
    d["fleet"]["initial_eta"] = "zero"
    d["fleet"]["initial_nu"] = "zero"
    d["reference"] = {"x": "15*sin(t/8)", "y": "t/3", "psi": "0" if literal else "pi/6"}
    if not literal:
        d["scenario"]["notes"] += (
            " psi_ref = pi/6: the text says 0, but the tables' psi max errors (0.42-0.52 rad from zero heading) and "
            "Table 3.20's centralized column (identical to Table 3.24, where psi_ref = pi/6) show pi/6 was simulated."
        )
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}, {"id": "centralized", "label": "Centralized"}]
    d["cases"] = [
        {"label": str(k), "description": f"{n} agents, ring G{k}", "set": {"fleet.vehicles": fleet(n), "graph.thesis": f"G{k}"}}
        for k, n in enumerate(range(3, 8), start=1)
    ]
    write("3.7.4.1-literal" if literal else "3.7.4.1", d, "Thesis 3.7.4.1 (scenario 3.1): different group sizes on ring graphs.")


def s3742(literal: bool) -> None:
    name = "thesis/3.7.4.2-literal" if literal else "thesis/3.7.4.2"
    desc = (
        "3.7.4.2 literal reading: only the first-layer agents hear the leader"
        if literal
        else "3.7.4.2 (scenario 3.2): ring / two-layer / two-layer+ topologies, semi_desired vs centralized"
    )
    d = ch3(
        name,
        "Scenario 3.2: different network topologies",
        desc,
        "3.7.4.2",
        ["3.23", "3.24", "3.25"],
        graph="3.2-case1",
        literal=literal,
    )
    d["fleet"]["initial_eta"] = "zero"
    d["fleet"]["initial_nu"] = "zero"
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}, {"id": "centralized", "label": "Centralized"}]
    descr = [
        "ring, agent 1 first layer",
        "first layer {1,4} linked to every second-layer agent",
        "case 2 plus links among the second-layer agents",
    ]
    d["cases"] = [{"label": str(k), "description": descr[k - 1], "set": {"graph.thesis": f"3.2-case{k}"}} for k in (1, 2, 3)]
    write(
        "3.7.4.2-literal" if literal else "3.7.4.2", d, "Thesis 3.7.4.2 (scenario 3.2): three network topologies of six agents."
    )


def s3743() -> None:
    d = ch3(
        "thesis/3.7.4.3",
        "Scenario 3.3: different reference trajectories",
        "3.7.4.3 (scenario 3.3): three leader trajectories of Table 3.26, semi_desired vs centralized",
        "3.7.4.3",
        ["3.27", "3.28", "3.29"],
    )
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}, {"id": "centralized", "label": "Centralized"}]
    refs = [("15*sin(t/8)", "t/3", "0"), ("2*t", "sin(t/5) + 2", "0.5"), ("cos(t/2)", "t/2", "0.5*cos(t/10)")]
    d["reference"] = dict(zip(("x", "y", "psi"), refs[0], strict=True))
    d["cases"] = [
        {
            "label": str(k),
            "description": f"eta_ref = [{x}, {y}, {p}]",
            "set": {"reference.x": x, "reference.y": y, "reference.psi": p},
        }
        for k, (x, y, p) in enumerate(refs, start=1)
    ]
    write("3.7.4.3", d, "Thesis 3.7.4.3 (scenario 3.3): three reference trajectories (Table 3.26).")


def s3744() -> None:
    d = ch3(
        "thesis/3.7.4.4",
        "Scenario 3.4: different initial values",
        "3.7.4.4 (scenario 3.4): Table 3.1 initial states x1, x10, x50/x15 (Table 3.30) on G4",
        "3.7.4.4",
        ["3.31", "3.32", "3.33"],
        graph="G4",
    )
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}, {"id": "centralized", "label": "Centralized"}]
    rows = [
        ("1", 1.0, 1.0, "Table 3.1 initial values"),
        ("2", 10.0, 10.0, "x, y and velocities of Table 3.1 times 10"),
        ("3", 50.0, 15.0, "x, y times 50 and velocities times 15"),
    ]
    d["cases"] = [
        {"label": c, "description": desc, "set": {"fleet.initial_scale_eta": se, "fleet.initial_scale_nu": sn}}
        for c, se, sn, desc in rows
    ]
    write("3.7.4.4", d, "Thesis 3.7.4.4 (scenario 3.4): different initial values (Table 3.30) on graph G4.")


def base(name: str, title: str, description: str, section: str, tables: list[str], graph: str = "fig3.2") -> dict[str, Any]:
    d = ch3(name, title, description, section, tables, graph=graph)
    d["reference"] = {"x": "15*sin(t/8)", "y": "t/3", "psi": "0"}
    d["fdi"] = {"mode": "perfect", "delay": 5.0}
    d["ftc"] = {"enabled": True, "delta1": 4.0, "delta2": 1.5}
    # Chapter 4's efforts are force-sized (tens of N, Tables 4.2-4.8), unlike chapter 3's
    # (acceleration-sized, see docs/thesis-notes.md): report the earth-frame tau_eta.
    d["metrics"]["effort_signal"] = "tau_earth"
    return d


def write(name: str, data: dict[str, Any], header: str) -> None:
    """Write one scenario with the default reading merged in (the same merge an ``include`` does)."""
    from shoal.scenarios.loader import apply_overlay

    data = apply_overlay(data, READINGS[DEFAULT_READING][1])
    data["scenario"]["notes"] = (data["scenario"].get("notes", "") + f" Reading: {DEFAULT_READING}.").strip()
    path = OUT / f"{name}.toml"
    path.write_text(f"# {header}\n# Generated by tools/make_thesis_scenarios.py.\n" + tomli_w.dumps(data))
    print("wrote", path.name)


def write_overlays() -> None:
    """Every reading as an overlay file."""
    OVERLAYS.mkdir(exist_ok=True)
    for name, (description, overlay) in READINGS.items():
        data = {"overlay": {"description": description}, **overlay}
        path = OVERLAYS / f"{name}.toml"
        path.write_text(
            f"# Reading {name!r} of the thesis' unstated choices (docs/thesis-notes.md, section 1).\n"
            '# Include it in a scenario with include = ["overlays/' + name + '"].\n'
            "# Generated by tools/make_thesis_scenarios.py.\n" + tomli_w.dumps(data)
        )
        print("wrote", f"overlays/{path.name}")


def s431() -> None:
    d = base(
        "thesis/4.3.1",
        "Semi-decentralized DSC in faulty situation without compensation",
        "4.3.1: tau_H only (no tau_C) under LOE faults on agents 1, 3, 5; three gain sets x two severity sets",
        "4.3.1",
        ["4.1"],
    )
    d["ftc"]["enabled"] = False
    d["fdi"] = {"mode": "none"}
    d["faults"] = faults({1: 0.40, 3: 0.50, 5: 0.60})
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized (tau_H only)"}]
    mid, high = {1: 0.40, 3: 0.50, 5: 0.60}, {1: 0.75, 3: 0.80, 5: 0.85}
    rows = [
        (1, 1.8, 2.9, mid),
        (2, 4.0, 6.0, mid),
        (3, 12.0, 20.0, mid),
        (4, 1.8, 2.9, high),
        (5, 5.0, 9.0, high),
        (6, 12.0, 20.0, high),
    ]
    d["cases"] = [
        {
            "label": str(c),
            "description": f"lambda1={l1}, lambda2={l2}; faults "
            + ", ".join(f"agent {a}: {int(s * 100)}%" for a, s in sev.items()),
            "set": {"controller.lambda1": l1, "controller.lambda2": l2, "faults": faults(sev)},
        }
        for c, l1, l2, sev in rows
    ]
    write("4.3.1", d, "Thesis 4.3.1: healthy controller tau_H alone under LOE faults (Table 4.1).")


def s432() -> None:
    d = base(
        "thesis/4.3.2",
        "Fault-tolerant centralized vs decentralized vs semi-decentralized DSC",
        "4.3.2: FTC schemes, LOE on agents 1 (60%), 4 (65%), 5 (60%) at 20 s, detected at 25 s",
        "4.3.2",
        ["4.2", "4.3", "4.4", "4.5", "4.6", "4.7", "4.8"],
    )
    d["faults"] = faults({1: 0.60, 4: 0.65, 5: 0.60})
    d["schemes"] = [
        {"id": "semi_desired", "label": "Semi-decentralized"},
        {"id": "centralized", "label": "Centralized"},
        {"id": "decentralized", "label": "Decentralized"},
    ]
    write("4.3.2", d, "Thesis 4.3.2: quantitative comparison of the fault-tolerant DSC schemes.")


G6_CASES = [
    ("1", "G6, random faulty agents", 6, "G6", {1: 0.85, 3: 0.80, 6: 0.75}),
    ("2", "G6, all faulty but the leader-pinned agents 2, 3", 6, "G6", {1: 0.85, 4: 0.70, 5: 0.80, 6: 0.75}),
    ("3", "G6, only the leader-pinned agents 2, 3 faulty", 6, "G6", {2: 0.80, 3: 0.85}),
    ("4", "G7, random faulty agents", 4, "G7", {1: 0.85, 3: 0.80}),
    ("5", "G7, all faulty but the leader-pinned agent 1", 4, "G7", {2: 0.85, 3: 0.80, 4: 0.70}),
    ("6", "G7, only the leader-pinned agent 1 faulty", 4, "G7", {1: 0.80}),
]


def s4331() -> None:
    d = base(
        "thesis/4.3.3.1",
        "Scenario 4.1: number of faulty agents",
        "4.3.3.1 (scenario 4.1): faulty agents on graphs G6 / G7 (Table 4.9), semi_desired vs centralized FTC",
        "4.3.3.1",
        ["4.10", "4.11"],
    )
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}, {"id": "centralized", "label": "Centralized"}]
    d["cases"] = [
        {"label": c, "description": desc, "set": {"fleet.vehicles": fleet(n), "graph.thesis": g, "faults": faults(sev)}}
        for c, desc, n, g, sev in G6_CASES
    ]
    d["faults"] = faults(G6_CASES[0][4])
    d["graph"] = {"thesis": "G6", "pinned": "all"}
    write("4.3.3.1", d, "Thesis 4.3.3.1 (scenario 4.1): different numbers of faulty agents (Table 4.9).")


def s4332() -> None:
    d = base(
        "thesis/4.3.3.2",
        "Scenario 4.2: time delay in fault detection",
        "4.3.3.2 (scenario 4.2): agents 1, 3, 6 of G6 at the Table 4.18 severities, each at its claimed largest delay",
        "4.3.3.2",
        ["4.18"],
    )
    d["graph"] = {"thesis": "G6", "pinned": "all"}
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}]
    claims = [("95", 0.95, 1.0), ("90", 0.90, 2.0), ("85", 0.85, 9.0), ("80", 0.80, 20.0)]
    d["faults"] = faults({1: 0.90, 3: 0.90, 6: 0.90})
    d["cases"] = [
        {
            "label": lab,
            "description": f"{lab}% LOE on agents 1, 3, 6, detected {delay:g} s late (Table 4.18 claims recovery)",
            "set": {"faults": faults({1: sev, 3: sev, 6: sev}), "fdi.delay": delay},
        }
        for lab, sev, delay in claims
    ]
    write("4.3.3.2", d, "Thesis 4.3.3.2 (scenario 4.2): detection delay; see `shoal tolerance` for the search.")


S433 = [
    ("1", 6, "G6", {1: 0.75, 3: 0.65, 6: 0.70}, {1: 0.50, 3: 0.35, 6: 0.35}),
    ("2", 6, "G6", {1: 0.40, 3: 0.45, 6: 0.50}, {1: 0.85, 3: 0.85, 6: 0.85}),
    ("3", 4, "G7", {2: 0.40, 3: 0.80, 4: 0.80}, {3: 0.35, 4: 0.30}),
    ("4", 4, "G7", {2: 0.45, 4: 0.35}, {2: 0.70, 3: 0.25, 4: 0.15}),
    ("5", 5, "G3", {1: 0.70, 3: 0.80, 5: 0.75}, {1: 0.15, 3: 0.20, 5: 0.10}),
    ("6", 5, "G3", {1: 0.50, 3: 0.40, 5: 0.65}, {1: 0.65, 3: 0.50, 5: 0.70}),
]


def fdi_error_scenario(
    name: str, title: str, description: str, tables: list[str], rows: list[Any], word: str, header: str
) -> None:
    """A scenario whose cases pair actual faults with what the FDI reports (Tables 4.19, 4.28)."""
    d = base(name, title, description, name.removeprefix("thesis/"), tables)
    d["schemes"] = [{"id": "semi_desired", "label": "Semi-decentralized"}, {"id": "centralized", "label": "Centralized"}]
    d["fdi"] = {"mode": "reports", "delay": 5.0, "reports": reports(rows[0][4])}
    d["faults"] = faults(rows[0][3])
    d["graph"] = {"thesis": "G6", "pinned": "all"}

    def pct(spec: dict[int, float]) -> str:
        return ", ".join(f"{a}: {int(s * 100)}%" for a, s in spec.items())

    d["cases"] = [
        {
            "label": c,
            "description": f"actual {pct(act)}; {word} {pct(est)} ({g})",
            "set": {"fleet.vehicles": fleet(n), "graph.thesis": g, "faults": faults(act), "fdi.reports": reports(est)},
        }
        for c, n, g, act, est in rows
    ]
    write(name.removeprefix("thesis/"), d, header)


def s4333() -> None:
    fdi_error_scenario(
        "thesis/4.3.3.3",
        "Scenario 4.3: error in the estimated fault severity",
        "4.3.3.3 (scenario 4.3): under- and over-estimated severities (Table 4.19), semi_desired vs centralized FTC",
        ["4.20", "4.21", "4.22", "4.23", "4.24", "4.25", "4.26", "4.27"],
        S433,
        "estimated",
        "Thesis 4.3.3.3 (scenario 4.3): error in the estimation of the fault severity (Table 4.19).",
    )


S434 = [
    ("1", 6, "G6", {1: 0.85, 2: 0.75, 6: 0.50}, {1: 0.85, 2: 0.75, 4: 0.50}),
    ("2", 6, "G6", {1: 0.80, 2: 0.45, 6: 0.50}, {1: 0.80, 3: 0.45, 4: 0.50}),
    ("3", 6, "G6", {1: 0.40, 2: 0.48, 6: 0.50}, {5: 0.40, 3: 0.48, 4: 0.50}),
    ("4", 4, "G7", {3: 0.75, 4: 0.35}, {3: 0.75, 1: 0.35}),
    ("5", 4, "G7", {3: 0.50, 4: 0.45}, {2: 0.50, 1: 0.45}),
]


def s4334() -> None:
    fdi_error_scenario(
        "thesis/4.3.3.4",
        "Scenario 4.4: error in the fault isolation decision",
        "4.3.3.4 (scenario 4.4): healthy agents reported faulty and faulty ones missed (Table 4.28)",
        ["4.29", "4.30", "4.31", "4.32", "4.33"],
        S434,
        "reported",
        "Thesis 4.3.3.4 (scenario 4.4): error in the fault isolation decision (Table 4.28).",
    )


if __name__ == "__main__":
    write_overlays()
    s371()
    s372()
    s373()
    s3741(literal=False)
    s3741(literal=True)
    s3742(literal=False)
    s3742(literal=True)
    s3743()
    s3744()
    s431()
    s432()
    s4331()
    s4332()
    s4333()
    s4334()
