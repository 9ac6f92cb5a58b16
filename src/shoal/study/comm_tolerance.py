"""Communication tolerance of the verification scenarios: the largest delay or period that still converges.

``shoal tolerance verify/consensus-delay --vary comm_delay`` bisects on the measured
growth rate of first-order consensus through the network block and prints the result
beside the closed-form limit (:mod:`shoal.network.theory`), at the scenario's step and at
half of it, so a limit that depends on the integration shows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Literal

from shoal.network.params import NetworkParams
from shoal.network.theory import consensus_delay_bound, sampled_consensus_bound
from shoal.network.verify import stability_limit
from shoal.scenarios.verification import LoadedCheck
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
