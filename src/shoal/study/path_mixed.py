"""Mixed fleets in path following: a 3-DOF surface vehicle leads a REMUS 100 formation and relays its messages.

**The surface leader** (:class:`SurfaceRun`). A 3-DOF catalog vehicle (``vehicles.toml``) at depth
0 follows its copy of the path's horizontal track (the waypoints' ``(x, y)`` plus its offset)
with the LOS (or ALOS) guidance of the REMUS, and flies it with two loops on its own model
``M nu_dot + C(nu) nu + D(nu) nu = tau`` (``nu`` relative to the constant current):

- heading: ``N = m33 (-wn^2 (psi - psi_d) - 2 zeta wn r) + [C(nu) nu + D(nu) nu]_3``;
- surge: ``X = m11 k_u (u_d - u) + [C(nu) nu + D(nu) nu]_1``; no sway force;

both clipped to ``max_force`` and ``max_moment``. It keeps the timetable, as the virtual leader
did: ``u_d = U_0 - k_0 (s_L - U_0 t)`` plus its filtered slip, clipped to the coordination's
speed limits. Its progress ``s_L`` is that of its horizontal track, scaled on each leg by the
ratio of the leg's 3-D to horizontal length, so that it is in the REMUS' path-variable units
(exact on level paths). ``s_L`` and its rate are the leader's message: they reach the pinned
REMUS over the network from the surface vehicle's position, and the REMUS coordinate on the
leader's *measured* progress instead of the timetable.

**The relay** (:class:`Relay`). The REMUS pairs of ``[path_following.relay] edges`` (default:
every link of the scheme's graph) cannot hear each other directly: each message from ``j`` to
``i`` takes two hops through the surface vehicle, each over shoal's acoustic channel
(:class:`shoal.network.channel.Network`) with the ``[network]`` parameters:

1. uplink, ``j`` to the relay: the channel's delay, jitter and loss, the travel time of the
   3-D range from ``j`` to the surface vehicle; the relay holds the freshest packet (the hold);
2. downlink, the relay to ``i``: the relay sends what it holds of ``j`` (value and rate) at the
   broadcast schedule, with the channel's delay plus the relay's ``delay`` (store and forward),
   the travel time from the surface vehicle to ``i``, and the loss again.

So a relayed message is lost with ``1 - (1 - p)^2`` for a per-hop loss ``p`` (``relay.loss``
replaces the network's on both hops), and arrives after both hops' delays. The hops' draws use
the seeds ``seed + 1`` and ``seed + 2``; per-link overrides, graph schedules and proximity of
``[network]`` apply to the direct links only. A relayed link counts only while the relay holds
something usable from the sender.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.errors import SimulationError
from shoal.models import guidance as gd
from shoal.models.link_tables import packet_totals
from shoal.network.channel import Network, NetworkState, build_network
from shoal.network.params import NetworkParams
from shoal.scenarios.path_section import PathFollowingScenario, RelaySpec, SurfaceLeader

__all__ = ["Relay", "SurfaceRun", "current_vector", "relayed_adjacency"]

FloatArray = NDArray[np.float64]


def current_vector(speed: float, direction_deg: float) -> FloatArray:
    """The current's (north, east) velocity (m/s) from its speed and direction (deg from north)."""
    d = math.radians(direction_deg)
    return np.array([speed * math.cos(d), speed * math.sin(d)])


def relayed_adjacency(spec: RelaySpec | None, adjacency: FloatArray) -> FloatArray:
    """``R[i, j] = 1`` where vehicle ``i`` hears ``j`` only through the relay (the relay's pairs in the graph)."""
    n = adjacency.shape[0]
    r = np.zeros((n, n))
    if spec is None:
        return r
    for i, j in spec.edges:
        r[i, j] = r[j, i] = 1.0
    return r * (adjacency > 0)


@dataclass
class SurfaceRun:
    """The surface leader's state and loops (owned by :func:`shoal.study.path_following.run_path_following`)."""

    spec: SurfaceLeader
    path: FloatArray
    scale: FloatArray
    units: FloatArray
    starts: FloatArray
    total: float
    eta: FloatArray = field(default_factory=lambda: np.zeros(3))
    nu: FloatArray = field(default_factory=lambda: np.zeros(3))
    tau: FloatArray = field(default_factory=lambda: np.zeros(3))
    gst: gd.GuidanceState = field(default_factory=gd.GuidanceState)
    out: gd.GuidanceOutput | None = None
    slip: float = 0.0
    s: float = 0.0
    s_rate: float = 0.0
    u_d: float = 0.0

    @classmethod
    def start(cls, sc: PathFollowingScenario, starts: FloatArray, total: float) -> SurfaceRun:
        """At rest at its initial progress on its track, heading along the first leg."""
        spec = sc.surface
        assert spec is not None
        wp = sc.waypoints
        path = np.column_stack([wp[:, 0] + spec.offset[0], wp[:, 1] + spec.offset[1], np.zeros(wp.shape[0])])
        d = np.diff(path, axis=0)
        horizontal = np.linalg.norm(d, axis=1)
        scale = np.linalg.norm(np.diff(wp, axis=0), axis=1) / horizontal
        units = d / horizontal[:, None]
        p = path[0, :2] + spec.initial_progress / scale[0] * units[0, :2]
        run = cls(spec, path, scale, units, np.asarray(starts, dtype=float), total)
        run.eta = np.array([p[0], p[1], math.atan2(d[0, 1], d[0, 0])])
        return run

    def pose6(self) -> FloatArray:
        """Its pose as a 6-DOF one: ``(x, y, 0, 0, 0, psi)``."""
        return np.array([self.eta[0], self.eta[1], 0.0, 0.0, 0.0, self.eta[2]])

    def nu6(self) -> FloatArray:
        """Its velocity as a 6-DOF one: ``(u, v, 0, 0, 0, r)``."""
        return np.array([self.nu[0], self.nu[1], 0.0, 0.0, 0.0, self.nu[2]])

    def guidance(self, dt: float, current: FloatArray) -> None:
        """LOS on its track; its progress ``s`` (in the REMUS' units) and along-path rate."""
        pos = (float(self.eta[0]), float(self.eta[1]), 0.0)
        self.out, self.gst = gd.los_step(self.path, self.spec.guidance, self.gst, pos, dt)
        leg = min(self.gst.leg, self.path.shape[0] - 2)
        self.s = float(self.starts[leg] + self.out.along * self.scale[leg])
        v = self._ground_velocity(current)
        self.s_rate = float((v[0] * self.units[leg, 0] + v[1] * self.units[leg, 1]) * self.scale[leg])

    def _ground_velocity(self, current: FloatArray) -> FloatArray:
        c, s = math.cos(self.eta[2]), math.sin(self.eta[2])
        u, v = self.nu[0], self.nu[1]
        return np.array([c * u - s * v + current[0], s * u + c * v + current[1]])

    def control(self, sc: PathFollowingScenario, timetable: float, nominal: float) -> None:
        """Its speed reference (the timetable at the fleet's ``nominal`` speed) and its surge force and yaw moment."""
        g, sp = sc.coordination, self.spec
        if g.slip_correction:
            self.slip += min(sc.dt / g.slip_filter, 1.0) * ((self.nu[0] - self.s_rate) - self.slip)
        lead = timetable if self.s < self.total else self.s
        u_d = nominal - g.leader_gain * (self.s - lead) + self.slip
        self.u_d = float(np.clip(u_d, g.speed_min, g.speed_max)) if self.s < self.total else 0.0
        m = sp.vehicle.mass_matrix
        ff = sp.vehicle.coriolis(self.nu) @ self.nu + sp.vehicle.damping_matrix(self.nu) @ self.nu
        assert self.out is not None
        e_psi = math.remainder(self.eta[2] - self.out.psi_d, math.tau)
        wn, zeta = sp.heading_wn, sp.heading_zeta
        x = m[0, 0] * sp.speed_gain * (self.u_d - self.nu[0]) + ff[0]
        n = m[2, 2] * (-wn * wn * e_psi - 2.0 * zeta * wn * self.nu[2]) + ff[2]
        self.tau = np.array([np.clip(x, -sp.max_force, sp.max_force), 0.0, np.clip(n, -sp.max_moment, sp.max_moment)])

    def plant(self, dt: float, current: FloatArray) -> None:
        """One Euler step of its 3-DOF model (velocity relative to the current) and kinematics."""
        nu_dot = self.spec.vehicle.body_acceleration(self.nu, self.tau)
        v = self._ground_velocity(current)
        self.eta = self.eta + dt * np.array([v[0], v[1], self.nu[2]])
        self.nu = self.nu + dt * nu_dot
        if not np.all(np.isfinite(self.eta)):
            raise SimulationError("the surface vehicle diverged; reduce path_following.dt or its gains")


def _hop_params(params: NetworkParams, spec: RelaySpec, extra_delay: float, seed_step: int) -> NetworkParams:
    default = params.default
    if spec.loss is not None:
        default = dataclasses.replace(default, loss=spec.loss)
    default = dataclasses.replace(default, delay=default.delay + extra_delay)
    model = "acoustic" if params.model == "acoustic" or extra_delay > 0 or spec.loss else params.model
    return dataclasses.replace(
        params,
        model=model,
        default=default,
        overrides=(),
        topology=(),
        proximity_range=math.inf,
        seed=params.seed + seed_step,
    )


class Relay:
    """Two acoustic hops through the surface vehicle for the relayed links (see the module's description)."""

    def __init__(self, params: NetworkParams, spec: RelaySpec, relayed: FloatArray, dt: float) -> None:
        n = relayed.shape[0]
        self.n = n
        up = np.zeros((n + 1, n + 1))
        up[n, :n] = relayed.any(axis=0)
        down = np.zeros((2 * n, 2 * n))
        down[:n, n:] = relayed
        self.up: Network = build_network(_hop_params(params, spec, 0.0, 1), (up, np.zeros(n + 1)), dt, 2)
        self.down: Network = build_network(_hop_params(params, spec, spec.delay, 2), (down, np.zeros(2 * n)), dt, 2)
        self.st_up: NetworkState | None = None
        self.st_down: NetworkState | None = None
        self._up_links = np.flatnonzero((self.up.receiver == n) & (self.up.sender < n))
        self._down_src = np.where(self.down.sender >= n, self.down.sender - n, 0)

    @staticmethod
    def _rates(v: FloatArray) -> FloatArray:
        r = np.zeros_like(v)
        r[:, 0] = v[:, 1]
        return r

    def _hop(self, net: Network, st: NetworkState | None, t: float, k: int, v: FloatArray, pos: FloatArray) -> NetworkState:
        if st is None:
            return net.start(t, v, self._rates(v), pos)
        if k > 0:
            net.commit(st, t, v, self._rates(v), pos)
        return st

    def disagreement(self, t: float, k: int, vals: FloatArray, pos: FloatArray, gain: FloatArray) -> FloatArray:
        """``e_i`` over the relayed links; ``vals`` (N + 1, 2) and ``pos`` (N + 1, 3), row N the surface vehicle."""
        n = self.n
        v1, p1 = np.vstack([vals, vals[n : n + 1]]), np.vstack([pos, pos[n : n + 1]])
        self.st_up = self._hop(self.up, self.st_up, t, k, v1, p1)
        sent1, _, w1 = self.up.received(self.st_up, t, v1, p1)
        held, ok = np.zeros((n, 2)), np.zeros(n, dtype=bool)
        src = self.up.sender[self._up_links]
        held[src], ok[src] = sent1[self._up_links], w1[self._up_links] > 0
        v2 = np.vstack([vals[:n], held, vals[n : n + 1]])
        p2 = np.vstack([pos[:n], np.repeat(pos[n : n + 1], n + 1, axis=0)])
        self.st_down = self._hop(self.down, self.st_down, t, k, v2, p2)
        sent2, own2, w2 = self.down.received(self.st_down, t, v2, p2)
        g = gain[self.down.receiver % n, self._down_src] * ok[self._down_src] * (self.down.sender >= n)
        return self.down.disagreement(sent2[:, :1], own2[:, :1], w2 * g)[:n, 0]

    def stats(self) -> dict[str, float]:
        """Packets sent and lost on both hops."""
        out: dict[str, float] = {}
        for name, st in (("uplink", self.st_up), ("downlink", self.st_down)):
            tot = packet_totals(st.sent, st.lost) if st is not None else packet_totals(0, 0)
            out[f"relay_{name}_sent"], out[f"relay_{name}_lost"] = tot["packets_sent"], tot["packets_lost"]
            out[f"relay_{name}_loss_fraction"] = tot["loss_fraction"]
        return out
