"""Cooperative path following of a REMUS 100 fleet: guidance, autopilots, coordination, faults, FDI, network.

Each step (``dt``, Fossen's Euler scheme as :func:`shoal.vehicles.remus_autopilot.follow`):

1. every vehicle's LOS/ALOS guidance on its own path copy (the path plus its offset) gives the
   heading and depth references and its path variable ``s_i``
   (:func:`shoal.formation.path_coordination.progress_starts`);
2. the exchanged values (``s_i``, or ``semi_desired``'s virtual targets ``gamma_i``, and the
   leader's progress) pass through the scenario's network (:mod:`shoal.network.channel`: delay,
   loss, broadcast period, hold; ideal by default) over the scheme's graph; the disagreement
   gives each vehicle's surge-speed reference (:func:`~shoal.formation.path_coordination.speed_reference`);
3. the autopilots give the rudder, stern plane and propeller commands; the faults act on the
   actuators (:mod:`shoal.faults.remus_faults`), the vehicles step, the FDI runs on what each
   vehicle measures;
4. once a vehicle's fault is isolated (``ftc.on_fault = "drop_out"``) it aborts (surfaces at
   ``abort_speed``; a vehicle whose stern plane failed stops its propeller), the others' sums
   exclude it, an orphaned vehicle is pinned to the leader, and with ``close_gap`` the remaining
   offsets are spread again over the formation's width. With ``ftc.propeller = "slow_down"`` a
   vehicle whose propeller is isolated stays, and the fleet's nominal speed is lowered to what it
   can reach (``speed_margin`` times its surge speed scaled to the full shaft speed).

With a ``[path_following.surface]`` table, a 3-DOF surface vehicle follows the path's
horizontal track and is the leader: its measured progress, not the timetable, is the leader's
message; with ``[path_following.relay]`` the relayed REMUS pairs hear each other only through it,
over two acoustic hops (:mod:`shoal.study.path_mixed`).

With a ``[path_following.sensing6]`` table every vehicle navigates on its own sensors
(:class:`shoal.sensing.navigation6.Navigation6`: depth, AHRS, DVL, fixes, the 16-state filter and
the optional sensor FDI, draws keyed by the vehicle): at the start of each step it measures the
truth and its guidance, autopilots, coordination, exchanged values and actuator FDI use the
estimate; the network's ranges, the recorded poses and the path errors (cross-track, depth,
progress) are the truth's.  Without it the controllers use the true state.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numpy.typing import NDArray

from shoal.errors import SimulationError
from shoal.faults.remus_faults import FdiSpec, FdiState, RemusFault, fault_numbers, fdi_step, numbers, set_numbers
from shoal.formation import path_coordination as pc
from shoal.models import autopilots as ap
from shoal.models import fossen6 as f6
from shoal.models import guidance as gd
from shoal.models.autopilots import AutopilotState
from shoal.models.link_tables import packet_totals
from shoal.models.remus_fdi import FdiParams
from shoal.network.channel import Network, NetworkState, build_network
from shoal.scenarios.path_section import PathFollowingScenario
from shoal.sensing.navigation6 import Nav6Run, Navigation6, Navigation6Record
from shoal.sim.engines import remus_control as rc
from shoal.sim.engines import remus_network as rn
from shoal.sim.engines import remus_plant as rp
from shoal.sim.engines.remus_navigation import CompiledFilter6
from shoal.sim.engines.remus_network import CompiledExchange
from shoal.sim.engines.remus_plant import FleetPlant
from shoal.study.path_mixed import Relay, SurfaceRun, current_vector, relayed_adjacency

__all__ = ["PathFollowingResult", "PathStep", "PathStepper", "corrected", "initial_poses", "run_path_following"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PathFollowingResult:
    """A run, sampled every ``record_every`` steps: K samples of N vehicles.

    ``eta``, ``nu`` (K, N, 6); ``command``, ``actual`` (K, N, 3): rudder (rad), stern plane (rad),
    propeller (rpm); ``saturated`` (K, N, 3) whether each command is at its limit; ``speed_ref``,
    ``progress``, ``target``, ``cross``, ``depth_error``, ``psi_d``, ``z_d`` (K, N); ``leader``
    (K,) the leader's progress (the surface leader's measured one in a mixed fleet); ``active``
    (K, N) in the formation; ``isolated`` the actuator each vehicle's FDI isolated (``""``: none)
    and ``isolated_at`` when (nan); ``saturation`` (N, 3) the fraction of all steps each command
    was at its limit; ``offsets`` (N, 3) the final offsets; ``surface`` (mixed fleets, else
    ``None``): the surface leader's ``eta`` and ``nu`` (K, 6, as a 6-DOF pose at depth 0),
    ``tau`` (K, 3: X, Y, N), ``progress``, ``cross``, ``speed_ref`` and ``timetable`` (K,) the
    nominal ``U_0 t`` it keeps; ``nominal`` the fleet's nominal speed at the end (lowered by
    ``ftc.propeller = "slow_down"``); with ``[path_following.sensing6]``: ``eta_est``, ``nu_est`` (K, N, 6)
    the poses and velocities the vehicles flew on and ``navigation`` each vehicle's
    :class:`~shoal.sensing.navigation6.Navigation6Record` (every step), else ``None``.
    """

    scenario: PathFollowingScenario
    t: FloatArray
    eta: FloatArray
    nu: FloatArray
    command: FloatArray
    actual: FloatArray
    saturated: NDArray[np.bool_]
    speed_ref: FloatArray
    progress: FloatArray
    target: FloatArray
    cross: FloatArray
    depth_error: FloatArray
    psi_d: FloatArray
    z_d: FloatArray
    leader: FloatArray
    active: NDArray[np.bool_]
    isolated: tuple[str, ...]
    isolated_at: FloatArray
    saturation: FloatArray
    offsets: FloatArray
    steps: int
    wall_s: float
    network: dict[str, float] = field(default_factory=dict)
    surface: dict[str, FloatArray] | None = None
    nominal: float = math.nan
    eta_est: FloatArray | None = None
    nu_est: FloatArray | None = None
    navigation: tuple[Navigation6Record, ...] | None = None


@dataclass
class _Fleet:
    """The mutable state of a run (owned by :func:`run_path_following`)."""

    eta: list[tuple[float, ...]]
    nu: list[tuple[float, ...]]
    act: list[tuple[float, ...]]
    gst: list[gd.GuidanceState]
    ast: list[AutopilotState]
    u_int: FloatArray
    gamma: FloatArray
    gamma_rate: FloatArray
    slip: FloatArray
    #: the angle each vehicle's stuck or hard-over fin keeps (rad; nan: none held)
    stuck: list[float]
    fdi: list[FdiState]
    active: NDArray[np.bool_]
    offsets: FloatArray
    #: each vehicle's copy of the path, its waypoints as tuples of floats (what the guidance reads fastest)
    paths: list[tuple[tuple[float, ...], ...]]
    adjacency: FloatArray
    pinning: FloatArray
    link_gain: FloatArray
    sat_count: FloatArray
    surface: SurfaceRun | None = None
    relay: Relay | None = None
    nominal: float = 0.0
    t_nom: float = 0.0
    s_nom: float = 0.0
    slowed: int | None = None
    k_est: float = 1.0
    #: the pose and velocity each vehicle's controllers see (the truth, or its navigation's estimate)
    seen_eta: list[tuple[float, ...]] = field(default_factory=list)
    seen_nu: list[tuple[float, ...]] = field(default_factory=list)
    navs: tuple[Navigation6, ...] | None = None
    nav_runs: list[Nav6Run] = field(default_factory=list)
    #: the paths as one array (N, W, 3), the compiled guidance's; None: to be made from ``paths``
    path_array: FloatArray | None = None
    #: The compiled engine's states, as arrays made at its first step from the numpy engine's (``gst``, ``ast``,
    #: ``fdi``), which it then leaves as they were (``fdi``'s states get the isolation): the guidance (N, 3: the leg,
    #: ``beta_hat``, ``alpha_hat``), the autopilots (N, 8: :class:`~shoal.models.autopilots.AutopilotState`'s
    #: fields), the FDI (N, 9: :data:`shoal.models.remus_fdi.FdiNumbers` rows).
    guidance_numbers: FloatArray | None = None
    autopilot_numbers: FloatArray | None = None
    fdi_numbers: FloatArray | None = None

    def measured_surge(self, i: int) -> float:
        """Vehicle ``i``'s surge speed as its FDI and slow-down read it after a plant step: the truth, or its
        navigation's latest estimate (that of the step's start: one step old)."""
        return self.nu[i][0] if self.navs is None else self.seen_nu[i][0]

    def navigate(self, k: int) -> None:
        """What the vehicles' controllers see at step ``k``: the truth, or each navigation's estimate after it measured."""
        if self.navs is None:
            self.seen_eta, self.seen_nu = list(self.eta), list(self.nu)
            return
        for i, nav in enumerate(self.navs):
            self.seen_eta[i], self.seen_nu[i] = nav.step(self.nav_runs[i], k, self.eta[i], self.nu[i], self.act[i])


def initial_poses(sc: PathFollowingScenario) -> FloatArray:
    """The poses at t = 0 as the scenario places them (N, 6): at rest on each vehicle's path copy at its initial
    progress."""
    return np.array([_initial_pose(sc.waypoints, sc.offsets[i], float(sc.initial_progress[i])) for i in range(sc.n)])


def _initial_pose(wp: FloatArray, offset: FloatArray, s0: float) -> tuple[float, ...]:
    d = wp[1] - wp[0]
    u = d / np.linalg.norm(d)
    p = wp[0] + offset + s0 * u
    return (float(p[0]), float(p[1]), 0.0, 0.0, 0.0, math.atan2(float(d[1]), float(d[0])))


def _link_gain(net: Network | None, adjacency: FloatArray, pinning: FloatArray) -> FloatArray:
    """Per link of the network: 1 on a graph link in force, the pinning weight on a leader link, else 0."""
    if net is None:
        return np.zeros(0)
    r, s = net.receiver, net.sender
    agent = net.is_agent_link
    out = np.zeros(r.size)
    out[agent] = (adjacency[r[agent], s[agent]] > 0).astype(float)
    out[~agent] = pinning[r[~agent]]
    return out


def _start(sc: PathFollowingScenario, eta0: FloatArray | None = None) -> tuple[_Fleet, Network | None, FloatArray, FloatArray]:
    """The fleet at t = 0 (at rest on the path at its initial progress and offset, or at ``eta0`` (N, 6)), the
    network and the scheme's graphs."""
    n = sc.n
    a_sch, a0_sch = pc.coordination_graph(sc.scheme, sc.graph.adjacency, sc.graph.pinning)
    net = None
    relayed = relayed_adjacency(sc.relay, a_sch)
    if sc.scheme != "decentralized":  # the relayed links go through the relay, not the direct channel
        net = build_network(sc.network, (a_sch - relayed, np.ones(n)), sc.dt, 2)
    start = initial_poses(sc) if eta0 is None else np.asarray(eta0, dtype=float).reshape(n, 6)
    eta = [tuple(float(x) for x in row) for row in start]
    fleet = _Fleet(
        eta=eta,
        nu=[(0.0,) * 6 for _ in range(n)],
        act=[(0.0, 0.0, 0.0) for _ in range(n)],
        gst=[gd.GuidanceState() for _ in range(n)],
        ast=[AutopilotState(z_ref=e[2], psi_ref=e[5]) for e in eta],
        u_int=np.zeros(n),
        gamma=np.array(sc.initial_progress, dtype=float),
        gamma_rate=np.full(n, sc.speed),
        slip=np.zeros(n),
        stuck=[math.nan] * n,
        fdi=[FdiState(expected=[0.0, 0.0, 0.0]) for _ in range(n)],
        active=np.ones(n, dtype=bool),
        offsets=np.array(sc.offsets, dtype=float),
        paths=[_rows(sc.waypoints + sc.offsets[i]) for i in range(n)],
        adjacency=a_sch,
        pinning=a0_sch,
        link_gain=_link_gain(net, a_sch, a0_sch),
        sat_count=np.zeros((n, 3)),
        relay=Relay(sc.network, sc.relay, relayed, sc.dt) if sc.relay is not None else None,
        nominal=sc.speed,
    )
    fleet.navs = sc.navigators()
    if fleet.navs is not None:
        steps = round(sc.t_final / sc.dt)
        kernel = CompiledFilter6 if sc.resolved_engine == "numba" else None  # the filter's step compiled, or numpy
        fleet.nav_runs = [nav.start(fleet.eta[i], fleet.nu[i], sc.dt, steps, kernel) for i, nav in enumerate(fleet.navs)]
        fleet.seen_eta, fleet.seen_nu = list(fleet.eta), list(fleet.nu)
    return fleet, net, a_sch, a0_sch


def _rows(waypoints: FloatArray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(row) for row in waypoints.tolist())


def _fault_of(sc: PathFollowingScenario) -> list[RemusFault | None]:
    out: list[RemusFault | None] = [None] * sc.n
    for f in sc.faults:
        if out[f.vehicle] is None:
            out[f.vehicle] = f
    return out


def _reconfigure(sc: PathFollowingScenario, fl: _Fleet, net: Network | None, a_sch: FloatArray, a0_sch: FloatArray) -> None:
    fl.adjacency, fl.pinning = pc.reduced_graph(a_sch, a0_sch, fl.active)
    fl.link_gain = _link_gain(net, fl.adjacency, fl.pinning)
    if sc.ftc.close_gap:
        fl.offsets = pc.closed_gap_offsets(sc.offsets, fl.active)
        for i in np.flatnonzero(fl.active):
            fl.paths[i] = _rows(sc.waypoints + fl.offsets[i])
        fl.path_array = None


class _Sample:
    """One step's per-vehicle signals."""

    def __init__(self, n: int) -> None:
        self.s = np.zeros(n)
        self.s_rate = np.zeros(n)
        self.out: list[gd.GuidanceOutput] = []
        #: the guidance's errors at the true positions (a recorded step of a navigating fleet), else ``out``
        self.true_out: list[gd.GuidanceOutput] = self.out
        self.true_s = self.s
        #: the compiled guidance's output rows (N, 7: ``GuidanceOutput``'s fields) and the pose and velocity it
        #: read (N, 6), for the compiled autopilots (empty on numpy)
        self.rows = self.seen_eta = self.seen_nu = np.zeros((0, 6))


def _guidance(sc: PathFollowingScenario, fl: _Fleet, starts: FloatArray, units: FloatArray, record: bool) -> _Sample:
    """Every vehicle's guidance on what it sees; at a ``record``ed step of a navigating fleet, also at the truth."""
    smp = _Sample(sc.n)
    last = sc.waypoints.shape[0] - 2
    truth = record and fl.navs is not None
    if truth:
        smp.true_out, smp.true_s = [], np.zeros(sc.n)
    gains = sc.guidance.params
    for i in range(sc.n):
        if truth:  # the same guidance state (leg, adaptation) at the true position; not kept
            t_out, t_st = gd.los_step(fl.paths[i], gains, fl.gst[i], fl.eta[i][0:3], sc.dt)
            smp.true_out.append(t_out)
            smp.true_s[i] = starts[min(t_st.leg, last)] + t_out.along
        out, fl.gst[i] = gd.los_step(fl.paths[i], gains, fl.gst[i], fl.seen_eta[i][0:3], sc.dt)
        v = f6.euler_kinematics(fl.seen_eta[i], fl.seen_nu[i])
        smp.s[i], smp.s_rate[i] = gd.path_variable(starts, units, fl.gst[i].leg, last, out.along, v)
        smp.out.append(out)
    return smp


def _guidance_compiled(
    sc: PathFollowingScenario, fl: _Fleet, starts: FloatArray, units: FloatArray, record: bool, *, packed: FloatArray
) -> _Sample:
    """:func:`_guidance` on the compiled fleet step (:func:`shoal.sim.engines.remus_control._k_guidance`); ``packed``:
    the gains (:func:`~shoal.sim.engines.remus_control.pack_los`)."""
    k_guidance, _ = rc.build()
    smp = _Sample(sc.n)
    if fl.path_array is None:
        fl.path_array = np.array(fl.paths)
    if fl.guidance_numbers is None:
        fl.guidance_numbers = np.array(fl.gst, dtype=float)
    paths, state = fl.path_array, fl.guidance_numbers
    smp.seen_eta, smp.seen_nu = seen_eta, seen_nu = np.array(fl.seen_eta), np.array(fl.seen_nu)
    if record and fl.navs is not None:  # the same guidance state at the true positions; not kept
        rows, smp.true_s = np.zeros((sc.n, 7)), np.zeros(sc.n)
        k_guidance(paths, packed, state.copy(), np.array(fl.eta), seen_nu, starts, units, sc.dt, rows, smp.true_s,
                   np.zeros(sc.n))  # fmt: skip
        smp.true_out = _outputs(rows)
    smp.rows = rows = np.zeros((sc.n, 7))
    k_guidance(paths, packed, state, seen_eta, seen_nu, starts, units, sc.dt, rows, smp.s, smp.s_rate)
    smp.out[:] = _outputs(rows)  # in place: without navigation the truth's outputs are these
    return smp


def _outputs(rows: FloatArray) -> list[gd.GuidanceOutput]:
    return [gd.GuidanceOutput(r[0], r[1], r[2], r[3], r[4], r[5], r[6] > 0.5) for r in rows.tolist()]


def _senders(sc: PathFollowingScenario, fl: _Fleet, smp: _Sample, s0: float, total: float) -> tuple[FloatArray, FloatArray]:
    """What every sender sends, (N + 1, 2): its path variable and rate (the leader's last), and from where, (N + 1, 3)."""
    desired, n = sc.scheme == "semi_desired", sc.n
    vals = np.zeros((n + 1, 2))
    vals[:n, 0] = fl.gamma if desired else smp.s
    vals[:n, 1] = fl.gamma_rate if desired else smp.s_rate
    vals[n] = (s0, fl.nominal if s0 < total else 0.0)
    pos = np.zeros((n + 1, 3))  # 3-D, true: the ranges of the acoustic network count the depth
    pos[:n] = [e[0:3] for e in fl.eta]
    # the virtual leader sends from the active vehicles' centroid (a sum over a count: numpy's mean, to the bit)
    count = int(np.count_nonzero(fl.active))
    pos[n] = pos[:n][fl.active].sum(axis=0) / count if count else pos[:n].sum(axis=0) / n
    if fl.surface is not None:  # the surface leader's measured progress, sent from where it is
        vals[sc.n] = (fl.surface.s, fl.surface.s_rate)
        pos[sc.n] = (fl.surface.eta[0], fl.surface.eta[1], 0.0)
    return vals, pos


def _relayed(fl: _Fleet, e: FloatArray, t: float, k: int, vals: FloatArray, pos: FloatArray) -> FloatArray:
    """The disagreement ``e`` plus that of the links through the relay, if any."""
    if fl.relay is None:
        return e
    return e + fl.relay.disagreement(t, k, vals, pos, (fl.adjacency > 0).astype(float))


def _exchange(
    sc: PathFollowingScenario,
    fl: _Fleet,
    net: Network | None,
    nst: NetworkState | None,
    k: int,
    t: float,
    smp: _Sample,
    s0: float,
    total: float,
) -> tuple[FloatArray, NetworkState | None]:
    """The disagreement ``e_i`` of the exchanged values as received over the network, and the network state."""
    if net is None:
        return np.zeros(sc.n), None
    vals, pos = _senders(sc, fl, smp, s0, total)
    rates = np.zeros_like(vals)
    rates[:, 0] = vals[:, 1]  # channel 0 moves at channel 1 (the extrapolating hold); channel 1 is held
    if nst is None:
        nst = net.start(t, vals, rates, pos)
    elif k > 0:
        net.commit(nst, t, vals, rates, pos)
    sent, own, w = net.received(nst, t, vals, pos)
    e = net.disagreement(sent[:, :1], own[:, :1], w * fl.link_gain)[:, 0]
    return _relayed(fl, e, t, k, vals, pos), nst


def _exchange_compiled(
    sc: PathFollowingScenario, fl: _Fleet, ex: CompiledExchange, k: int, t: float, smp: _Sample, s0: float, total: float
) -> FloatArray:
    """:func:`_exchange` on the compiled network (:mod:`shoal.sim.engines.remus_network`), called once per step."""
    vals, pos = _senders(sc, fl, smp, s0, total)
    return _relayed(fl, ex.exchange(vals, pos, t), t, k, vals, pos)


def _commands(
    sc: PathFollowingScenario, fl: _Fleet, smp: _Sample, u_d: FloatArray, stop: NDArray[np.bool_] | Sequence[bool]
) -> list[tuple[float, float, float]]:
    """Every vehicle's autopilot commands (:func:`shoal.models.autopilots.vehicle_commands`); ``stop``: whose
    propeller stops once out of the formation."""
    cmds = []
    p, los = sc.autopilot.params, sc.vertical == "los"
    for i in range(sc.n):
        out = smp.out[i]
        cmd, fl.ast[i], fl.u_int[i] = ap.vehicle_commands(
            p, fl.ast[i], fl.seen_eta[i], fl.seen_nu[i], out.psi_d, out.theta_d, out.z_d, float(u_d[i]),
            fl.u_int[i], bool(fl.active[i]), los, stop[i], sc.ftc.abort_speed, sc.dt,
        )  # fmt: skip
        cmds.append(cmd)
    return cmds


def _commands_compiled(
    sc: PathFollowingScenario,
    fl: _Fleet,
    smp: _Sample,
    u_d: FloatArray,
    stop: NDArray[np.bool_] | Sequence[bool],
    *,
    packed: FloatArray,
) -> list[tuple[float, float, float]]:
    """:func:`_commands` on the compiled fleet step (:func:`shoal.sim.engines.remus_control._k_commands`); ``packed``:
    the gains (:func:`~shoal.sim.engines.remus_control.pack_autopilot`)."""
    _, k_commands = rc.build()
    if fl.autopilot_numbers is None:
        fl.autopilot_numbers = np.array(fl.ast, dtype=float)
    ast, cmds, ref = fl.autopilot_numbers, np.zeros((sc.n, 3)), smp.rows
    k_commands(packed, ast, smp.seen_eta, smp.seen_nu, ref[:, 0], ref[:, 1], ref[:, 2],
               np.asarray(u_d, dtype=float), fl.u_int, fl.active, sc.vertical == "los", np.asarray(stop), sc.ftc.abort_speed,
               sc.dt, cmds)  # fmt: skip
    return [(c[0], c[1], c[2]) for c in cmds.tolist()]


#: A vehicle's actuator fault as numbers (:func:`shoal.faults.remus_faults.fault_numbers`).
FaultRow = tuple[int, int, float, float, float]


def _plant(sc: PathFollowingScenario, plants: tuple[f6.Remus6, ...], rows: Sequence[FaultRow], fl: _Fleet, t: float,
           cmds: list[tuple[float, float, float]]) -> None:  # fmt: skip
    """Every vehicle through its fault over the step (:func:`shoal.models.fossen6.remus_step_with_faults`), in Python."""
    for i, p in enumerate(plants):
        eta, nu, fl.act[i], fl.stuck[i] = f6.remus_step_with_faults(
            p, sc.dt, t, fl.eta[i], fl.nu[i], fl.act[i], cmds[i], *rows[i], fl.stuck[i]
        )
        fl.eta[i], fl.nu[i] = eta, nu
        if not all(math.isfinite(x) for x in eta):
            raise SimulationError(f"vehicle {i + 1} diverged at t = {t + sc.dt:g} s; reduce path_following.dt")


def fleet_plant(
    plants: Sequence[f6.Remus6], rows: Sequence[FaultRow], fdi: FdiParams | None = None, rpm_per_speed: float = 1.0
) -> FleetPlant:
    """The compiled fleet step's data (:class:`~shoal.sim.engines.remus_plant.FleetPlant`) of ``plants`` with their
    faults' ``rows`` (:func:`~shoal.faults.remus_faults.fault_numbers`, one per vehicle) and their FDI (its numbers,
    ``FdiSpec.params``; None: none) on the speed autopilot's ``rpm_per_speed``."""
    kind, actuator, onset, held, factor = (np.array(col) for col in zip(*rows, strict=True))
    packed = np.array([rp.pack_remus(p) for p in plants]).reshape(len(plants), rp.N_REMUS)
    return FleetPlant(packed, kind.astype(np.int64), actuator.astype(np.int64), onset.astype(float), held.astype(float),
                      factor.astype(float), rp.pack_fdi(fdi if fdi is not None else FdiSpec(model="none").params),
                      rpm_per_speed)  # fmt: skip


def _plant_compiled(
    sc: PathFollowingScenario, plant: FleetPlant, fl: _Fleet, t: float, cmds: list[tuple[float, float, float]]
) -> list[int]:
    """:func:`_plant` and :func:`_fdi` on the compiled fleet step (:mod:`shoal.sim.engines.remus_plant`); the vehicles
    isolated at this step."""
    eta, nu, act, stuck = np.array(fl.eta), np.array(fl.nu), np.array(fl.act), np.array(fl.stuck)
    if fl.fdi_numbers is None:
        fl.fdi_numbers = np.array([numbers(st) for st in fl.fdi], dtype=float)
    fdi = fl.fdi_numbers
    surge = np.full(sc.n, math.nan) if fl.navs is None else np.array([nu[0] for nu in fl.seen_nu])
    bad = plant.step(t, sc.dt, eta, nu, act, np.array(cmds, dtype=float), stuck, fdi, surge)
    if bad >= 0:
        raise SimulationError(f"vehicle {bad + 1} diverged at t = {t + sc.dt:g} s; reduce path_following.dt")
    fl.eta, fl.nu, fl.act = [tuple(r) for r in eta.tolist()], [tuple(r) for r in nu.tolist()], [tuple(r) for r in act.tolist()]
    fl.stuck = stuck.tolist()
    new = [int(i) for i in np.flatnonzero(fdi[:, 7] >= 0) if fl.fdi[i].isolated is None]
    for i in new:
        set_numbers(fl.fdi[i], fdi[i].tolist())
    return new


def _fdi(
    sc: PathFollowingScenario,
    plants: tuple[f6.Remus6, ...],
    fl: _Fleet,
    t: float,
    cmds: list[tuple[float, float, float]],
    faults: list[RemusFault | None],
) -> list[int]:
    """Advance every vehicle's FDI; the vehicles isolated at this step."""
    new: list[int] = []
    for i, p in enumerate(plants):
        st = fl.fdi[i]
        if st.isolated is not None:
            continue
        a = p.act
        limits = (float(a.delta_max), float(a.n_max), float(a.t_delta), float(a.t_n))
        measured = (fl.act[i][0], fl.act[i][1], fl.act[i][2])
        surge, ratio = fl.measured_surge(i), sc.autopilot.speed.rpm_per_speed
        fdi_step(sc.fdi, st, t, sc.dt, measured, cmds[i], surge, ratio, limits, faults[i])
        if st.isolated is not None:
            new.append(i)
    return new


def _command_limits(sc: PathFollowingScenario) -> FloatArray:
    """The autopilots' command limits (rudder rad, stern plane rad, rpm), less a relative 1e-12: a command at or
    beyond is saturated."""
    ap_ = sc.autopilot
    lim = np.array([math.radians(ap_.heading.rudder_limit_deg), math.radians(ap_.depth.stern_limit_deg), ap_.speed.rpm_limit])
    return lim * (1.0 - 1e-12)


@dataclass
class PathStep:
    """What :meth:`PathStepper.begin` computed at a step: the guidance sample, the speed references, the commands
    (rudder, stern plane, propeller), which of them saturate, and the leader's progress and timetable."""

    smp: _Sample
    u_d: FloatArray
    cmds: list[tuple[float, float, float]]
    sat: NDArray[np.bool_]
    s0: float
    timetable: float


class PathStepper:
    """One run of a path-following scenario advanced one step ``dt`` at a time (what :func:`run_path_following`
    loops over, and what a learning environment steps: :mod:`shoal.rl`).

    The run's state is explicit: the step ``k``, the fleet (:class:`_Fleet`: poses, velocities, actuators,
    guidance, autopilots, coordination, FDI, navigation), the network's state.  :meth:`begin` computes step ``k``'s
    guidance, exchange, coordination and commands; :meth:`finish` applies commands (the autopilots', or others)
    through the faults to the vehicles, runs the FDI and the fault-tolerant reconfiguration, and moves to ``k + 1``.
    A diverging vehicle or navigation filter raises :class:`~shoal.errors.SimulationError`.
    """

    def __init__(self, sc: PathFollowingScenario, eta0: FloatArray | None = None) -> None:
        self.sc = sc
        self.plants = tuple(v.with_current(*sc.current).params for v in sc.vehicles)
        self.fl, self.net, self.a_sch, self.a0_sch = _start(sc, eta0)
        self.faults = _fault_of(sc)
        #: each vehicle's fault as the plant applies it, and the compiled fleet plant (None: the numpy loop's)
        self.fault_rows = [fault_numbers(f) for f in self.faults]
        self.compiled = None
        if sc.resolved_engine == "numba":
            self.compiled = fleet_plant(self.plants, self.fault_rows, sc.fdi.params, sc.autopilot.speed.rpm_per_speed)
        #: whose propeller stops once out of the formation (its stern plane failed)
        self.limits = _command_limits(sc)
        self.stop_propeller = np.array([f is not None and f.actuator == "stern_plane" for f in self.faults], dtype=bool)
        self._guidance: Callable[..., _Sample] = _guidance
        self._commands: Callable[..., list[tuple[float, float, float]]] = _commands
        if self.compiled is not None:
            self._guidance = partial(_guidance_compiled, packed=rc.pack_los(sc.guidance.params))
            self._commands = partial(_commands_compiled, packed=rc.pack_autopilot(sc.autopilot.params))
        self.starts, self.total = pc.progress_starts(sc.waypoints, sc.guidance.acceptance_radius)
        d = np.diff(sc.waypoints, axis=0)
        self.units = d / np.linalg.norm(d, axis=1)[:, None]
        self.n_steps = round(sc.t_final / sc.dt)
        self.nst: NetworkState | None = None
        #: the network on the compiled engine (None: numpy's ``net`` and ``nst``, or no network)
        self.exchange: CompiledExchange | None = None
        if self.compiled is not None and self.net is not None and rn.unsupported_reason(sc.network) is None:
            self.exchange = CompiledExchange.pack(self.net, sc.network, sc.dt, self.fl.link_gain)
        self.current = current_vector(*sc.current)
        self.fl.surface = SurfaceRun.start(sc, self.starts, self.total) if sc.surface is not None else None
        self.k = 0

    @property
    def t(self) -> float:
        """The time of step ``k`` (s)."""
        return self.k * self.sc.dt

    def begin(self, record: bool = False) -> PathStep:
        """Step ``k``'s guidance (``record``: also at the true positions of a navigating fleet), exchange,
        coordination and the autopilots' commands."""
        sc, fl, k, t = self.sc, self.fl, self.k, self.t
        timetable = min(fl.s_nom + fl.nominal * (t - fl.t_nom), self.total)  # U_0 t until a slow-down
        if fl.surface is not None:
            fl.surface.guidance(sc.dt, self.current)
            fl.surface.control(sc, timetable, fl.nominal)
        s0 = fl.surface.s if fl.surface is not None else timetable
        fl.navigate(k)
        smp = self._guidance(sc, fl, self.starts, self.units, record)
        if self.exchange is not None:
            e = _exchange_compiled(sc, fl, self.exchange, k, t, smp, s0, self.total)
        else:
            e, self.nst = _exchange(sc, fl, self.net, self.nst, k, t, smp, s0, self.total)
        g = sc.coordination
        if sc.scheme == "semi_desired":
            # the virtual targets: consensus on the desired path variables (no slip: they are not vehicles)
            fl.gamma_rate = np.clip(fl.nominal - g.gain * e, g.speed_min, g.speed_max)
        if g.slip_correction:
            surge = np.array([nu[0] for nu in fl.seen_nu])
            fl.slip += min(sc.dt / g.slip_filter, 1.0) * ((surge - smp.s_rate) - fl.slip)
        u_d = pc.speed_reference(sc.scheme, g, fl.nominal, smp.s, s0, e, fl.gamma, fl.gamma_rate, fl.slip)
        cmds = self._commands(sc, fl, smp, u_d, self.stop_propeller)
        sat = np.abs(np.array(cmds, dtype=float)) >= self.limits
        fl.sat_count += sat
        return PathStep(smp, u_d, cmds, sat, s0, timetable)

    def finish(self, cmds: list[tuple[float, float, float]]) -> None:
        """The vehicles under ``cmds`` over the step (through their faults), the FDI and the fault-tolerant
        reconfiguration; then step ``k + 1``."""
        sc, fl, t = self.sc, self.fl, self.t
        if self.compiled is None:
            _plant(sc, self.plants, self.fault_rows, fl, t, cmds)
            isolated = _fdi(sc, self.plants, fl, t + sc.dt, cmds, self.faults)
        else:
            isolated = _plant_compiled(sc, self.compiled, fl, t, cmds)
        if fl.surface is not None:
            fl.surface.plant(sc.dt, self.current)
        if sc.scheme == "semi_desired":
            fl.gamma = fl.gamma + sc.dt * fl.gamma_rate
        for i in isolated:
            if sc.ftc.on_fault == "drop_out" and not _keep_slower(sc, fl, i):
                fl.active[i] = False
                _reconfigure(sc, fl, self.net, self.a_sch, self.a0_sch)
                if self.exchange is not None:
                    self.exchange.set_gains(fl.link_gain)
        if fl.slowed is not None:
            _slow_down(sc, fl, t + sc.dt)
        self.k += 1

    def held(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray, NDArray[np.bool_]] | None:
        """What every receiver holds on the network's first channel (the exchanged path variable), per link:
        ``(sender, receiver, value (E, 2), sent_at (E,), has (E,))`` (the leader is sender ``N``); None without a
        network (``decentralized``) or before the first step."""
        if self.exchange is not None:
            return self.exchange.held() if self.exchange.started else None
        if self.net is None or self.nst is None:
            return None
        return self.net.held(self.nst)

    def network_stats(self) -> dict[str, float]:
        """The network's statistics (and the relay's) so far."""
        if self.exchange is not None:
            stats = self.exchange.stats() if self.exchange.started else {}
        else:
            stats = {} if self.net is None or self.nst is None else packet_totals(self.nst.sent, self.nst.lost)
        if self.fl.relay is not None:
            stats.update(self.fl.relay.stats())
        return stats


def run_path_following(
    sc: PathFollowingScenario,
    progress: Callable[[int, int], None] | None = None,
    *,
    eta0: FloatArray | None = None,
    corrections: Sequence[FloatArray] | None = None,
    replace: bool = False,
) -> PathFollowingResult:
    """Run a path-following scenario (numpy; deterministic: the network's draws come from its seed).

    ``progress(step, steps)`` at every recorded step (a long navigating survey takes minutes).  ``eta0``: the start
    (N, 6) instead of the scenario's; ``corrections``: per step, a correction (N, 3) of the autopilots' commands
    (rudder, stern plane, propeller; in their place with ``replace``: :func:`corrected`), a learning agent's
    replayed (:func:`shoal.rl.replay_path`); the run then ends after ``len(corrections)`` steps (or at ``t_final``),
    and the commands recorded are those sent."""
    wall = time.perf_counter()
    run = PathStepper(sc, eta0)
    steps = run.n_steps if corrections is None else min(run.n_steps, len(corrections))
    rec = _Recorder(sc, steps // sc.record_every + 1)
    for k in range(steps + 1):
        st = run.begin(k % sc.record_every == 0)
        cmds = st.cmds if corrections is None or k >= len(corrections) else corrected(st.cmds, corrections[k], replace)
        if k % sc.record_every == 0:
            rec.take(k // sc.record_every, run.t, run.fl, st.smp, cmds, st.sat, st.u_d, st.s0)
            if progress is not None:
                progress(k, steps)
            rec.take_surface(k // sc.record_every, run.fl.surface, st.timetable)
        if k == steps:
            break
        run.finish(cmds)
    return rec.result(sc, run.fl, steps, time.perf_counter() - wall, run.network_stats())


def corrected(
    cmds: list[tuple[float, float, float]], correction: FloatArray, replace: bool = False
) -> list[tuple[float, float, float]]:
    """The autopilots' commands ``cmds`` (rudder, stern plane, propeller per vehicle) plus ``correction`` (N, 3), or
    ``correction`` in their place with ``replace``."""
    base = np.zeros((len(cmds), 3)) if replace else np.asarray(cmds, dtype=float)
    out = base + np.asarray(correction, dtype=float)
    return [(float(c[0]), float(c[1]), float(c[2])) for c in out]


def _reachable(sc: PathFollowingScenario, k: float) -> float:
    """The fleet speed a vehicle with the speed ratio ``k`` can hold: ``margin k rpm_limit / rpm_per_speed``.

    ``k = u / (n / rpm_per_speed)`` (:func:`_effectiveness`), so this is ``margin u n_max / n``: its
    surge speed scaled to the full shaft speed, the steady speed growing linearly with the shaft's.
    """
    sp = sc.autopilot.speed
    return sc.ftc.speed_margin * k * sp.rpm_limit / sp.rpm_per_speed


def _effectiveness(sc: PathFollowingScenario, fl: _Fleet, i: int) -> float | None:
    """The measured surge over the steady speed of the measured shaft speed (``sqrt(1 - severity)`` at steady state)."""
    steady = fl.act[i][2] / sc.autopilot.speed.rpm_per_speed
    return fl.measured_surge(i) / steady if steady > 0.1 else None


def _keep_slower(sc: PathFollowingScenario, fl: _Fleet, i: int) -> bool:
    """With ``ftc.propeller = "slow_down"``: keep a vehicle whose propeller was isolated, if it can hold ``speed_min``."""
    if sc.ftc.propeller != "slow_down" or fl.fdi[i].isolated != "propeller" or fl.slowed is not None:
        return False
    k = _effectiveness(sc, fl, i)
    if k is None or _reachable(sc, min(k, 1.0)) <= sc.coordination.speed_min:
        return False
    fl.slowed, fl.k_est = i, min(k, 1.0)
    return True


def _slow_down(sc: PathFollowingScenario, fl: _Fleet, t: float) -> None:
    """Filter the kept vehicle's propeller effectiveness; lower the fleet's nominal speed to what it can reach."""
    i = fl.slowed
    assert i is not None
    k = _effectiveness(sc, fl, i)
    if k is not None:
        fl.k_est += min(sc.dt / sc.fdi.speed_filter, 1.0) * (min(k, 1.0) - fl.k_est)
    want = max(_reachable(sc, fl.k_est), sc.coordination.speed_min)
    if want < fl.nominal:  # only ever lowered; the timetable goes on from where it is
        fl.s_nom += fl.nominal * (t - fl.t_nom)
        fl.t_nom, fl.nominal = t, want


class _Recorder:
    """The recorded samples of a run."""

    def __init__(self, sc: PathFollowingScenario, k: int) -> None:
        n = sc.n
        self.t = np.zeros(k)
        self.eta, self.nu = np.zeros((k, n, 6)), np.zeros((k, n, 6))
        self.command, self.actual = np.zeros((k, n, 3)), np.zeros((k, n, 3))
        self.saturated = np.zeros((k, n, 3), dtype=bool)
        self.per = {
            name: np.zeros((k, n)) for name in ("speed_ref", "progress", "target", "cross", "depth_error", "psi_d", "z_d")
        }
        self.leader = np.zeros(k)
        self.active = np.zeros((k, n), dtype=bool)
        self.eta_est = np.zeros((k, n, 6)) if sc.navigation is not None else None
        self.nu_est = np.zeros((k, n, 6)) if sc.navigation is not None else None
        self.surface: dict[str, FloatArray] | None = None
        if sc.surface is not None:
            self.surface = {"eta": np.zeros((k, 6)), "nu": np.zeros((k, 6)), "tau": np.zeros((k, 3))}
            self.surface |= {name: np.zeros(k) for name in ("progress", "cross", "speed_ref", "timetable")}

    def take_surface(self, j: int, sv: SurfaceRun | None, timetable: float) -> None:
        """The surface leader's sample ``j`` (nothing without one)."""
        if sv is None or self.surface is None or sv.out is None:
            return
        r = self.surface
        r["eta"][j], r["nu"][j], r["tau"][j] = sv.pose6(), sv.nu6(), sv.tau
        r["progress"][j], r["cross"][j], r["speed_ref"][j], r["timetable"][j] = sv.s, sv.out.cross, sv.u_d, timetable

    def take(
        self,
        j: int,
        t: float,
        fl: _Fleet,
        smp: _Sample,
        cmds: list[tuple[float, float, float]],
        sat: NDArray[np.bool_],
        u_d: FloatArray,
        s0: float,
    ) -> None:
        self.t[j], self.leader[j] = t, s0
        self.eta[j], self.nu[j] = np.array(fl.eta), np.array(fl.nu)
        self.command[j], self.actual[j], self.saturated[j] = np.array(cmds), np.array(fl.act), sat
        self.active[j] = fl.active
        p = self.per
        p["speed_ref"][j], p["progress"][j], p["target"][j] = u_d, smp.true_s, fl.gamma
        p["cross"][j] = [o.cross for o in smp.true_out]
        p["depth_error"][j] = [e[2] - o.z_d for e, o in zip(fl.eta, smp.true_out, strict=True)]
        if self.eta_est is not None and self.nu_est is not None:
            self.eta_est[j], self.nu_est[j] = np.array(fl.seen_eta), np.array(fl.seen_nu)
        p["psi_d"][j] = [o.psi_d for o in smp.out]
        p["z_d"][j] = [o.z_d for o in smp.out]

    def result(
        self, sc: PathFollowingScenario, fl: _Fleet, steps: int, wall: float, stats: dict[str, float]
    ) -> PathFollowingResult:
        p = self.per
        return PathFollowingResult(
            scenario=sc,
            t=self.t,
            eta=self.eta,
            nu=self.nu,
            command=self.command,
            actual=self.actual,
            saturated=self.saturated,
            speed_ref=p["speed_ref"],
            progress=p["progress"],
            target=p["target"],
            cross=p["cross"],
            depth_error=p["depth_error"],
            psi_d=p["psi_d"],
            z_d=p["z_d"],
            leader=self.leader,
            active=self.active,
            isolated=tuple(st.isolated or "" for st in fl.fdi),
            isolated_at=np.array([st.isolated_at for st in fl.fdi]),
            saturation=fl.sat_count / (steps + 1),
            offsets=fl.offsets,
            steps=steps,
            wall_s=wall,
            network=stats,
            surface=self.surface,
            nominal=fl.nominal,
            eta_est=self.eta_est,
            nu_est=self.nu_est,
            navigation=None if fl.navs is None else tuple(nav.finish(run) for nav, run in zip(fl.navs, fl.nav_runs, strict=True)),
        )
