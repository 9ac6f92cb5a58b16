"""First-order consensus through the network block: the check of the block against theory.

``x_i' = -sum_j a_ij (x_i(.) - x_j(t - tau_ij))`` with what agent i holds from agent j
(and, with ``delay_self``, its own value delayed the same way) is integrated with the
classical Runge-Kutta method, the network queried at every stage time and committed at
every step, exactly as an engine drives it.  The stability limits of
:mod:`shoal.network.theory` (delay ``pi / (2 lambda_max)``, sampling period
``2 / lambda_max``) are then found numerically by bisection on the measured growth rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from shoal.network.channel import Network, NetworkState, build_network
from shoal.network.params import NetworkParams

FloatArray = NDArray[np.float64]

#: A run whose spread has fallen to this fraction of its starting scale (the initial spread, or the
#: largest initial value) has converged to round-off: stable, whatever sign the growth rate fitted to
#: the round-off noise has.
CONVERGED_FRACTION = 1e-9


@dataclass(frozen=True)
class ConsensusRun:
    """Result of :func:`first_order_consensus`.

    Attributes
    ----------
    times
        Step times (s), (T,).
    x
        Agent values, (T, N, C).
    network
        The network that carried the messages.
    state
        The network's final state (packet counters and latency statistics).
    """

    times: FloatArray
    x: FloatArray
    network: Network
    state: NetworkState

    def spread(self) -> FloatArray:
        """Largest distance of an agent from the fleet mean at each time, (T,)."""
        dev = self.x - self.x.mean(axis=1, keepdims=True)
        return np.sqrt((dev * dev).sum(axis=2)).max(axis=1)

    def growth_rate(self, skip: float = 0.3) -> float:
        """Exponential rate (1/s) of the spread's envelope after the first ``skip`` fraction of the run.

        The envelope is the running maximum over windows of one twentieth of the run; a
        positive rate means the disagreement grows (unstable), a negative one that it decays.
        """
        s = self.spread()
        n = s.shape[0]
        start = int(skip * n)
        w = max((n - start) // 20, 1)
        peaks = [s[k : k + w].max() for k in range(start, n - w + 1, w)]
        t = [self.times[k + w // 2] for k in range(start, n - w + 1, w)]
        y = np.log(np.maximum(np.asarray(peaks), 1e-300))
        return float(np.polyfit(np.asarray(t), y, 1)[0])

    def converged(self, fraction: float = CONVERGED_FRACTION) -> bool:
        """True when the spread at the end is below ``fraction`` of the starting scale (round-off reached)."""
        s = self.spread()
        scale = max(float(s[0]), float(np.max(np.abs(self.x[0]))))
        tail = s[-max(s.shape[0] // 20, 1) :]
        return bool(np.all(np.isfinite(tail)) and tail.max() <= fraction * scale)

    def unstable(self, skip: float = 0.3) -> bool:
        """The disagreement grows: a positive :meth:`growth_rate`, unless the run :meth:`converged` to round-off
        (or not finite: it overflowed)."""
        s = self.spread()
        if not np.all(np.isfinite(s)):
            return True
        return not self.converged() and self.growth_rate(skip) > 0.0


def first_order_consensus(
    adjacency: FloatArray,
    params: NetworkParams,
    x0: FloatArray,
    t_final: float,
    dt: float,
) -> ConsensusRun:
    """Integrate leaderless first-order consensus through the network (rk4, fixed step).

    Parameters
    ----------
    adjacency
        (N, N) weights, ``a_ij > 0``: agent i receives from agent j.
    params
        The network.
    x0
        Initial values, (N,) or (N, C); the initial history is constant.
    t_final, dt
        End time and step (s).
    """
    A = np.asarray(adjacency, dtype=float)
    n = A.shape[0]
    x = np.array(x0, dtype=float).reshape(n, -1)
    c = x.shape[1]
    net = build_network(params, (A, np.zeros(n)), dt, c)
    positions = np.zeros((n + 1, 2))
    zeros = np.zeros((n + 1, c))

    def padded(v: FloatArray) -> FloatArray:
        out = np.zeros((n + 1, c))
        out[:n] = v
        return out

    def rate(st: NetworkState, tau: float, v: FloatArray) -> FloatArray:
        sent, own, w = net.received(st, tau, padded(v), positions)
        return -net.disagreement(sent, own, w)

    steps = round(t_final / dt)
    times: FloatArray = np.arange(steps + 1, dtype=float) * dt
    out = np.empty((steps + 1, n, c))
    out[0] = x
    st = net.start(0.0, padded(x), zeros, positions)
    for k in range(steps):
        t = times[k]
        k1 = rate(st, t, x)
        k2 = rate(st, t + 0.5 * dt, x + 0.5 * dt * k1)
        k3 = rate(st, t + 0.5 * dt, x + 0.5 * dt * k2)
        k4 = rate(st, t + dt, x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[k + 1] = x
        net.commit(st, times[k + 1], padded(x), zeros, positions)
    return ConsensusRun(times, out, net, st)


def stability_limit(
    adjacency: FloatArray,
    make_params: Callable[[float], NetworkParams],
    lo: float,
    hi: float,
    *,
    t_final: float = 60.0,
    dt: float = 0.01,
    rel_tol: float = 0.002,
    seed: int = 0,
) -> float:
    """Largest parameter value (a delay, a period) for which consensus still converges, by bisection.

    ``make_params(value)`` builds the network for a value; ``lo`` must be stable and ``hi``
    unstable (0 < lo < hi).  Stability is :meth:`ConsensusRun.unstable` from a random initial
    condition (seeded): the sign of the growth rate, a run converged to round-off being stable.
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"the search range [{lo:g}, {hi:g}] must have 0 < lower < upper, both finite")
    n = np.asarray(adjacency).shape[0]
    x0: FloatArray = np.random.default_rng(seed).standard_normal(size=(n,))

    def unstable(v: float) -> bool:
        return first_order_consensus(adjacency, make_params(v), x0, t_final, dt).unstable()

    if unstable(lo):
        raise ValueError(f"consensus is already unstable at the lower end of the search range, {lo:g}; give a smaller one")
    if not unstable(hi):
        raise ValueError(f"consensus still converges at the upper end of the search range, {hi:g}; give a larger one")
    while hi - lo > rel_tol * lo:
        mid = 0.5 * (lo + hi)
        if unstable(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def uniform_delay(tau: float, base: NetworkParams | None = None) -> NetworkParams:
    """An acoustic network with the same fixed delay ``tau`` on every link, own value delayed too."""
    p = base if base is not None else NetworkParams(model="acoustic", delay_self=True)
    return replace(p.with_default(delay=float(tau)), model="acoustic", delay_self=True)


def sampled(period: float) -> NetworkParams:
    """An acoustic network sending every ``period`` seconds with no delay; both ends sampled (ZOH)."""
    if not (period > 0 and math.isfinite(period)):
        raise ValueError("the period must be a positive number of seconds")
    return NetworkParams(model="acoustic", broadcast_period=float(period), delay_self=True)
