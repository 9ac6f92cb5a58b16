"""Communication tolerance of the verification scenarios: the largest delay or period that still converges.

``shoal tolerance verify/consensus-delay --vary comm_delay`` bisects on the measured
growth rate of first-order consensus through the network block and prints the result
beside the closed-form limit (:mod:`shoal.network.theory`), at the scenario's step and at
half of it, so a limit that depends on the integration shows.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Literal

import numpy as np

from shoal.errors import ScenarioError
from shoal.network.params import NetworkParams
from shoal.network.theory import consensus_delay_bound, sampled_consensus_bound
from shoal.network.verify import stability_limit
from shoal.scenarios.verification import LoadedCheck
from shoal.sim.result import Result
from shoal.study.tolerance import Boundary, PublishedLimit

CommVary = Literal["comm_delay", "broadcast_period"]


def _maker(check: LoadedCheck, vary: CommVary) -> Callable[[float], NetworkParams]:
    base = replace(check.network, model="acoustic")
    if vary == "comm_delay":
        return lambda v: base.with_default(delay=float(v))
    return lambda v: replace(base, broadcast_period=float(v))


def theory_limit(check: LoadedCheck, vary: CommVary) -> float | None:
    """The closed-form limit where theory gives one (uniform delay or sampling, own value delayed too)."""
    net = check.network
    if not net.delay_self or net.overrides or net.topology:
        return None
    L = check.laplacian
    if vary == "comm_delay":
        return consensus_delay_bound(L) if replace(net, model="acoustic").is_continuous else None
    return sampled_consensus_bound(L) if (net.default.is_instant and net.default.is_lossless) else None


def comm_tolerance(
    check: LoadedCheck,
    vary: CommVary,
    *,
    half_dt: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[Boundary]:
    """The largest ``vary`` value for which consensus converges, at dt and dt/2.

    Parameters
    ----------
    check
        A loaded verification scenario.
    vary
        ``"comm_delay"`` (a uniform fixed delay on every link) or ``"broadcast_period"``.
    half_dt
        Also search at half the step (the default), to show whether the limit depends on it.
    progress
        Called with a short message before each search.
    """
    lo, hi = check.spec.tolerance.comm_delay if vary == "comm_delay" else check.spec.tolerance.broadcast_period
    sim = check.spec.simulation
    theory = theory_limit(check, vary)
    rows: list[Boundary] = []
    n = check.adjacency.shape[0]
    shape = check.spec.graph.shape if check.spec.graph.edges is None else "edges"
    condition = f"{shape} of {n}"
    for dt in (sim.dt, sim.dt / 2) if half_dt else (sim.dt,):
        if progress is not None:
            progress(f"{vary}: bisection at dt = {dt:g} s")
        counter = {"runs": 0}

        def counted(
            v: float, make: Callable[[float], NetworkParams] = _maker(check, vary), counter: dict[str, int] = counter
        ) -> NetworkParams:
            counter["runs"] += 1
            return make(v)

        try:
            found = stability_limit(
                check.adjacency,
                counted,
                lo,
                hi,
                t_final=sim.t_final,
                dt=dt,
                rel_tol=check.spec.tolerance.relative_tolerance,
                seed=check.spec.initial.seed,
            )
        except ValueError as exc:  # the bracket does not hold the limit: say which key sets it
            raise ScenarioError(
                f"{exc} (tolerance.{vary} = [{lo:g}, {hi:g}], at dt = {dt:g} s)", source=check.source, key=f"tolerance.{vary}"
            ) from None
        note = "" if theory is None else f"{(found - theory) / theory:+.2%} from theory"
        limit = None
        if theory is not None:
            formula = "pi / (2 lambda_max)" if vary == "comm_delay" else "2 / lambda_max"
            limit = PublishedLimit(theory, "s", formula, "Olfati-Saber & Murray 2004" if vary == "comm_delay" else "ZOH theory")
        rows.append(
            Boundary(
                analysis=vary,
                parameter="delay (s)" if vary == "comm_delay" else "broadcast period (s)",
                condition=condition,
                dt=f"rk4 dt={dt:g}",
                boundary=found,
                recovered_at_boundary=True,
                searched_range=(lo, hi),
                runs=counter["runs"],
                note=note,
                unit="s",
                thesis=limit,
            )
        )
    return rows


#: What ``--vary`` sets for the AUV schemes: the scenario key, its unit and the default upper end of the search.
SCHEME_VARY = {
    "comm_delay": ("network.delay", "s", 5.0),
    "packet_loss": ("network.loss", "", 0.9),
    "broadcast_period": ("network.broadcast_period", "s", 10.0),
}


def formation_kept(result: Result, bound: float, last_fraction: float = 0.25) -> bool:
    """Not diverged, and every agent's position error to its formation point stays within ``bound`` (m) over the last part."""
    if result.status != "ok":
        return False
    t = result.t
    e = result.error("formation")[t >= t[0] + (1.0 - last_fraction) * (t[-1] - t[0])][..., 0:2]
    return bool(e.size and np.all(np.isfinite(e)) and np.max(np.abs(e)) <= bound)


def scheme_comm_tolerance(
    raw: dict[str, Any],
    vary: str,
    *,
    case: str | None = None,
    bound: float = 1.0,
    hi: float | None = None,
    grid: int = 5,
    progress: Callable[[str], None] | None = None,
) -> list[Boundary]:
    """The largest delay, loss or broadcast period each scheme of a scenario survives.

    A scheme survives a value when its run does not diverge and every agent's position
    error to its formation point stays within ``bound`` metres over the last quarter of
    the run.  The search sweeps ``grid`` values from 0 to ``hi`` and refines the first
    failure by bisection (:func:`shoal.study.tolerance._search`; a non-monotone outcome is
    noted).  The rest of the scenario's ``[network]`` applies as written (``model`` is set
    to ``"acoustic"``).
    """
    from shoal.scenarios.loader import load_raw, set_dotted
    from shoal.sim.simulate import simulate
    from shoal.study.runner import all_runs
    from shoal.study.tolerance import _case_raw, _search

    if vary not in SCHEME_VARY:
        raise ValueError(f"--vary must be one of {', '.join(SCHEME_VARY)}, got {vary!r}")
    key, unit, default_hi = SCHEME_VARY[vary]
    top = default_hi if hi is None else hi
    base = _case_raw(raw, case)
    set_dotted(base, "network.model", "acoustic", source="tolerance", where="network.model")
    schemes = list(base.get("schemes") or [{"id": "semi_desired"}])
    lo = 0.0 if vary != "broadcast_period" else float(base.get("simulation", {}).get("dt", 0.01))
    rows: list[Boundary] = []
    for entry in schemes:
        label = str(entry.get("label") or entry["id"])

        def ok(x: float, entry: dict[str, Any] = entry, label: str = label) -> bool:
            data = copy.deepcopy(base)
            data["schemes"] = [entry]
            set_dotted(data, key, float(x), source="tolerance", where=key)
            if progress is not None:
                progress(f"{label}: {vary} = {x:.4g}")
            run = all_runs(load_raw(data, "tolerance"))[0]
            res = simulate(
                run.problem, integrator=run.integrator, record_every=max(1, run.record_every), divergence_threshold=1e4
            )
            return formation_kept(res, bound)

        value, any_ok, runs, note = _search(ok, lo, top, grid, max(1e-3, 0.01 * top), again="survives")
        rows.append(
            Boundary(
                analysis=vary,
                parameter=f"{key} ({unit})" if unit else key,
                condition=label,
                dt=f"dt={base.get('simulation', {}).get('dt', 0.01):g}",
                boundary=value,
                recovered_at_boundary=any_ok,
                searched_range=(lo, top),
                runs=runs,
                note=note,
                unit=unit,
                wording="survival",
            )
        )
    return rows
