"""Names, units and colours shared by every figure (static PNGs and the HTML report).

One name per signal: the tracking error is ``e`` (earth frame, m, m, rad), the
auxiliary control is ``u`` (m/s², m/s², rad/s²), the body-frame thrust is ``τ``
(surge N, sway N, yaw N m) and its earth-frame form ``τ_η`` (N, N, N m).
Figures, tables and the report take their labels from here, so a signal keeps
its name and unit everywhere.
"""

from __future__ import annotations

from typing import Final

SCHEME_COLOURS: Final = {
    "semi_desired": "#1f77b4",
    "centralized": "#d62728",
    "decentralized": "#2ca02c",
    "semi_states": "#ff7f0e",
    "md_centralized": "#9467bd",
    "md_decentralized": "#8c564b",
    "md_semi": "#e377c2",
}
SCHEME_LABELS: Final = {
    "semi_desired": "Semi-decentralized (desired)",
    "centralized": "Centralized",
    "decentralized": "Decentralized",
    "semi_states": "Semi-decentralized (states)",
    "md_centralized": "MD centralized",
    "md_decentralized": "MD decentralized",
    "md_semi": "MD semi-decentralized",
}
#: matplotlib's tab10, used for agents everywhere (agent k gets AGENT_COLOURS[(k - 1) % 10])
AGENT_COLOURS: Final = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
FAULT_COLOUR: Final = "#c62828"
DETECT_COLOUR: Final = "#ef6c00"

ERROR_NAMES: Final = ("e_x", "e_y", "e_ψ")
ERROR_UNITS: Final = ("m", "m", "rad")
#: per effort signal: (symbol, what it is, per-dof names, per-dof units)
EFFORT_NAMES: Final = {
    "tau_body": ("τ", "body-frame thrust", ("τ_surge", "τ_sway", "τ_yaw"), ("N", "N", "N m")),
    "tau_earth": ("τ_η", "earth-frame thrust R(ψ)τ", ("τ_η,x", "τ_η,y", "τ_η,ψ"), ("N", "N", "N m")),
    "u": ("u", "auxiliary control (acceleration)", ("u_x", "u_y", "u_ψ"), ("m/s²", "m/s²", "rad/s²")),
}
EFFORT_UNITS: Final = {k: v[3] for k, v in EFFORT_NAMES.items()}
THRUST_NAMES: Final = EFFORT_NAMES["tau_body"][2]
THRUST_UNITS: Final = EFFORT_NAMES["tau_body"][3]


def agent_colour(agent: int) -> str:
    """Colour of 1-based ``agent`` (matplotlib's tab10, as in every figure)."""
    return AGENT_COLOURS[(agent - 1) % len(AGENT_COLOURS)]


def scheme_label(scheme: str, label: str = "") -> str:
    """The label a scenario gave its scheme, else the scheme's long name."""
    return label if label and label != scheme else SCHEME_LABELS.get(scheme, scheme)


def effort_title(signal: str) -> str:
    """ "Control effort u (auxiliary control (acceleration))" and the like."""
    sym, what, _, _ = EFFORT_NAMES[signal]
    return f"Control effort {sym}: {what}"
