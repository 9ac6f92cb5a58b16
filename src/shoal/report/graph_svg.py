"""The communication graph with the virtual leader as a small inline SVG."""

from __future__ import annotations

import math
from collections.abc import Sequence
from html import escape

from shoal.report.data import CaseInfo


def graph_svg(info: CaseInfo, size: int = 300, faulty: Sequence[int] = ()) -> str:
    """SVG of the graph: the leader L in the centre, agents on a circle.

    Edge ``j -> i`` (i receives from j) is drawn with an arrow head at ``i``; an
    undirected pair is one line without arrows.  Pinned agents (a_i0 > 0) get a
    dashed arrow from L and a double ring; faulty agents are red.
    """
    n = info.n_agents
    c = size / 2
    rad = size / 2 - 34
    node_r = 13
    pos = {
        i: (c + rad * math.sin(2 * math.pi * (i - 1) / n), c - rad * math.cos(2 * math.pi * (i - 1) / n)) for i in range(1, n + 1)
    }
    if n == 1:
        pos[1] = (c, c - rad)
    lead = (c, c)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="graph" width="{size}" height="{size}" viewBox="0 0 {size} {size}" '
        f'role="img" aria-label="communication graph {escape(info.graph_name)}">',
        "<defs>"
        '<marker id="arr" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto-start-reverse">'
        '<path d="M0,0 L10,5 L0,10 z" fill="#555"/></marker>'
        '<marker id="arrL" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto">'
        '<path d="M0,0 L10,5 L0,10 z" fill="#1565c0"/></marker></defs>',
    ]

    def shorten(p: tuple[float, float], q: tuple[float, float], r0: float, r1: float) -> tuple[float, float, float, float]:
        dx, dy = q[0] - p[0], q[1] - p[1]
        d = math.hypot(dx, dy) or 1.0
        return p[0] + dx * r0 / d, p[1] + dy * r0 / d, q[0] - dx * r1 / d, q[1] - dy * r1 / d

    pairs = {(j, i) for j, i, _ in info.edges}
    drawn: set[tuple[int, int]] = set()
    for j, i, w in info.edges:
        if (i, j) in drawn:
            continue
        both = (i, j) in pairs
        x0, y0, x1, y1 = shorten(pos[j], pos[i], node_r + 1, node_r + 2)
        marker = "" if both else ' marker-end="url(#arr)"'
        title = f"{j} ↔ {i}" if both else f"{j} → {i} (agent {i} hears {j})"
        parts.append(
            f'<line class="edge" x1="{x0:.1f}" y1="{y0:.1f}" x2="{x1:.1f}" y2="{y1:.1f}" '
            f'stroke="#555" stroke-width="1.4"{marker}>'
            f"<title>{escape(title)}, weight {w:g}</title></line>"
        )
        drawn.add((j, i))
    for i, a0 in enumerate(info.pinning, start=1):
        if a0 > 0:
            x0, y0, x1, y1 = shorten(lead, pos[i], 16, node_r + 5)
            parts.append(
                f'<line class="pin" x1="{x0:.1f}" y1="{y0:.1f}" x2="{x1:.1f}" y2="{y1:.1f}" stroke="#1565c0" '
                f'stroke-width="1.2" stroke-dasharray="4,3" marker-end="url(#arrL)"><title>leader → {i} (pinned, a_i0 = {a0:g})'
                "</title></line>"
            )
    parts.append(
        f'<rect x="{c - 15}" y="{c - 15}" width="30" height="30" rx="4" fill="#1565c0"><title>virtual leader</title></rect>'
        f'<text x="{c}" y="{c + 5}" text-anchor="middle" font-size="13" fill="#fff" font-weight="bold">L</text>'
    )
    for i in range(1, n + 1):
        x, y = pos[i]
        fill = "#ffcdd2" if i in faulty else "#fff"
        stroke = "#c62828" if i in faulty else "#333"
        if info.pinning[i - 1] > 0:
            parts.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{node_r + 4}" fill="none" stroke="#1565c0" stroke-width="1.2"/>')
        vehicle = info.vehicles[i - 1]
        tip = f"agent {i}: {vehicle}" + (" (pinned)" if info.pinning[i - 1] > 0 else "") + (" (faulty)" if i in faulty else "")
        parts.append(
            f'<circle class="agent" cx="{x:.1f}" cy="{y:.1f}" r="{node_r}" fill="{fill}" stroke="{stroke}" stroke-width="1.6">'
            f"<title>{escape(tip)}</title></circle>"
            f'<text x="{x:.1f}" y="{y + 4.5:.1f}" text-anchor="middle" font-size="12">{i}</text>'
        )
    parts.append("</svg>")
    return "".join(parts)
