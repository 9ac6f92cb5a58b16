"""The agent diagram of a problem: every block of one agent's closed loop, wired, with the leader and the network.

:func:`agent_diagram` reads a :class:`~shoal.sim.problem.FleetProblem` (as the scenario
builder made it) and wires the declarations (:class:`~shoal.blocks.ports.BlockInfo`) of its
blocks: the vehicle model and the uncertainty, the current, the sensors and the navigation
filter, the controller (and the fault-tolerant compensation with what the FDI reports), the
actuators with their faults, the computed FDI, the leader and the channels between agents
through the network.  The diagram is validated when built (:meth:`AgentDiagram.validate`);
:func:`shoal.scenarios.build.build_runs` builds and validates one per problem, so a mis-wired
block (a user block's declaration included) is found when the scenario is loaded.

Two blocks are the composition the engines do between domain blocks and have no class of
their own: ``CurrentFeedForward`` (a known current's feed-forward added to the command) and
``MeasuredVelocity`` (the velocity the computed FDI reads with sensors on: the DVL where in
bottom lock, else the estimate, and the gyro).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from shoal.blocks.diagram import AgentDiagram
from shoal.blocks.ports import STEP, BlockInfo, Period, Signals, block_info_of
from shoal.sensing.params import measurement_ports
from shoal.sim.integrators import Adaptive
from shoal.sim.problem import FleetProblem

__all__ = ["agent_diagram", "problem_signals"]

_LEADER = {"p": "Reference.p", "v": "Reference.v", "a": "Reference.a"}
_NAMED_INPUTS = {"leader_p": "Reference.p", "leader_v": "Reference.v", "leader_a": "Reference.a"}


@dataclass(frozen=True)
class _Nav:
    """Where the controller's pose and velocity come from (the true state, or the navigation estimate)."""

    eta: str
    nu: str


def problem_signals(problem: FleetProblem) -> Signals:
    """The signal space (DOF, names and units) of the problem's vehicle model."""
    return Signals.from_model(problem.plant.fleet)


def _step(problem: FleetProblem) -> float | None:
    integ = problem.integrator
    if integ is None:
        return 0.01  # FleetProblem: None means rk4(0.01)
    return None if isinstance(integ, Adaptive) else float(integ.dt)


def _plant(d: AgentDiagram, problem: FleetProblem, sig: Signals) -> AgentDiagram:
    d = d.add(block_info_of(problem.plant.fleet, sig, "FleetModel"))
    unc = getattr(problem.plant, "uncertainty", None)
    if unc is not None:
        info = block_info_of(unc, sig)
        d = d.add(info).connect("FleetModel.eta", f"{info.name}.eta").connect("FleetModel.nu", f"{info.name}.nu")
        into = "delta_f_earth" if info.output("delta_f").frame == "earth" else "delta_f_body"
        d = d.connect(f"{info.name}.delta_f", f"FleetModel.{into}")
    return d


def _current(d: AgentDiagram, problem: FleetProblem, sig: Signals) -> AgentDiagram:
    spec = problem.onboard.current if problem.onboard is not None else None
    if spec is None:
        return d
    src = spec.field if spec.field is not None else spec.gauss_markov
    info = block_info_of(src, sig)
    d = d.add(info).connect(f"{info.name}.current", "FleetModel.current")
    if any(p.name == "eta" for p in info.inputs):
        d = d.connect("FleetModel.eta", f"{info.name}.eta")
    return d


def _navigation(d: AgentDiagram, problem: FleetProblem, sig: Signals) -> tuple[AgentDiagram, _Nav]:
    spec = problem.onboard.sensing if problem.onboard is not None else None
    if spec is None:
        return d, _Nav("FleetModel.eta", "FleetModel.nu")
    sensors, ekf = block_info_of(spec.suite, sig), block_info_of(spec.ekf, sig)
    d = d.add(sensors).add(ekf)
    d = d.connect("FleetModel.eta", f"{sensors.name}.eta").connect("FleetModel.nu", f"{sensors.name}.nu")
    for p in measurement_ports(sig):
        d = d.connect(f"{sensors.name}.{p.name}", f"{ekf.name}.{p.name}")
    return d, _Nav(f"{ekf.name}.eta_hat", f"{ekf.name}.nu_hat")


def _wire_named(d: AgentDiagram, info: BlockInfo, nav: _Nav) -> AgentDiagram:
    """Wire a law's well-known inputs: own pose and velocity, the leader's p, v, a."""
    sources = {"eta": nav.eta, "nu": nav.nu, **_NAMED_INPUTS}
    for p in info.inputs:
        if p.name in sources:
            d = d.connect(sources[p.name], f"{info.name}.{p.name}")
    return d


def _channels(d: AgentDiagram, info: BlockInfo, period: Period, via: str) -> AgentDiagram:
    for ch in info.channels:
        lead = _LEADER.get(ch.leader)
        d = d.add_channel(ch.name, f"{info.name}.{ch.send}", f"{info.name}.{ch.receive}", lead, period, via)
    return d


def _network(problem: FleetProblem, sig: Signals) -> BlockInfo | None:
    net = problem.network
    if net is None or net.is_ideal:
        return None
    return block_info_of(net, sig)


def _fdi_source(d: AgentDiagram, problem: FleetProblem, ctrl: Any, sig: Signals) -> tuple[AgentDiagram, str]:
    """The block that tells the compensation about faults: the computed FDI, or the FDI model."""
    if problem.onboard is not None and problem.onboard.estimator is not None:
        return d, "FdiObserver"  # added with the rest of the on-board blocks
    info = block_info_of(ctrl.fdi, sig)
    return d.add(info), info.name


Later = tuple[tuple[str, str], ...]


def _controller(d: AgentDiagram, problem: FleetProblem, sig: Signals, nav: _Nav) -> tuple[AgentDiagram, str, Later]:
    """The law (and the fault-tolerant compensation around it).

    Returns the diagram, the port of the command and the wires from the FDI to the
    compensation (the computed FDI is added with the other on-board blocks, later).
    """
    ctrl = problem.controller
    base = getattr(ctrl, "base", None)
    law_obj = base if base is not None and hasattr(ctrl, "fdi") else ctrl
    law = block_info_of(law_obj, sig)
    d = _wire_named(d.add(law), law, nav)
    network = _network(problem, sig)
    d = _channels(d, law, None if network is None else network.period, "ideal" if network is None else network.name)
    if network is not None:
        d = replace(d, network=network)
    if law_obj is ctrl:
        return d, f"{law.name}.tau", ()
    ftc = block_info_of(ctrl, sig)
    d, fdi = _fdi_source(d.add(ftc), problem, ctrl, sig)
    d = d.connect(f"{law.name}.tau", f"{ftc.name}.tau_h").connect(f"{law.name}.S2", f"{ftc.name}.S2")
    d = d.connect(nav.eta, f"{ftc.name}.eta")
    later = ((f"{fdi}.active", f"{ftc.name}.fdi_active"), (f"{fdi}.f_hat", f"{ftc.name}.f_hat"))
    return d, f"{ftc.name}.tau", later


def _feed_forward(d: AgentDiagram, problem: FleetProblem, sig: Signals, nav: _Nav, command: str) -> tuple[AgentDiagram, str]:
    spec = problem.onboard.current if problem.onboard is not None else None
    if spec is None or not spec.known:
        return d, command
    water = d.block("FleetModel").input("current")
    info = BlockInfo(
        "CurrentFeedForward",
        "law",
        parameters=("fleet",),
        inputs=(sig.force("tau", "law's command"), replace(water, optional=False), sig.pose("eta"), sig.velocity("nu")),
        outputs=(sig.force("tau", "command with the known current's feed-forward"),),
        description="known current: M, C, D terms of the water velocity added to the command",
    )
    d = d.add(info).connect(command, "CurrentFeedForward.tau").connect(nav.eta, "CurrentFeedForward.eta")
    current = next(w.src for w in d.wires if str(w.dst) == "FleetModel.current")
    d = d.connect(str(current), "CurrentFeedForward.current").connect(nav.nu, "CurrentFeedForward.nu")
    return d, "CurrentFeedForward.tau"


def _measured_velocity(d: AgentDiagram, sig: Signals) -> tuple[AgentDiagram, str]:
    """With sensors on, the computed FDI reads the DVL where in bottom lock (else the estimate) and the gyro."""
    meas = {p.name: p for p in measurement_ports(sig)}
    ins = (meas["velocity"], meas["velocity_valid"], meas["yaw_rate"], sig.velocity("nu_hat"))
    info = BlockInfo("MeasuredVelocity", "sensors", inputs=ins, outputs=(sig.velocity("nu", "measured body velocity"),),
                     period=STEP, description="DVL (or the estimate out of bottom lock) and gyro")  # fmt: skip
    d = d.add(info)
    for name in ("velocity", "velocity_valid", "yaw_rate"):
        d = d.connect(f"Sensors.{name}", f"MeasuredVelocity.{name}")
    return d.connect("NavigationEKF.nu_hat", "MeasuredVelocity.nu_hat"), "MeasuredVelocity.nu"


def _estimator(d: AgentDiagram, problem: FleetProblem, sig: Signals, command: str) -> AgentDiagram:
    spec = problem.onboard.estimator if problem.onboard is not None else None
    if spec is None:
        return d
    info = block_info_of(spec.fdi, sig)
    d = d.add(info)
    nu = "FleetModel.nu"
    if d.has_block("Sensors"):
        d, nu = _measured_velocity(d, sig)
    return d.connect(nu, f"{info.name}.nu").connect(command, f"{info.name}.tau_cmd")


def _actuators(d: AgentDiagram, problem: FleetProblem, sig: Signals, command: str) -> AgentDiagram:
    if problem.actuator is None:
        return d.connect(command, "FleetModel.tau")
    info = block_info_of(problem.actuator, sig)
    d = d.add(info).connect(command, f"{info.name}.tau_cmd").connect(f"{info.name}.tau", "FleetModel.tau")
    if any(p.name == "eta" for p in info.inputs):
        d = d.connect("FleetModel.eta", f"{info.name}.eta")
    return d


def agent_diagram(problem: FleetProblem, name: str = "") -> AgentDiagram:
    """The validated diagram of one agent of ``problem`` (every agent's is the same; values differ per agent).

    Parameters
    ----------
    problem
        A problem as :func:`shoal.scenarios.build.build_runs` makes it (or any problem whose
        blocks declare their ports: ``block_info``, a ``kernel_spec``, or the controller protocol).
    name
        What the diagram is of, for its text.

    Raises
    ------
    shoal.errors.DiagramError
        A block declares no ports, or the diagram does not validate (one line naming block and port).
    """
    sig = problem_signals(problem)
    d = AgentDiagram(step=_step(problem), name=name)
    d = _plant(d, problem, sig)
    d = d.add(block_info_of(problem.reference, sig, "Reference"), leader=True)
    d = _current(d, problem, sig)
    d, nav = _navigation(d, problem, sig)
    d, command, later = _controller(d, problem, sig, nav)
    d, command = _feed_forward(d, problem, sig, nav, command)
    d = _estimator(d, problem, sig, command)
    sensing = problem.onboard.sensing if problem.onboard is not None else None
    if sensing is not None and sensing.model_input:
        d = d.connect(command, "NavigationEKF.tau_cmd")
    d = _actuators(d, problem, sig, command)
    for src, dst in later:
        d = d.connect(src, dst)
    return d.validate()
