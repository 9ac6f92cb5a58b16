"""A 3-D formation of thruster vehicles in a current with a thruster failure, with and without reallocation (numpy).

Each step ``dt`` (the forces held over the step; a sampled-data controller)::

    tau_d = the 6-DOF cooperative law (shoal.control.dsc6.Cooperative6) from every agent's pose and velocity
    u     = allocate(B, tau_d, limits, what the diagnosis has isolated)   per agent (shoal.models.allocation)
    f     = thruster bank (rate and magnitude saturation, first order, faults)   (shoal.faults.thrusters)
    tau   = B f  ->  the hull in the current (RK4, shoal.models.fossen6)
    xc    -> xc(t + dt)          (the controller's states: a generator's own ODE by RK4 in sub-steps, else Euler)

The network: ideal by default (every agent reads its neighbours' current values, the graph's
``disagreement``).  With a scenario ``[network]`` (:attr:`ThrusterFormation.network`, not ideal) every
message a scheme exchanges over its graph (the desired trajectories ``z1d`` and their rates, the poses and
earth-fixed velocities of ``semi_states``, Ren and Cao's ``vhat`` and velocity errors) and the leader's
broadcast to the pinned agents pass through the acoustic network (:class:`shoal.network.exchange.NetworkContext`:
delay, loss, broadcast period, hold): the law's graph is seen through it, the law's arithmetic unchanged.
The network commits (takes in what arrived, sends what is due) at each step time, and the controller-state
sub-steps read what is held at their own time.  The positions given to the network are 3-D
(x, y, z of every vehicle and of the virtual leader): the ranges (propagation delay, range loss and cutoff)
are the 3-D distances where the network computes them from (x, y, z), else the horizontal ones.
``decentralized`` exchanges nothing (each agent follows the leader's known trajectory): the network does
not change it.  This loop is not the closed-loop engine (the thruster bank and allocation are numpy blocks
outside the diagram).  The diagnosis is
the computed thruster FDI (:class:`shoal.faults.thruster_fdi.ThrusterFDI`, noise-free measurements,
the current known to it, as to the controller unless ``controller_knows_current = False``) or an
isolation a fixed delay after the onset.  ``reallocate = False`` keeps
the fault-free allocation (the case without the fault-tolerant path).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.control.dsc6 import Cooperative6, Dsc6Gains
from shoal.errors import SimulationError
from shoal.faults.thruster_fdi import ThrusterFDI, ThrusterFDIState
from shoal.faults.thrusters import Isolation, ThrusterBank, ThrusterFault, ThrusterState, allocation_knowledge
from shoal.graphs.graph import CommGraph
from shoal.models import fossen6 as f6
from shoal.models.allocation import allocate, free_pseudo_inverse, saturation_fraction
from shoal.network.exchange import ExchangeGraph, NetworkContext
from shoal.network.params import NetworkParams
from shoal.vehicles.thrusters import DOF_NAMES, ThrusterVehicle

FloatArray = NDArray[np.float64]

__all__ = [
    "FormationRun",
    "FormationStepper",
    "Leader3D",
    "ThrusterFormation",
    "default_gains",
    "rk4_fleet",
    "simulate_formation",
]


@dataclass(frozen=True)
class Leader3D:
    """The virtual leader: ``p(t) = start + velocity t + amplitude sin(2 pi t / period)`` (3-D, per axis), attitude
    ``(0, 0, heading)``; a period of 0 means no oscillation on that axis."""

    start: FloatArray
    velocity: FloatArray
    amplitude: FloatArray
    period: FloatArray
    heading: float = 0.0

    @cached_property
    def _oscillation(self) -> tuple[FloatArray, FloatArray]:
        """``(w, amp)`` per axis: the angular frequency and the amplitude (0 on an axis whose period is 0)."""
        w = np.where(self.period > 0, 2.0 * math.pi / np.where(self.period > 0, self.period, 1.0), 0.0)
        return w, np.where(self.period > 0, self.amplitude, 0.0)

    def sample(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(p, v, a)`` (6,) each at ``t``: pose, its rate and its second derivative (earth frame)."""
        w, amp = self._oscillation  # the leader is frozen: computed once (it is sampled at every RK4 stage)
        p, v, a = np.zeros(6), np.zeros(6), np.zeros(6)
        p[0:3] = self.start + self.velocity * t + amp * np.sin(w * t)
        v[0:3] = self.velocity + amp * w * np.cos(w * t)
        a[0:3] = -amp * w * w * np.sin(w * t)
        p[5] = self.heading
        return p, v, a


@dataclass(frozen=True)
class ThrusterFormation:
    """Everything a run needs but the scheme and the reallocation switch.

    ``offsets`` (N, 3): x, y, z of each agent from the leader (depth offsets allowed); ``initial`` (N, 6):
    the poses at t = 0 (at rest); ``faults``: ``(agent, ThrusterFault)``; ``isolation``: ``"fdi"`` (the computed
    diagnosis) or ``"delay"`` (isolated ``isolation_delay`` s after the onset, as reported dead or stuck exactly);
    ``allocation_weights`` (6,): the weights of the allocation's residual per DOF when a demand cannot be met
    (default 100 on the moments: the vehicle is kept level before the force is met); ``network``: the scenario's
    ``[network]`` the exchanged messages pass through (None or ideal: the ideal exchange).
    """

    vehicle: ThrusterVehicle
    graph: CommGraph
    offsets: FloatArray
    initial: FloatArray
    leader: Leader3D
    gains: Dsc6Gains
    t_final: float
    dt: float
    current: tuple[float, float] = (0.0, 0.0)
    faults: tuple[tuple[int, ThrusterFault], ...] = ()
    isolation: str = "fdi"
    isolation_delay: float = 0.5
    consensus: dict[str, Any] = field(default_factory=dict)
    fdi_threshold: float = 0.3
    fdi_hold: float = 0.2
    controller_knows_current: bool = True
    allocation_weights: tuple[float, ...] = (1.0, 1.0, 1.0, 100.0, 100.0, 100.0)
    network: NetworkParams | None = None

    @property
    def n_agents(self) -> int:
        """Number of vehicles N."""
        return int(self.offsets.shape[0])

    def sigma(self) -> FloatArray:
        """The formation offsets as poses (N, 6), attitude offsets zero."""
        s = np.zeros((self.n_agents, 6))
        s[:, 0:3] = self.offsets
        return s

    @property
    def weights(self) -> FloatArray:
        """The allocation's weights of the residual per DOF when saturated (6,)."""
        return np.asarray(self.allocation_weights, dtype=float)

    def hull(self) -> f6.Hull6:
        """The vehicle's hull in the scenario's current (the plant's, and the diagnosis' model)."""
        return self.vehicle.hull._replace(vc=float(self.current[0]), beta_c=float(self.current[1]))

    def law(self, scheme: str) -> Cooperative6:
        """The scheme's 6-DOF law on the vehicle's hull, in the current if the controller knows it, else still water."""
        model = self.hull() if self.controller_knows_current else self.vehicle.hull
        return Cooperative6(scheme, model, self.gains, self.graph, self.sigma(), **self.consensus)


#: The network's statistics (:meth:`shoal.network.exchange.NetworkContext.statistics`) written as ``metrics.csv`` rows
#: (agent ``all``, dof ``network``) of a run under a packetised network.
_NETWORK_METRICS = (
    ("network_packets_sent", "packets_sent", "1"),
    ("network_packets_lost", "packets_lost", "1"),
    ("network_mean_latency_s", "mean_latency", "s"),
    ("network_mean_data_age_s", "mean_data_age", "s"),
)


@dataclass(frozen=True)
class FormationRun:
    """Samples at ``t`` (K,): poses, velocities and desired poses (K, N, 6), desired and delivered body forces
    (K, N, 6), thrust commands and delivered thrusts (K, N, m), the leader's pose (K, 6), what was isolated."""

    scheme: str
    reallocate: bool
    t: FloatArray
    eta: FloatArray
    nu: FloatArray
    z1d: FloatArray
    leader: FloatArray
    tau_desired: FloatArray
    tau: FloatArray
    command: FloatArray
    thrust: FloatArray
    lower: FloatArray
    upper: FloatArray
    sigma: FloatArray
    isolations: tuple[tuple[int, float, Isolation], ...] = ()
    network: dict[str, Any] = field(default_factory=dict)

    def formation_error(self) -> FloatArray:
        """``||p_i - p_0 - sigma_i||`` (m) per sample and agent (K, N)."""
        d = self.eta[:, :, 0:3] - self.leader[:, None, 0:3] - self.sigma[None, :, 0:3]
        return np.asarray(np.linalg.norm(d, axis=2), dtype=float)

    def saturation_fraction(self) -> FloatArray:
        """Fraction of the samples each agent's thruster commands are at a limit (N, m)."""
        return np.array([saturation_fraction(self.command[:, i], self.lower, self.upper) for i in range(self.eta.shape[1])])

    def metric_rows(self, case: str, window: float) -> list[dict[str, object]]:
        """``metrics.csv`` rows (case, scheme, agent, dof, metric, value, unit): the formation error (final, and RMS
        over the last ``window`` s) per agent and of the fleet (agent ``all``), the isolation time, and per agent the
        ``saturation_fraction`` of each thruster (``dof`` = ``thruster_J``) and ``allocation_residual_rms`` per DOF."""
        err = self.formation_error()
        last = self.t >= self.t[-1] - window
        rows: list[dict[str, object]] = []

        def add(agent: str, dof: str, metric: str, value: float, unit: str) -> None:
            rows.append({"case": case, "scheme": self.scheme, "agent": agent, "dof": dof, "metric": metric,
                         "value": float(value), "unit": unit})  # fmt: skip

        add("all", "position", "formation_error_final", float(err[-1].mean()), "m")
        add("all", "position", "formation_error_rms_end", float(np.sqrt(np.mean(err[last] ** 2))), "m")
        sat = self.saturation_fraction()
        units = ("N", "N", "N", "N m", "N m", "N m")
        for i in range(err.shape[1]):
            agent = str(i + 1)
            add(agent, "position", "formation_error_final", float(err[-1, i]), "m")
            add(agent, "position", "formation_error_rms_end", float(np.sqrt(np.mean(err[last, i] ** 2))), "m")
            for j, v in enumerate(sat[i]):
                add(agent, f"thruster_{j}", "saturation_fraction", float(v), "1")
            rms = np.sqrt(np.mean((self.tau_desired[:, i] - self.tau[:, i]) ** 2, axis=0))
            for d in range(6):
                add(agent, DOF_NAMES[d], "allocation_residual_rms", float(rms[d]), units[d])
        for who, at, iso in self.isolations:
            add(str(who + 1), f"thruster_{iso.thruster}", "isolated_at", at, "s")
        for key, metric, unit in _NETWORK_METRICS:
            if key in self.network:
                add("all", "network", metric, float(self.network[key]), unit)
        return rows


def _isolation_of(fault: ThrusterFault, bank: ThrusterBank) -> Isolation:
    if fault.kind == "loe":
        return Isolation(fault.thruster, effectiveness=1.0 - fault.severity)
    if fault.kind == "float":
        return Isolation(fault.thruster, effectiveness=0.0)
    if fault.kind == "hard_over":
        j = fault.thruster
        return Isolation(j, stuck_at=float(bank.upper[j] if fault.hard_over == "max" else bank.lower[j]))
    raise SimulationError("isolation = 'delay' needs the stuck thrust of a lock-in-place fault: use isolation = 'fdi'")


@dataclass
class _Agent:
    bank: ThrusterBank
    state: ThrusterState
    fdi: ThrusterFDI | None
    fdi_state: ThrusterFDIState | None
    known: list[Isolation]
    delayed: list[tuple[float, Isolation]]
    log: list[tuple[float, Isolation]]
    #: the allocation's pseudo-inverse per knowledge (effectiveness, fixed thrusters): computed once each
    pinv: dict[tuple[tuple[float, ...], tuple[int, ...]], FloatArray] = field(default_factory=dict)


def _agents(spec: ThrusterFormation, hull: f6.Hull6) -> list[_Agent]:
    v = spec.vehicle
    out = []
    for i in range(spec.n_agents):
        faults = tuple(f for a, f in spec.faults if a == i)
        bank = ThrusterBank(v.lower, v.upper, v.time_constants, v.rate_limits, faults)
        fdi = None
        delayed: list[tuple[float, Isolation]] = []
        if spec.isolation == "fdi":
            fdi = ThrusterFDI(hull, v.b, v.lower, v.upper, v.time_constants, v.rate_limits, spec.fdi_threshold, spec.fdi_hold)
        else:
            delayed = [(f.onset + spec.isolation_delay, _isolation_of(f, bank)) for f in faults]
        out.append(_Agent(bank, bank.initial_state(), fdi, None if fdi is None else fdi.initial_state(), [], delayed, []))
    return out


def _allocate_and_act(
    spec: ThrusterFormation, ag: _Agent, t: float, tau_d: FloatArray, reallocate: bool
) -> tuple[FloatArray, FloatArray]:
    v = spec.vehicle
    for at, iso in ag.delayed:
        if t >= at and all(k.thruster != iso.thruster for k in ag.known):
            ag.known.append(iso)
            ag.log.append((at, iso))
    keff, fixed = allocation_knowledge(v.n_thrusters, ag.known if reallocate else [])
    key = (tuple(float(x) for x in keff), tuple(sorted(fixed)))
    if key not in ag.pinv:
        ag.pinv[key] = free_pseudo_inverse(v.b, keff, fixed)
    u = allocate(v.b, tau_d, v.lower, v.upper, effectiveness=keff, fixed=fixed, dof_weights=spec.weights,
                 pinv=ag.pinv[key]).u  # fmt: skip
    ag.state, delivered = ag.bank.step(ag.state, t, spec.dt, u)
    return u, delivered


def _diagnose(ag: _Agent, t: float, dt: float, u: FloatArray, tau_hat: FloatArray | None) -> None:
    if ag.fdi is None or ag.fdi_state is None:
        return
    before = ag.fdi_state.isolated
    ag.fdi_state = ag.fdi.step_received(ag.fdi_state, t, dt, u, tau_hat)
    iso = ag.fdi_state.isolated
    if before is None and iso is not None:
        ag.known.append(iso)
        ag.log.append((float(ag.fdi_state.isolated_at), iso))


def rk4_fleet(hull: f6.Hull6, eta: FloatArray, nu: FloatArray, tau: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """One classical RK4 step of every agent's hull (N, 6) under forces (N, 6) held over the step.

    The agents go as arrays through :func:`shoal.models.fossen6.hull_derivatives`, the same arithmetic as
    :func:`shoal.vehicles.open_loop.rk4_hull_step` for one (equal to the bit)."""
    tt = tuple(np.asarray(tau, dtype=float).T)

    def f(y: FloatArray) -> FloatArray:
        ed, nd = f6.hull_derivatives(hull, tuple(y[0:6]), tuple(y[6:12]), tt)
        return np.array([np.broadcast_to(np.asarray(x, dtype=float), (y.shape[1],)) for x in (*ed, *nd)])

    x = np.concatenate([eta.T, nu.T])
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return np.ascontiguousarray(x[0:6].T), np.ascontiguousarray(x[6:12].T)


def _through_network(law: Cooperative6, spec: ThrusterFormation) -> tuple[Cooperative6, NetworkContext | None]:
    """``law`` with its graph seen through the scenario's network, and the run's network context; ``law`` itself
    and None for an ideal network or ``decentralized`` (no exchange).

    The law's own graph (the complete graph of ``centralized``, else the scenario's) is replaced by an
    :class:`~shoal.network.exchange.ExchangeGraph` on a copy: every ``disagreement`` the law computes is then from
    what each receiver holds; nothing else of the law changes."""
    net = spec.network
    if net is None or net.is_ideal or scheme_exchanges_nothing(law.scheme):
        return law, None
    ctx = NetworkContext(net, spec.dt, spec.n_agents)
    seen = dataclasses.replace(law)
    object.__setattr__(seen, "_graph", ExchangeGraph(law._graph, ctx))  # the law's graph, as its __post_init__ set it
    return seen, ctx


def scheme_exchanges_nothing(scheme: str) -> bool:
    """Whether ``scheme`` sends no message (``decentralized``: each agent follows the leader's known trajectory)."""
    return scheme == "decentralized"


def _network_at(ctx: NetworkContext, t: float, eta: FloatArray, p0: FloatArray, *, at_step: bool) -> None:
    """Tell the network the time and the 3-D positions (x, y, z of every agent, then the leader's) before the law
    evaluates at ``t``."""
    ctx.update(t, eta, p0, at_step=at_step)
    ctx.positions = np.concatenate([eta[:, 0:3], p0[None, 0:3]])


def _leader_through(
    ctx: NetworkContext, leader: Leader3D, eta: FloatArray
) -> Callable[[float], tuple[FloatArray, FloatArray, FloatArray]]:
    """The leader's sampler for the controller-state sub-steps: each stage also sets the network's time (not a step
    time: nothing is committed), the positions held at the step's start."""

    def sample(s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        p, v, a = leader.sample(s)
        _network_at(ctx, s, eta, p, at_step=False)
        return p, v, a

    return sample


class FormationStepper:
    """One run of ``scheme`` on ``spec`` advanced one step ``dt`` at a time (what :func:`simulate_formation` loops over,
    and what a learning environment steps: :mod:`shoal.rl`).

    The run's state is explicit: the step ``k``, the poses and velocities ``eta``, ``nu`` (N, 6), the controller's
    states ``xc``, every agent's thruster bank, diagnosis and what it has isolated, and the network's channels.  At
    step ``k`` the law's output at ``t = k dt`` is held (:attr:`tau_law`, :attr:`z1d`, :attr:`z1d_dot`, the leader's
    pose :attr:`leader`); :meth:`act` allocates the demand (the law's force, plus a residual or in its place) and steps
    the thruster banks, and :meth:`advance` integrates the hull over the step, runs the diagnosis, moves the controller's
    states on and evaluates the law at the new time.  A pitch beyond the law's limit or a diverging state raises
    :class:`~shoal.errors.SimulationError`.
    """

    def __init__(self, spec: ThrusterFormation, scheme: str, reallocate: bool = True) -> None:
        if not (spec.dt > 0 and spec.t_final > 0):
            raise SimulationError(f"dt and t_final must be positive, got dt={spec.dt}, t_final={spec.t_final}")
        self.spec, self.scheme, self.reallocate = spec, scheme, reallocate
        self.law, self.ctx = _through_network(spec.law(scheme), spec)
        self.hull = spec.hull()
        n, m = spec.n_agents, spec.vehicle.n_thrusters
        self.agents = _agents(spec, self.hull)
        self.k = 0
        self.eta, self.nu = np.array(spec.initial, dtype=float), np.zeros((n, 6))
        p0, v0, _ = spec.leader.sample(0.0)
        self.xc = self.law.initial_state(self.eta, p0, v0)
        self.demand, self.tau = np.zeros((n, 6)), np.zeros((n, 6))
        self.u, self.f = np.zeros((n, m)), np.zeros((n, m))
        self._evaluate()

    @property
    def t(self) -> float:
        """The time of step ``k`` (s)."""
        return self.k * self.spec.dt

    @property
    def n_steps(self) -> int:
        """Steps of the whole run (``t_final / dt``)."""
        return round(self.spec.t_final / self.spec.dt)

    def _evaluate(self) -> None:
        """The law at ``t``: the network told the time and positions first."""
        t = self.t
        p0, v0, a0 = self.spec.leader.sample(t)
        if self.ctx is not None:
            _network_at(self.ctx, t, self.eta, p0, at_step=True)
        self.tau_law, self.xc_dot, self.z1d, self.z1d_dot = self.law.control(self.xc, self.eta, self.nu, p0, v0, a0)
        self.leader = p0

    def act(self, force: FloatArray | None = None, *, replace: bool = False) -> None:
        """Allocate the demand of step ``k`` and step every agent's thruster bank: the law's force, plus ``force``
        (N, 6) (a residual), or ``force`` in its place with ``replace``."""
        if force is None:
            demand = self.tau_law
        else:
            demand = np.asarray(force, dtype=float) if replace else self.tau_law + force
        t = self.t
        for i, ag in enumerate(self.agents):
            self.u[i], self.f[i] = _allocate_and_act(self.spec, ag, t, demand[i], self.reallocate)
        self.demand = demand
        self.tau = self.f @ self.spec.vehicle.b.T

    def advance(self) -> None:
        """The hull over the step under the delivered forces, the diagnosis, the controller's states; then the law at
        the new time."""
        spec, t, dt = self.spec, self.t, self.spec.dt
        eta1, nu1 = rk4_fleet(self.hull, self.eta, self.nu, self.tau, dt)
        fdi = self.agents[0].fdi
        tau_hat = None if fdi is None else fdi.received_force(self.eta.T, self.nu.T, nu1.T, dt).T  # the fleet's at once
        for i, ag in enumerate(self.agents):
            _diagnose(ag, t, dt, self.u[i], None if tau_hat is None else tau_hat[i])
        leader = spec.leader.sample if self.ctx is None else _leader_through(self.ctx, spec.leader, self.eta)
        self.eta, self.nu, self.xc = eta1, nu1, self.law.advance_state(self.xc, self.xc_dot, t, dt, leader)
        self.k += 1
        if not np.all(np.isfinite(self.eta)):
            raise SimulationError(f"the {self.scheme} formation diverged at t = {self.t:g} s; reduce dt or the gains")
        self._evaluate()

    def isolations(self) -> tuple[tuple[int, float, Isolation], ...]:
        """``(agent, time, isolation)`` of everything isolated so far."""
        return tuple((i, at, iso) for i, ag in enumerate(self.agents) for at, iso in ag.log)

    def held(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray, NDArray[np.bool_]] | None:
        """What every receiver holds on the network's first channel, per link: ``(sender, receiver, value (E, 6),
        sent_at (E,), has (E,))`` (the leader is sender ``N``); None on the ideal network or before anything was sent."""
        if self.ctx is None or not self.ctx.channels:
            return None
        ch = next(iter(self.ctx.channels.values()))
        if ch.state is None or ch.network.sender.size == 0:
            return None
        return ch.network.held(ch.state)


def simulate_formation(
    spec: ThrusterFormation,
    scheme: str,
    reallocate: bool = True,
    record_every: int = 1,
    forces: Sequence[FloatArray] | None = None,
    *,
    replace: bool = False,
) -> FormationRun:
    """Run ``scheme`` on ``spec`` (with or without reallocation); samples every ``record_every`` steps.

    ``forces``: a body force (N, 6) per step from outside (a learning agent's, replayed: :func:`shoal.rl.replay`),
    added to the law's demand (or in its place with ``replace``); the run then ends after ``len(forces)`` steps
    (or at ``t_final``)."""
    if not (spec.dt > 0 and spec.t_final > 0 and record_every >= 1):
        raise SimulationError(f"dt and t_final must be positive, got dt={spec.dt}, t_final={spec.t_final}")
    run = FormationStepper(spec, scheme, reallocate)
    n, m, steps = spec.n_agents, spec.vehicle.n_thrusters, run.n_steps
    if forces is not None:
        steps = min(steps, len(forces))
    keep = list(range(0, steps + 1, record_every))
    rec = {k: np.zeros((len(keep), n, w)) for k, w in (("eta", 6), ("nu", 6), ("z", 6), ("td", 6), ("ta", 6), ("u", m), ("f", m))}
    lead = np.zeros((len(keep), 6))
    row = 0
    for k in range(steps + 1):
        run.act(None if forces is None or k >= len(forces) else forces[k], replace=replace)
        if row < len(keep) and keep[row] == k:
            for key, val in (("eta", run.eta), ("nu", run.nu), ("z", run.z1d), ("td", run.demand), ("ta", run.tau),
                             ("u", run.u), ("f", run.f)):  # fmt: skip
                rec[key][row] = val
            lead[row] = run.leader
            row += 1
        if k == steps:
            break
        run.advance()
    times = spec.dt * np.asarray(keep, dtype=float)
    v, ctx = spec.vehicle, run.ctx
    return FormationRun(scheme, reallocate, times, rec["eta"], rec["nu"], rec["z"], lead, rec["td"], rec["ta"], rec["u"],
                        rec["f"], v.lower, v.upper, spec.sigma(), run.isolations(),
                        {} if ctx is None else ctx.statistics())  # fmt: skip


def default_gains(lambda1: Sequence[float] | FloatArray | float = 1.0, lambda2: Sequence[float] | FloatArray | float = 2.0,
                  epsilon: float = 1.0, rho: Sequence[float] | FloatArray | float = 0.0) -> Dsc6Gains:  # fmt: skip
    """:class:`Dsc6Gains` from scalars or 6-vectors."""
    return Dsc6Gains(
        np.asarray(lambda1, dtype=float), np.asarray(lambda2, dtype=float), float(epsilon), np.asarray(rho, dtype=float)
    )
