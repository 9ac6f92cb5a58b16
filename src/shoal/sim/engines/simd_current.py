"""An ocean current in the SIMD lanes: what they run of the on-board blocks, and each lane's current.

The lanes run the current of :class:`~shoal.sim.onboard.CurrentSpec` (the constant, sheared and
Gauss-Markov models, by the feature their block declares, as the scalar kernel does; known to the
controllers or not) on top of every scheme, healthy or faulty, networked or not.  The kernel
(:mod:`shoal.sim.engines.simd`) reads a field's earth-frame current per agent from the parameter
fields ``_CUX``, ``_CUY`` and adds the lane's Gauss-Markov sample of the stage from ``CUS`` (laid out
``[sample, component, lane]`` per chunk, one problem per lane); which sample a stage reads is the table
:func:`sample_index`, computed here with the scalar kernel's arithmetic (``floor((t - t0) / h + 1e-9)``
at the stage's switching time), so that every engine holds the same sample at every stage.

The sensors, the navigation filter and the computed FDI have no lane kernel yet: problems with them
run on the scalar kernel (:data:`SENSING_REASON`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models import draws
from shoal.sim.engines import scalar_onboard, scalar_prepare
from shoal.sim.engines.simd import CUR_KNOWN, CUR_NONE, CUR_UNKNOWN, LW
from shoal.sim.integrators import ExplicitRK
from shoal.sim.problem import FleetProblem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["SENSING_REASON", "CurrentKey", "current_key", "lane_currents", "onboard_reason", "sample_index"]

#: Why the SIMD lanes refuse a problem with sensors or the computed FDI (the scalar kernel runs them).
SENSING_REASON = (
    "sensors and the computed FDI have no SIMD lane kernel "
    "(engine='numba', the scalar kernel, and engine='numpy' run them; the lanes run currents)"
)
#: A group's current: its mode (``CUR_NONE``, ``CUR_UNKNOWN``, ``CUR_KNOWN``) and whether it is a
#: Gauss-Markov series (1: one problem per lane), 0 otherwise.
CurrentKey = tuple[int, int]


def onboard_reason(p: FleetProblem) -> str | None:
    """Why the lanes cannot run the on-board blocks of ``p`` (None: none, or a current they run)."""
    onb = p.onboard
    if onb is None or not onb.active:
        return None
    if onb.sensing is not None or onb.estimator is not None:
        return SENSING_REASON
    return scalar_onboard.unsupported_reason(onb)


def current_key(p: FleetProblem) -> CurrentKey:
    """``(mode, series)`` of the current of ``p`` (:data:`CurrentKey`): part of its group's key."""
    cur = None if p.onboard is None else p.onboard.current
    if cur is None:
        return CUR_NONE, 0
    return (CUR_KNOWN if cur.known else CUR_UNKNOWN), int(cur.gauss_markov is not None)


def lane_currents(problems: Sequence[FleetProblem], h: float, n_steps: int) -> list[tuple[FloatArray, FloatArray | None]]:
    """The current of each problem as the lanes take it: a field's (V_x, V_y) per agent (N, 2) (zeros for a
    Gauss-Markov current) and the Gauss-Markov series (None for a field) of a run of ``n_steps`` steps of ``h``:
    the scalar kernel's tables (:mod:`shoal.sim.engines.scalar_onboard`, the same draws), the series of a
    batch computed at once (:func:`shoal.models.draws.gauss_markov_series_many`, the same numbers)."""
    fields: list[FloatArray] = []
    gm: dict[int, tuple[Any, ...]] = {}  # problem -> its Gauss-Markov arguments
    for k, p in enumerate(problems):
        assert p.onboard is not None
        fields.append(scalar_onboard.current_field(p.onboard, p.plant.fleet.n_agents))
        args = scalar_onboard.gauss_markov_args(p.onboard)
        if args is not None:
            gm[k] = args
    series: list[FloatArray | None] = [None] * len(problems)
    if gm:
        mean, sigma, mu, lower, upper = (np.stack([np.asarray(a[j], dtype=np.float64) for a in gm.values()]) for j in range(5))
        seeds = [int(a[5]) for a in gm.values()]
        earth = scalar_onboard.earth_series(draws.gauss_markov_series_many(mean, sigma, mu, lower, upper, seeds, h, n_steps + 1))
        for j, k in enumerate(gm):
            series[k] = earth[j]
    return list(zip(fields, series, strict=True))


def pack_series(series: Sequence[FloatArray | None], groups: Sequence[Sequence[int]]) -> FloatArray:
    """Every chunk's Gauss-Markov series ``[sample, component, lane]`` (chunks, samples x 2 x LW) of the problems
    ``groups[c]`` (one per lane, the last repeated in the shadow lanes); one zero sample where there is none."""
    full = [s for s in series if s is not None]
    if not full:
        return np.zeros((len(groups), 2 * LW))
    K = full[0].shape[0]
    out = np.zeros((len(groups), K, 2, LW))
    for c, g in enumerate(groups):
        for b in range(LW):
            s = series[g[min(b, len(g) - 1)]]
            if s is not None:
                out[c, :, :, b] = s
    return out.reshape(len(groups), K * 2 * LW)


def sample_index(integ: ExplicitRK, times: FloatArray, n_samples: int) -> IntArray:
    """``(n_steps + 1, ns + 1)``: the series sample stage ``st`` of step ``k`` reads (``[k, st]``) and the
    recording instant at ``t_j`` (``[j, ns]``: from the left of ``t_j``, ``t_0`` itself for ``j = 0``).

    The scalar kernel's times and index, in the same float operations: ``t = t_k + c_sw h`` and
    ``t_j = t_{j-1} + h left`` (:func:`shoal.sim.engines.scalar_prepare._tableau`), the sample
    ``floor((t - t_0) / h + 1e-9)`` clipped to the series (``GaussMarkovSeries.index``).
    """
    h = float(integ.dt)
    _, _, _, c_sw, left = scalar_prepare._tableau(integ)
    n_steps, ns = times.size - 1, c_sw.size
    t = np.empty((n_steps + 1, ns + 1))
    t[:n_steps, :ns] = times[:-1, None] + c_sw[None, :] * h
    t[n_steps, :ns] = times[-1]  # no stage of a step past the last (never read)
    t[0, ns] = times[0]
    t[1:, ns] = times[:-1] + h * left
    k = np.floor((t - times[0]) / h + 1e-9).astype(np.int64)
    return np.ascontiguousarray(np.clip(k, 0, max(0, n_samples - 1)))
