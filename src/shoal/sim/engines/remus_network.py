"""The network exchange of a REMUS 100 fleet's path following, compiled: one numba call per step.

At every step of :class:`shoal.study.path_following.PathStepper` (its ``begin``) the vehicles and the virtual
leader send their path variable and its rate over the network, and each vehicle's coordination reads the
disagreement ``e_i = sum_l w_l (s_i - s_l)`` of what it holds.  The numpy engine drives
:class:`shoal.network.channel.Network` (``start``, ``commit``, ``received``, ``disagreement``); the compiled
engine runs the same network with the compiled scalar kernel's network functions
(:mod:`shoal.sim.engines.scalar_network`: packets, delays, loss, holds, history, statistics), on arrays packed
from the same link tables (the :class:`~shoal.network.channel.Network` itself), so the two give the same numbers:

* the payload of a sender is ``(s, s_rate, 0)``: the first value moves at the second (the extrapolating hold),
  the second is held (rate 0), as the numpy engine sends them (not the kernel's finite-difference rates);
* positions are 3-D (the acoustic ranges count the depth): :func:`shoal.sim.engines.scalar_network._n_dist`
  takes the depth when the position rows have three columns;
* the coordination's link gains (1 on a graph link in force, the pinning weight on a leader link, 0 after a
  vehicle dropped out) are multiplied into the packed graph weights (:func:`set_gains`), the product the numpy
  engine forms after the network's own 0/1 masks (range, staleness), hence the same to the bit.

The relay's links (:class:`shoal.study.path_mixed.Relay`) stay numpy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import kernel_record_of
from shoal.models.compiled import compile_kernels
from shoal.models.link_tables import LinkTables, packet_totals
from shoal.sim.engines import scalar_network as sn
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed, on_disk
from shoal.sim.engines.layout import DOF

FloatArray = NDArray[np.float64]

__all__ = ["CompiledExchange", "build", "is_cached", "unsupported_reason"]


def unsupported_reason(params: object) -> str | None:
    """Why the compiled exchange cannot run this network block (:func:`shoal.sim.engines.scalar_network.unsupported_reason`),
    or None."""
    return sn.unsupported_reason(params)


def _k_exchange(net: Any, vals: Any, pos: Any, t: Any, start: Any) -> None:
    """Every sender's ``vals`` (N + 1, 2: path variable and rate) and position ``pos`` (N + 1, 3) as channel 0's
    payload, rates and positions; ``Network.start`` (``start``) or ``Network.commit`` at ``t``; the disagreement
    into ``ex[0]`` (its first column is the path variable's)."""
    pay, rates, p = net[sn._A_PAY], net[sn._A_RATES], net[sn._A_POS]
    for s in range(vals.shape[0]):
        pay[0, s, 0] = vals[s, 0]
        pay[0, s, 1] = vals[s, 1]
        rates[s, 0] = vals[s, 1]
        for d in range(2, DOF):
            pay[0, s, d] = 0.0
        for d in range(1, DOF):
            rates[s, d] = 0.0
        for d in range(3):
            p[s, d] = pos[s, d]
    sn._n_commit(net, 0, t, start)
    sn._n_disagreement(net, 0, t)


def _build() -> Callable[..., Any]:
    sn.compile_functions()
    drop_if_models_changed(_k_exchange)
    g = globals()
    compile_kernels(g, {}, (), ("_k_exchange",))
    kernel: Callable[..., Any] = g["_k_exchange"]
    return kernel


_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_build)


def build() -> Callable[..., Any]:
    """Compile (or load from numba's disk cache) :func:`_k_exchange` and the network functions it calls, once per
    process; imports numba lazily."""
    return _KERNEL.get()


def is_cached() -> bool:
    """Whether numba's disk cache holds the kernel for these sources (:func:`shoal.sim.engines.kernel_cache.on_disk`);
    compiles nothing."""
    return _KERNEL.built or on_disk(_k_exchange)


@dataclass
class CompiledExchange:
    """One run's network as the compiled exchange holds it: the link tables and the kernel's arrays (the packed
    parameters and the state: packets in flight, holds, history, statistics).  Made by :meth:`pack`."""

    tables: sn.NetworkTables
    started: bool = False

    @classmethod
    def pack(cls, net: LinkTables, params: object, dt: float, gains: FloatArray) -> CompiledExchange:
        """The arrays of the network ``net`` (built from the block ``params`` for the step ``dt``), its graph
        weights times the coordination's link ``gains`` (E,), for a run that starts at t = 0."""
        rec = kernel_record_of(params)
        if rec is None or unsupported_reason(params) is not None:
            raise ValueError(f"the compiled exchange cannot run this network: {unsupported_reason(params)}")
        arrays = list(sn._pack([net], rec.values, net.n_agents, dt, 0.0))
        arrays[sn._A_POS] = np.zeros((net.n_agents + 1, 3))
        out = cls(sn.NetworkTables((net,), tuple(arrays), bool(rec.values["continuous"])))
        out.set_gains(gains)
        return out

    def set_gains(self, gains: FloatArray) -> None:
        """The coordination's link gains (E,) from now on (after a reconfiguration), times the graph weights."""
        net = self.tables.networks[0]
        w = self.tables.arrays[sn._A_W]
        s, e = net.weights.shape
        w[0, :s, :e] = net.weights * gains

    def exchange(self, vals: FloatArray, pos: FloatArray, t: float) -> FloatArray:
        """Start (the first call) or commit at ``t`` with the senders' ``vals`` (N + 1, 2) at ``pos`` (N + 1, 3), then
        every vehicle's disagreement (N,) on the path variable."""
        build()(self.tables.arrays, vals, pos, t, not self.started)
        self.started = True
        ex: FloatArray = self.tables.arrays[sn._A_EX][0, : self.tables.networks[0].n_agents, 0].copy()
        return ex

    def held(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray, NDArray[np.bool_]]:
        """What every receiver holds, per link, as :meth:`shoal.network.channel.Network.held` gives it:
        ``(sender, receiver, value (E, 2), sent_at (E,), has (E,))``."""
        s, r, v, t, has = sn.held(self.tables)
        return s, r, v[:, :2], t, has

    def stats(self) -> dict[str, float]:
        """Packets sent and lost over the run so far, and the loss fraction (as the numpy engine reports them)."""
        e = int(self.tables.arrays[sn._A_CI][0, 0])
        s_i = self.tables.arrays[sn._A_SI][0, :e]
        return packet_totals(s_i[:, sn._SI_SENT], s_i[:, sn._SI_LOST])
