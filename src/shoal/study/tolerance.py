"""Tolerance analyses of the fault-tolerant schemes (thesis 4.3.3.2-4.3.3.4).

Each analysis searches, by a coarse sweep refined by bisection, for the
boundary between "recovered" and "not recovered" runs of a scenario case:

* ``detection_delay``: for each fault severity, the largest detection delay
  t_c - t_f after which the fleet still recovers (Table 4.18);
* ``severity_error``: the largest relative over- and under-estimation of
  the severity the fleet tolerates (4.3.3.3 claims 50 % and 70 %);
* ``isolation``: the estimated severity above which a *healthy* agent
  wrongly reported faulty destabilizes the fleet (4.3.3.4 claims 50 %).

"Recovered" is a stated criterion (:class:`RecoveryCriterion`): the run does
not diverge, and from ``t_c + settle_within`` to the end every agent's
error stays below ``band`` (m for x, y; rad for psi).  Each boundary is
computed at the scenario's step dt and at dt/2 (or with the adaptive
solver), so a result that depends on the integration is visible.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import load_raw
from shoal.sim.result import Result
from shoal.sim.simulate import simulate

Vary = Literal["detection_delay", "severity_error", "isolation"]


@dataclass(frozen=True)
class RecoveryCriterion:
    """When a faulty run counts as recovered.

    Parameters
    ----------
    band
        Largest |error| allowed at the end (m for x, y; rad for psi).
    settle_within
        Time after t_c by which the error must be inside the band and stay there (s).
    error_reference
        ``"formation"`` (z1 - (z0 + sigma)) or ``"desired"`` (z1 - z1d).
    """

    band: float = 0.5
    settle_within: float = 30.0
    error_reference: Literal["formation", "desired"] = "formation"

    def recovered(self, result: Result, t_detect: float) -> bool:
        """Apply the criterion to a run."""
        if result.status != "ok":
            return False
        t_from = t_detect + self.settle_within
        if result.t[-1] < t_from:
            raise ValueError(
                f"the run ends at {result.t[-1]:g} s, before t_c + settle_within = {t_from:g} s; "
                "lengthen simulation.t_final or shorten --within"
            )
        e = np.abs(result.error(self.error_reference)[result.t >= t_from])
        return bool(np.all(np.isfinite(e)) and e.max() <= self.band)


@dataclass(frozen=True)
class PublishedLimit:
    """A tolerance limit as the thesis publishes it.

    ``value`` is ``inf`` where the thesis reports no limit; ``unit`` is
    ``"s"`` or ``""`` (a fraction).
    """

    value: float
    unit: str
    printed: str
    source: str

    def text(self) -> str:
        """``"1 s (Table 4.18)"``, ``"no limit (Table 4.18)"``, ``"50 % (4.3.3.3)"``."""
        if not np.isfinite(self.value):
            return f"no limit ({self.source})"
        val = f"{self.value:g} s" if self.unit == "s" else f"{self.value:.0%}"
        return f"{val} ({self.source})"


#: Published limits: Table 4.18 (also in ``reproduce/thesis_tables.csv``, which a test checks against this),
#: 4.3.3.3 ("up to 50 % error ... overestimated ... up to 70 % ... underestimated") and
#: 4.3.3.4 ("a fault-free agent diagnosed as faulty with faults higher than 50 %: unstable").
THESIS_DELAY_LIMITS = {
    0.95: PublishedLimit(1.0, "s", "up to 1 sec", "Table 4.18"),
    0.90: PublishedLimit(2.0, "s", "up to 2 sec", "Table 4.18"),
    0.85: PublishedLimit(9.0, "s", "up to 9 sec", "Table 4.18"),
    0.80: PublishedLimit(float("inf"), "s", "No limit", "Table 4.18"),
}
THESIS_SEVERITY_LIMITS = {
    "over": PublishedLimit(0.5, "", "up to 50% error when overestimated", "4.3.3.3"),
    "under": PublishedLimit(0.7, "", "up to 70% of error when underestimated", "4.3.3.3"),
}
THESIS_ISOLATION_LIMIT = PublishedLimit(0.5, "", "unstable above 50% for a fault-free agent diagnosed faulty", "4.3.3.4")


@dataclass(frozen=True)
class Boundary:
    """One row of a tolerance table.

    ``boundary`` is in ``unit`` (``"s"`` for a delay, ``""`` for a fraction);
    ``thesis`` is the published limit of the same quantity, if any.
    """

    analysis: str
    parameter: str
    condition: str
    dt: str
    boundary: float
    recovered_at_boundary: bool
    searched_range: tuple[float, float]
    runs: int
    note: str = ""
    unit: str = ""
    thesis: PublishedLimit | None = None
    #: What a success is called in :meth:`text`: ``"recovery"`` (a fault-tolerant run recovers) or
    #: ``"survival"`` (a run through a network keeps its formation)
    wording: Literal["recovery", "survival"] = "recovery"

    @property
    def result(self) -> str:
        """``"limit"``, ``"no limit found"`` (recovered over the whole searched range) or ``"not recovered"``.

        ``"not recovered"``: not even at the start of the searched range.
        """
        if not self.recovered_at_boundary:
            return "not recovered"
        return "no limit found" if self.boundary >= self.searched_range[1] else "limit"

    def text(self) -> str:
        """The boundary as read: ``"2.75 s"``, ``"38 %"``, ``"no limit found (up to 20 s searched)"``."""

        def val(x: float) -> str:
            return f"{x:.3g} s" if self.unit == "s" else f"{x:.1%}"

        if self.result == "no limit found":
            return f"no limit found (up to {val(self.searched_range[1])} searched)"
        if self.result == "not recovered":
            fails = "not recovered" if self.wording == "recovery" else "fails"
            return f"{fails} even at {val(self.searched_range[0])}"
        return val(self.boundary)


def _case_raw(raw: dict[str, Any], case: str | None) -> dict[str, Any]:
    base = {k: copy.deepcopy(v) for k, v in raw.items() if k != "cases"}
    cases = raw.get("cases") or []
    if case is None:
        if cases:
            case = str(cases[0]["label"])
        else:
            return base
    for c in cases:
        if str(c["label"]) == case:
            from shoal.scenarios.loader import set_dotted

            for k, v in c.get("set", {}).items():
                set_dotted(base, k, v, source="tolerance", where=f"cases.{case}")
            return base
    raise ValueError(f"case {case!r} not found; cases are {', '.join(str(c['label']) for c in cases)}")


def _run_one(raw: dict[str, Any], crit: RecoveryCriterion, dt: float | None, integrator: str | None) -> tuple[bool, Result]:
    data = copy.deepcopy(raw)
    data.setdefault("simulation", {})
    if dt is not None:
        data["simulation"]["dt"] = dt
    if integrator is not None:
        data["simulation"]["integrator"] = integrator
    data["schemes"] = data.get("schemes", [{"id": "semi_desired"}])[:1]
    loaded = load_raw(data, "tolerance")
    run = build_runs(loaded.cases[0].spec, loaded.source)[0]
    res = simulate(run.problem, integrator=run.integrator, record_every=max(1, run.record_every), divergence_threshold=1e4)
    t_detect = run.problem.metadata.get("t_detect")
    if t_detect is None:
        t_detect = run.problem.metadata.get("t_fault", 0.0)
    return crit.recovered(res, float(t_detect)), res  # type: ignore[arg-type]


def _search(
    ok: Callable[[float], bool], lo: float, hi: float, grid: int, tol: float, again: str = "recovers"
) -> tuple[float, bool, int, str]:
    """Largest x such that ok holds on every grid point from lo up to x, refined by bisection.

    The whole grid is swept (the outcome need not be monotone: a fault-tolerant
    run can fail at one delay and recover at a longer one); bisection then
    refines the boundary between the last success of the initial run of
    successes and the first failure.  Returns ``(boundary, any_success, runs,
    note)``; the note reports non-monotone outcomes (``"<again> again at ..."``).
    """
    xs = [float(x) for x in np.linspace(lo, hi, grid)]
    res = [ok(x) for x in xs]
    n = len(xs)
    if not res[0]:
        later = [x for x, r in zip(xs, res, strict=True) if r]
        return lo, False, n, (f"{again} again at {', '.join(f'{x:g}' for x in later)}" if later else "")
    k = next((i for i, r in enumerate(res) if not r), None)
    if k is None:
        return hi, True, n, ""
    a, b = xs[k - 1], xs[k]
    while b - a > tol:
        m = 0.5 * (a + b)
        n += 1
        if ok(m):
            a = m
        else:
            b = m
    later = [x for x, r in zip(xs[k:], res[k:], strict=True) if r]
    note = f"non-monotone: {again} again at {', '.join(f'{x:g}' for x in later)}" if later else ""
    return a, True, n, note


def analyse(
    raw: dict[str, Any],
    vary: Vary,
    *,
    case: str | None = None,
    criterion: RecoveryCriterion | None = None,
    severities: Sequence[float] = (0.80, 0.85, 0.90, 0.95),
    max_delay: float = 20.0,
    grid: int = 21,
    tol: float = 0.1,
    refine: Literal["half_dt", "adaptive"] = "half_dt",
    progress: Callable[[str], None] | None = None,
) -> list[Boundary]:
    """Run one tolerance analysis on a scenario case; return the boundaries found."""
    crit = criterion or RecoveryCriterion()
    base = _case_raw(raw, case)
    dt0 = float(base.get("simulation", {}).get("dt", 0.01))
    resolutions: list[tuple[str, float | None, str | None]] = [(f"dt={dt0:g}", dt0, "rk4")]
    if refine == "half_dt":
        resolutions.append((f"dt={dt0 / 2:g}", dt0 / 2, "rk4"))
    else:
        resolutions.append(("adaptive DOP853", dt0, "DOP853"))
    out: list[Boundary] = []
    faults0 = base.get("faults", [])
    if not faults0:
        raise ValueError("the scenario case has no [[faults]]; a tolerance analysis needs faulty agents")

    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)

    for label, dt, integ in resolutions:
        if vary == "detection_delay":
            for sev in severities:
                b, found, n, note = _search(_probe(base, crit, dt, integ, say, label, "delay", sev), 0.0, max_delay, grid, tol)
                if not found:
                    note = "; ".join(x for x in ("not recovered even with zero delay", note) if x)
                elif b >= max_delay:
                    note = f"recovered for every delay up to {max_delay:g} s (no limit found)"
                out.append(
                    Boundary(
                        vary,
                        "max detection delay (s)",
                        f"severity {sev:.0%}",
                        label,
                        b,
                        found,
                        (0.0, max_delay),
                        n,
                        note,
                        "s",
                        THESIS_DELAY_LIMITS.get(round(sev, 4)),
                    )
                )
        elif vary == "severity_error":
            for direction in ("over", "under"):
                b, found, n, note = _search(_probe(base, crit, dt, integ, say, label, direction, 0.0), 0.0, 0.99, grid, tol / 10)
                out.append(
                    Boundary(
                        vary,
                        f"largest relative {direction}-estimation",
                        "all faulty agents",
                        label,
                        b,
                        found,
                        (0.0, 0.99),
                        n,
                        note,
                        "",
                        THESIS_SEVERITY_LIMITS[direction],
                    )
                )
        else:
            faulty = {int(f["agent"]) for f in faults0}
            n_agents = len(base["fleet"]["vehicles"])
            healthy = [a for a in range(1, n_agents + 1) if a not in faulty]
            if not healthy:
                raise ValueError("every agent is faulty; an isolation analysis needs a healthy agent to misreport")
            wrong = healthy[0]
            b, found, n, note = _search(
                _probe(base, crit, dt, integ, say, label, "isolation", float(wrong)), 0.0, 0.99, grid, tol / 10
            )
            out.append(
                Boundary(
                    vary,
                    "largest tolerated false-alarm severity",
                    f"healthy agent {wrong} reported faulty",
                    label,
                    b,
                    found,
                    (0.0, 0.99),
                    n,
                    note,
                    "",
                    THESIS_ISOLATION_LIMIT,
                )
            )
    return out


def _probe(
    base: dict[str, Any],
    crit: RecoveryCriterion,
    dt: float | None,
    integ: str | None,
    say: Callable[[str], None],
    label: str,
    mode: str,
    arg: float,
) -> Callable[[float], bool]:
    """A predicate x -> recovered, for one analysis mode.

    ``mode``: ``"delay"`` (x = detection delay, arg = severity), ``"over"`` /
    ``"under"`` (x = relative estimation error), ``"isolation"`` (x = the
    severity reported for the healthy agent ``arg``).
    """

    def ok(x: float) -> bool:
        data = copy.deepcopy(base)
        delay0 = float(dict(data.get("fdi", {})).get("delay", 0.0))
        if mode == "delay":
            for f in data["faults"]:
                f["severity"] = arg
            data["fdi"] = {"mode": "perfect", "delay": x}
            say(f"{label}: severity {arg:.0%}, delay {x:.2f} s")
        elif mode in ("over", "under"):
            reps = []
            for f in data["faults"]:
                sev = float(f.get("severity", 0.0))
                est = sev * (1 + x) if mode == "over" else sev * (1 - x)
                reps.append({"agent": f["agent"], "severity": min(est, 0.99)})
            data["fdi"] = {"mode": "reports", "delay": delay0, "reports": reps}
            say(f"{label}: {mode}-estimation by {x:.0%}")
        else:
            reps = [{"agent": f["agent"], "severity": float(f.get("severity", 0.0))} for f in data["faults"]]
            reps.append({"agent": int(arg), "severity": x})
            data["fdi"] = {"mode": "reports", "delay": delay0, "reports": reps}
            say(f"{label}: healthy agent {int(arg)} reported {x:.0%} faulty")
        return _run_one(data, crit, dt, integ)[0]

    return ok


TOLERANCE_COLUMNS = (
    "analysis",
    "parameter",
    "condition",
    "dt",
    "boundary",
    "unit",
    "result",
    "recovered_at_boundary",
    "searched_from",
    "searched_to",
    "thesis_limit",
    "thesis_source",
    "runs",
    "note",
)


def boundary_rows(rows: Sequence[Boundary]) -> list[dict[str, Any]]:
    """The rows of ``tolerance.csv`` (:data:`TOLERANCE_COLUMNS`); ``thesis_limit`` is ``inf`` for "no limit"."""
    return [
        {
            "analysis": r.analysis,
            "parameter": r.parameter,
            "condition": r.condition,
            "dt": r.dt,
            "boundary": r.boundary,
            "unit": r.unit,
            "result": r.result,
            "recovered_at_boundary": r.recovered_at_boundary,
            "searched_from": r.searched_range[0],
            "searched_to": r.searched_range[1],
            "thesis_limit": "" if r.thesis is None else r.thesis.value,
            "thesis_source": "" if r.thesis is None else r.thesis.source,
            "runs": r.runs,
            "note": r.note,
        }
        for r in rows
    ]


def boundaries_markdown(rows: Sequence[Boundary], criterion: RecoveryCriterion) -> str:
    """A Markdown table of the boundaries beside the thesis' published limits, with the criterion stated."""
    lines = [
        f"Recovered: no divergence and every agent's |error| <= {criterion.band:g} (m for x, y; rad for psi) "
        f"from t_c + {criterion.settle_within:g} s to the end (error reference: {criterion.error_reference}).",
        "",
        "| parameter | condition | integration | shoal | thesis | runs | note |",
        "| --- | --- | --- | ---: | ---: | ---: | --- |",
    ]
    for r in rows:
        thesis = "—" if r.thesis is None else r.thesis.text()
        lines.append(f"| {r.parameter} | {r.condition} | {r.dt} | {r.text()} | {thesis} | {r.runs} | {r.note} |")
    return "\n".join(lines) + "\n"
