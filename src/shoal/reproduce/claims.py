"""The thesis' qualitative claims (3.7, 4.3), checked on shoal's runs.

Each claim is a sentence paraphrased from the thesis with the section it
comes from, and a test on the metrics of the bundled scenario; it reports
whether it holds and the numbers behind the verdict.  "Team" values are the
RMS over agents (and dofs where stated), as in the thesis' team tables.

"A is lower than B" holds only when A is lower by more than
:data:`CLAIM_MARGIN` of B (never within rounding); the evidence prints the
margin found, ``(B - A) / |B|``, for every comparison.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from shoal.metrics.definitions import team_rms
from shoal.reproduce.compare import ABS_FLOOR
from shoal.study.runner import RunOutcome

Outcomes = dict[tuple[str, str], RunOutcome]

#: Relative margin by which A must be below B for "A is lower than B" to hold.
CLAIM_MARGIN = 0.01


def margin(a: float, b: float) -> float:
    """How much lower ``a`` is than ``b``, relative to ``b``: (b - a) / |b| (NaN if undefined)."""
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return math.nan
    return (b - a) / abs(b)


def lower(a: float, b: float) -> bool:
    """``a`` is lower than ``b`` by more than :data:`CLAIM_MARGIN`."""
    m = margin(a, b)
    return math.isfinite(m) and m > CLAIM_MARGIN


def _chain(vals: dict[str, float], order: Sequence[str]) -> tuple[bool, str]:
    """Does ``vals[order[0]] < vals[order[1]] < ...`` hold with the margin; and the margins found."""
    pairs = list(itertools.pairwise(order))
    ok = all(lower(vals[a], vals[b]) for a, b in pairs)
    return ok, "; margins " + ", ".join(f"{a} < {b}: {margin(vals[a], vals[b]):+.1%}" for a, b in pairs)


@dataclass(frozen=True)
class ClaimResult:
    """One checked claim."""

    section: str
    claim: str
    holds: bool | None  # None: could not be evaluated (a run diverged or is missing)
    evidence: str


def _team(o: RunOutcome, metric: str, dofs: slice | list[int] = slice(None)) -> float:
    v = o.metrics[metric][:, dofs]
    return float(team_rms(np.asarray(v).reshape(-1), axis=0))


def _team_recovery(o: RunOutcome, faulty: list[int]) -> float:
    """The thesis' team recovery time: RMS over the faulty agents' cells, its "~0" cells left out (Table 4.11)."""
    v = np.asarray(o.metrics["recovery_time"][faulty], dtype=float).reshape(-1)
    v = v[~(np.abs(v) <= ABS_FLOOR["recovery_time"])]
    return float(team_rms(v, axis=0)) if v.size else math.nan


def _fmt(d: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.3g}" for k, v in d.items())


def _order(
    outs: Outcomes, case: str, schemes: Sequence[str], metric: str, dofs: slice | list[int] = slice(None)
) -> tuple[bool, str]:
    vals = {s: _team(outs[(case, s)], metric, dofs) for s in schemes}
    ok, ms = _chain(vals, schemes)
    return ok, f"{metric} (team RMS): {_fmt(vals)}{ms}"


def _c372(outs: Outcomes) -> list[ClaimResult]:
    cen, dec, semi = "centralized", "decentralized", "semi_desired"
    out = []
    ok, ev = _order(outs, "", [cen, dec, semi], "settling_time")
    out.append(ClaimResult("3.7.2", "settling times: centralized < decentralized < semi-decentralized", ok, ev))
    ok, ev = _order(outs, "", [cen, dec, semi], "steady_state_error", [0, 1])
    out.append(ClaimResult("3.7.2", "x, y steady-state errors: centralized < decentralized < semi-decentralized", ok, ev))
    ok, ev = _order(outs, "", [cen, semi, dec], "max_error", [0, 1])
    out.append(ClaimResult("3.7.2", "max position errors: centralized < semi-decentralized < decentralized", ok, ev))
    vals = {s: _team(outs[("", s)], "max_abs_control_effort") for s in (cen, semi, dec)}
    ok, ms = _chain(vals, [dec, semi, cen])
    out.append(
        ClaimResult(
            "3.7.2",
            "max control effort: centralized > semi-decentralized > decentralized",
            ok,
            f"max_abs_control_effort: {_fmt(vals)}{ms}",
        )
    )
    return out


def _c371(outs: Outcomes) -> list[ClaimResult]:
    d, s = ("", "semi_desired"), ("", "semi_states")
    ev_ss = {k[1]: _team(outs[k], "steady_state_error") for k in (d, s)}
    ev_ce = {k[1]: _team(outs[k], "max_abs_control_effort") for k in (d, s)}
    return [
        ClaimResult(
            "3.7.1",
            "steady-state errors lower with consensus on desired trajectories than on actual states",
            lower(ev_ss["semi_desired"], ev_ss["semi_states"]),
            f"steady_state_error: {_fmt(ev_ss)}; margin {margin(ev_ss['semi_desired'], ev_ss['semi_states']):+.1%}",
        ),
        ClaimResult(
            "3.7.1",
            "consensus on actual states needs much more control effort",
            ev_ce["semi_states"] > 1.5 * ev_ce["semi_desired"],
            f"max_abs_control_effort: {_fmt(ev_ce)}",
        ),
    ]


def _c373(outs: Outcomes) -> list[ClaimResult]:
    mds = ("md_semi", "md_decentralized", "md_centralized")
    ts = {s: _team(outs[("", s)], "settling_time") for s in ("semi_desired", *mds)}
    ce = {s: _team(outs[("", s)], "max_abs_control_effort") for s in ("semi_desired", *mds)}

    def vs_all(d: dict[str, float]) -> tuple[bool, str]:
        ok = all(lower(d["semi_desired"], d[m]) for m in mds)
        return ok, "; margins " + ", ".join(f"vs {m}: {margin(d['semi_desired'], d[m]):+.1%}" for m in mds)

    ok_ts, m_ts = vs_all(ts)
    ok_ce, m_ce = vs_all(ce)
    ok_md, m_md = _chain(ts, ["md_centralized", "md_decentralized", "md_semi"])
    return [
        ClaimResult(
            "3.7.3",
            "the DSC semi-decentralized scheme settles faster than every model-dependent scheme",
            ok_ts,
            f"settling_time: {_fmt(ts)}{m_ts}",
        ),
        ClaimResult(
            "3.7.3",
            "the DSC semi-decentralized scheme needs less control effort than every model-dependent scheme",
            ok_ce,
            f"max_abs_control_effort: {_fmt(ce)}{m_ce}",
        ),
        ClaimResult(
            "3.7.3",
            "among the MD schemes the centralized one settles fastest, the semi-decentralized one slowest",
            ok_md,
            f"settling_time: {_fmt(ts)}{m_md}",
        ),
    ]


def _c3741(outs: Outcomes) -> list[ClaimResult]:
    cases = sorted({c for c, _ in outs})
    me = {c: (_team(outs[(c, "semi_desired")], "max_error"), _team(outs[(c, "centralized")], "max_error")) for c in cases}
    ok = all(lower(c, s) for s, c in me.values())
    ev = "; ".join(f"case {k}: semi {s:.3g} vs centralized {c:.3g} (margin {margin(c, s):+.1%})" for k, (s, c) in me.items())
    return [
        ClaimResult(
            "3.7.4.1",
            "max errors of the semi-decentralized scheme are (slightly) higher than the centralized ones in every case",
            ok,
            ev,
        )
    ]


def _c432(outs: Outcomes) -> list[ClaimResult]:
    cen, dec, semi = "centralized", "decentralized", "semi_desired"
    me = {s: _team(outs[("", s)], "max_error_after_fault") for s in (cen, semi, dec)}
    rt = {s: _team_recovery(outs[("", s)], [0, 3, 4]) for s in (cen, semi, dec)}
    ok_me, m_me = _chain(me, [cen, semi, dec])
    ok_rt, m_rt = _chain(rt, [cen, semi, dec])
    out = [
        ClaimResult(
            "4.3.2",
            "max error after the fault: centralized < semi-decentralized < decentralized",
            ok_me,
            f"max_error_after_fault: {_fmt(me)}{m_me}",
        ),
        ClaimResult(
            "4.3.2",
            "recovery after tau_C: centralized fastest, then semi-decentralized, then decentralized",
            ok_rt,
            f"recovery_time (team RMS over the faulty agents' cells, '~0' cells left out): {_fmt(rt)}{m_rt}",
        ),
    ]
    faulty = [0, 3, 4]  # agents 1, 4, 5
    healthy = [1, 2, 5]
    for s in (semi,):
        m = outs[("", s)].metrics["max_error_after_fault"]
        y_least = all(lower(m[a, 1], m[a, 0]) and lower(m[a, 1], m[a, 2]) for a in faulty)
        out.append(
            ClaimResult(
                "4.3.2",
                "y is the channel least affected by the faults (faulty agents)",
                y_least,
                "max_error_after_fault x/y/psi of agents 1, 4, 5: "
                + "; ".join(f"{a + 1}: {m[a, 0]:.3g}/{m[a, 1]:.3g}/{m[a, 2]:.3g}" for a in faulty),
            )
        )
        hm, fm = float(np.max(m[healthy, :2])), float(np.max(m[faulty, :2]))
        out.append(
            ClaimResult(
                "4.3.2",
                "fault-free agents are barely affected (their errors after t_f stay well below the faulty agents')",
                hm < 0.5 * fm,
                f"max position error after t_f: fault-free agents {hm:.3g} m, faulty agents {fm:.3g} m",
            )
        )
    return out


def _c431(outs: Outcomes) -> list[ClaimResult]:
    st = {c: outs[(c, "semi_desired")].result.status for c in ("1", "2", "3", "4", "5", "6")}
    return [
        ClaimResult(
            "4.3.1",
            "tau_H alone with low gains and high severities (case 4) goes unstable",
            st["4"] != "ok",
            f"status per case: {st}",
        ),
        ClaimResult(
            "4.3.1",
            "with medium severities (cases 1-3) tau_H alone keeps the fleet bounded",
            all(st[c] == "ok" for c in ("1", "2", "3")),
            f"status per case: {st}",
        ),
    ]


def _semi_vs_central(section: str, outs: Outcomes, metric: str, what: str) -> ClaimResult:
    cases = sorted({c for c, _ in outs})
    vals = {c: (_team(outs[(c, "semi_desired")], metric), _team(outs[(c, "centralized")], metric)) for c in cases}
    ok = all(lower(cen, semi) for semi, cen in vals.values())
    ev = "; ".join(f"case {k}: semi {a:.3g} vs centralized {b:.3g} (margin {margin(b, a):+.1%})" for k, (a, b) in vals.items())
    return ClaimResult(
        section, f"{what}: the centralized scheme is (slightly) lower than the semi-decentralized one in every case", ok, ev
    )


def _recovers_everywhere(section: str, outs: Outcomes, band: float = 0.5) -> ClaimResult:
    finals = {}
    for (case, scheme), o in outs.items():
        if scheme != "semi_desired":
            continue
        if not o.ok:
            finals[case] = math.inf
            continue
        r = o.result
        e = np.abs(r.error("formation")[r.t >= r.t[-1] - 10.0])
        finals[case] = float(e.max())
    ok = all(v <= band for v in finals.values())
    ev = "max |formation error| over the last 10 s: " + ", ".join(f"case {c}: {v:.3g}" for c, v in sorted(finals.items()))
    return ClaimResult(
        section, f"the semi-decentralized scheme recovers / keeps formation in every case (error < {band:g} at the end)", ok, ev
    )


def _c3742(outs: Outcomes) -> list[ClaimResult]:
    return [_semi_vs_central("3.7.4.2", outs, "max_error", "max errors")]


def _c3743(outs: Outcomes) -> list[ClaimResult]:
    return [
        _semi_vs_central("3.7.4.3", outs, "steady_state_error", "steady-state errors"),
        _recovers_everywhere("3.7.4.3", outs),
    ]


def _c3744(outs: Outcomes) -> list[ClaimResult]:
    return [_recovers_everywhere("3.7.4.4", outs)]


def _c4331(outs: Outcomes) -> list[ClaimResult]:
    return [
        _semi_vs_central("4.3.3.1", outs, "max_error_after_fault", "max errors after the fault"),
        _recovers_everywhere("4.3.3.1", outs),
    ]


def _c4333(outs: Outcomes) -> list[ClaimResult]:
    return [_recovers_everywhere("4.3.3.3", outs)]


def _c4334(outs: Outcomes) -> list[ClaimResult]:
    return [_recovers_everywhere("4.3.3.4", outs)]


CLAIMS: dict[str, Callable[[Outcomes], list[ClaimResult]]] = {
    "thesis/3.7.1": _c371,
    "thesis/3.7.2": _c372,
    "thesis/3.7.3": _c373,
    "thesis/3.7.4.1": _c3741,
    "thesis/4.3.1": _c431,
    "thesis/4.3.2": _c432,
    "thesis/3.7.4.2": _c3742,
    "thesis/3.7.4.3": _c3743,
    "thesis/3.7.4.4": _c3744,
    "thesis/4.3.3.1": _c4331,
    "thesis/4.3.3.3": _c4333,
    "thesis/4.3.3.4": _c4334,
}


def check_claims(scenario: str, outcomes: Sequence[RunOutcome]) -> list[ClaimResult]:
    """Evaluate the claims of one bundled thesis scenario (none for others)."""
    fn = CLAIMS.get(scenario)
    if fn is None:
        return []
    outs = {(o.case, o.scheme): o for o in outcomes}
    try:
        return fn(outs)
    except KeyError as exc:  # a diverged run has no metrics
        return [ClaimResult(scenario.removeprefix("thesis/"), "claims of this section", None, f"not evaluated: missing {exc}")]
