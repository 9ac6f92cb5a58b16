"""The block contract: what every block of the closed loop gives an engine, and nothing else.

This package sits below every domain package (controllers, vehicles, faults, sensing,
network) and below the engines, so an engine imports the contract and no domain class
(import contracts in ``pyproject.toml``).  It holds:

- :class:`ControlOutput` and the :class:`Controller` protocol (what a fleet controller
  returns and implements);
- :class:`Channel`, :class:`KernelSpec` and :class:`CompiledBlock`: a controller written as a
  pure per-agent law that every engine runs without knowing its type, and
  :func:`evaluate_block`, the same law on numpy arrays (docs/blocks.md);
- :class:`GraphLike`: what an engine needs of a communication graph.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "Channel",
    "ChannelLeader",
    "CompiledBlock",
    "ControlOutput",
    "Controller",
    "GraphLike",
    "KernelRecord",
    "KernelSpec",
    "PlantSpec",
    "RecordedBlock",
    "channel_name",
    "declared_record",
    "evaluate_block",
    "evaluate_plant",
    "kernel_record_of",
    "plant_spec_of",
]


class GraphLike(Protocol):
    """What an engine and a channel need of a communication graph (:class:`shoal.graphs.graph.CommGraph`)."""

    @property
    def n_agents(self) -> int:
        """Number of agents (the leader not counted)."""
        ...

    def disagreement(self, values: FloatArray, leader: FloatArray, channel: str = "") -> FloatArray:
        """``sum_j a_ij (w_i - w_j) + a_i0 (w_i - w_0)`` per agent, (N, k)."""
        ...


@dataclass(frozen=True)
class ControlOutput:
    """What a controller returns at one instant (arrays (N, 3) unless noted).

    Attributes
    ----------
    tau
        Commanded body-frame thrust tau_H (surge force, sway force, yaw moment).
    xc_dot
        Time derivative of the controller state, (N, n_states).
    z1d, z1d_dot
        The desired trajectory the agent tracks and its rate (earth frame).
    u
        The auxiliary, acceleration-level control of eq. (2.2.16).
    S2
        The second error surface (used by the fault-tolerant compensation).
    """

    tau: FloatArray
    xc_dot: FloatArray
    z1d: FloatArray
    z1d_dot: FloatArray
    u: FloatArray
    S2: FloatArray


class Controller(Protocol):
    """Protocol of a fleet controller."""

    @property
    def scheme(self) -> str:
        """Scheme id (one of SCHEME_IDS)."""
        ...

    @property
    def n_states(self) -> int:
        """Controller states per agent."""
        ...

    def initial_state(self, eta0: FloatArray, nu0: FloatArray, leader_p: FloatArray, leader_v: FloatArray) -> FloatArray:
        """Controller state at the initial time, (N, n_states)."""
        ...

    def control(
        self,
        eta: FloatArray,
        nu: FloatArray,
        xc: FloatArray,
        leader_p: FloatArray,
        leader_v: FloatArray,
        leader_a: FloatArray,
        t: float = 0.0,
    ) -> ControlOutput:
        """Evaluate the control law at time ``t`` (used by fault-tolerant laws)."""
        ...


ChannelLeader = Literal["p", "v", "a", "zero"]


@dataclass(frozen=True)
class Channel:
    """One neighbour message channel of a :class:`KernelSpec`.

    Every agent *sends* ``w_i = send(params, t, c, s, eta, nu, xc)`` (a 3-tuple, computed
    from its own state only); the engine delivers the *disagreement*
    ``e_i = sum_j a_ij (w_i - w_j) + a_i0 (w_i - w_0)`` over ``graph``, with ``w_0``
    the leader's position, velocity, acceleration or zero (``leader``).  A network block
    can sit between the two (the controller never reads another agent's state).
    """

    send: Callable[..., Any]
    graph: GraphLike
    leader: ChannelLeader = "p"


@dataclass(frozen=True)
class KernelSpec:
    """What a controller gives the compiled engine: a pure per-agent law and its frozen data.

    Attributes
    ----------
    step
        ``step(params, t, c, s, eta, nu, xc, e, lp, lv, la) -> (tau, xc_dot, z1d, z1d_dot, u)``
        of ONE agent, in the :mod:`shoal.models` style (arithmetic, ``abs``,
        :func:`shoal.models.ops.sqrt`, ``np.cos``/``np.sin`` of scalars, tuples; no numpy
        array functions): ``params`` the agent's parameter record, ``t`` the time,
        ``c, s = cos psi, sin psi``, ``eta``, ``nu``, ``lp``, ``lv``, ``la`` 3-tuples (own
        pose, body velocity, leader position / velocity / acceleration), ``xc`` the
        ``n_states``-tuple of the agent's controller states, ``e`` the tuple of the
        channels' disagreements (3-tuples, in channel order).  Returns the body thrust
        (3-tuple), the rate of ``xc`` (``n_states``-tuple) and, for the record, the desired
        trajectory, its rate and the earth-frame command (3-tuples).  Defined at module level.
    params
        A ``NamedTuple`` (fields: floats or arrays of shape (N,), or nested ``NamedTuple``,
        e.g. :class:`shoal.models.fossen3.Fossen3` from ``FleetModel.params``); a module-level
        class.  The numpy engine passes it as it is (fields as arrays: ``step`` is then
        vectorised over agents), the compiled engine passes the record of agent i.
    n_states
        Controller states per agent.
    channels
        The neighbour message channels (:class:`Channel`), in the order of ``e``.
    """

    step: Callable[..., Any]
    params: Any
    n_states: int = 0
    channels: tuple[Channel, ...] = ()


@runtime_checkable
class CompiledBlock(Protocol):
    """A controller that the compiled scalar engine runs without knowing its type.

    Implement :meth:`kernel_spec` (and the :class:`Controller` protocol; its ``control``
    can simply be :func:`evaluate_block` of the spec, so the law is written once).
    """

    def kernel_spec(self) -> KernelSpec:
        """The block's law and frozen parameters."""
        ...


def channel_name(k: int) -> str:
    """The name of a block's channel ``k`` in ``graph.disagreement(..., channel=...)`` (``"channel0"``, ...)."""
    return f"channel{k}"


def _columns(x: FloatArray, k: int) -> tuple[Any, ...]:
    return tuple(x[..., j] for j in range(k))


def _stack(parts: Any, n: int) -> FloatArray:
    return np.stack([np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in parts], axis=-1)


def evaluate_block(
    spec: KernelSpec,
    eta: FloatArray,
    nu: FloatArray,
    xc: FloatArray,
    leader_p: FloatArray,
    leader_v: FloatArray,
    leader_a: FloatArray,
    t: float = 0.0,
    heading: int | None = 2,
) -> ControlOutput:
    """The numpy engine's evaluation of a :class:`KernelSpec`: ``step`` on component arrays (N,).

    The same function the compiled engine runs per agent, vectorised over agents by numpy.
    The number of components is the model's (``eta.shape[1]``); ``heading`` is the index of
    the heading angle in ``eta`` (2 in the 3-DOF models; None for a model without one:
    ``c, s = 1, 0``), as :attr:`PlantSpec.heading`.
    """
    n, dof = eta.shape[0], eta.shape[1]
    if heading is None:
        c, s = np.ones(n), np.zeros(n)
    else:
        c, s = np.cos(eta[:, heading]), np.sin(eta[:, heading])
    e_, n_, x_ = _columns(eta, dof), _columns(nu, dof), _columns(xc, spec.n_states)
    leaders = {"p": leader_p, "v": leader_v, "a": leader_a, "zero": np.zeros(dof)}
    es = []
    for k, ch in enumerate(spec.channels):
        w = _stack(ch.send(spec.params, t, c, s, e_, n_, x_), n)
        # each channel its own name: a network (shoal.network.exchange) keeps one state per (channel, graph)
        es.append(_columns(ch.graph.disagreement(w, np.asarray(leaders[ch.leader], dtype=float), channel=channel_name(k)), dof))
    lp, lv, la = (tuple(np.asarray(v, dtype=float)) for v in (leader_p, leader_v, leader_a))
    tau, xcd, z1d, z1dd, u = spec.step(spec.params, t, c, s, e_, n_, x_, tuple(es), lp, lv, la)
    xc_dot = _stack(xcd, n) if spec.n_states else np.zeros((n, 0))
    return ControlOutput(
        tau=_stack(tau, n), xc_dot=xc_dot, z1d=_stack(z1d, n), z1d_dot=_stack(z1dd, n), u=_stack(u, n), S2=np.zeros((n, dof))
    )


# ---------------------------------------------------------------- built-in blocks on the compiled engines
@dataclass(frozen=True)
class KernelRecord:
    """What a built-in block gives the compiled engines: the feature it declares and its frozen parameters.

    An engine reads a block through its record only (never through the block's class): it
    looks up ``feature`` among the features it implements and refuses a block whose feature
    it does not know, naming ``block`` and ``feature``.

    Attributes
    ----------
    block
        The block's name for messages (its class name, e.g. ``"ConsensusDSC"``).
    feature
        The declared feature, ``"<kind>.<variant>"`` (``"law.consensus_dsc"``,
        ``"uncertainty.thesis"``, ``"actuators.faulty"``, ...; the list is in
        docs/architecture.md, "Features").
    values
        The block's parameters by name: numbers, strings, arrays, graphs (:class:`GraphLike`)
        or nested :class:`KernelRecord` s (a fault-tolerant law's base law, an actuator
        stage's faults).
    """

    block: str
    feature: str
    values: Mapping[str, Any] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        """The part of ``feature`` before the first dot (``"law"``, ``"uncertainty"``, ...)."""
        return self.feature.split(".", 1)[0]

    def value(self, key: str) -> Any:
        """``values[key]``; a :class:`KeyError` naming the block and its feature if it is missing."""
        try:
            return self.values[key]
        except KeyError:
            raise KeyError(f"block {self.block} ({self.feature}) declares no value {key!r}") from None


@runtime_checkable
class RecordedBlock(Protocol):
    """A block that the compiled engines run from its :class:`KernelRecord`."""

    def kernel_record(self) -> KernelRecord:
        """The block's declared feature and parameters."""
        ...


def kernel_record_of(block: object) -> KernelRecord | None:
    """``block.kernel_record()``, or None where the block declares no compiled feature (numpy only).

    A record is the declaration of the class that defines ``kernel_record``: an instance of
    a subclass that does not define its own declares no compiled feature (the subclass may
    compute something else than the feature says), so the engines run it in numpy.
    """
    fn = getattr(block, "kernel_record", None)
    if not callable(fn) or "kernel_record" not in vars(type(block)):
        return None
    rec = fn()
    return rec if isinstance(rec, KernelRecord) else None


# ---------------------------------------------------------------- a vehicle model of any DOF on the compiled engines
@dataclass(frozen=True)
class PlantSpec:
    """What a plant (vehicle model) of any number of degrees of freedom gives the compiled engines.

    Attributes
    ----------
    derivatives
        ``derivatives(params, eta, nu, tau) -> (eta_dot, nu_dot)`` of ONE agent, in the
        :mod:`shoal.models` style (numbers and tuples of ``dof`` numbers; defined at module
        level): the kinematics and the kinetics of the model.
    params
        A ``NamedTuple`` (fields: numbers or arrays (N,), or nested ``NamedTuple`` s; a
        module-level class), as :attr:`KernelSpec.params`.
    dof
        Components of the pose ``eta``, the velocity ``nu`` and the force ``tau``.
    heading
        The index in ``eta`` of the heading angle (the ``c, s = cos, sin`` a controller's
        :attr:`KernelSpec.step` receives), or None for a model without one (``c, s = 1, 0``).
    """

    derivatives: Callable[..., Any]
    params: Any
    dof: int
    heading: int | None = None


def evaluate_plant(spec: PlantSpec, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The numpy engine's evaluation of a :class:`PlantSpec`: ``derivatives`` on component arrays (N,).

    The function the compiled engine runs per agent, vectorised over agents by numpy, so that a
    plant's ``derivatives(eta, nu, tau)`` method can be this call and its dynamics are written once.
    """
    n, dof = eta.shape[0], spec.dof
    ed, nd = spec.derivatives(spec.params, _columns(eta, dof), _columns(nu, dof), _columns(tau, dof))
    return _stack(ed, n), _stack(nd, n)


def plant_spec_of(plant: object) -> PlantSpec | None:
    """``plant.plant_spec()``, or None where the plant declares none."""
    fn = getattr(plant, "plant_spec", None)
    if not callable(fn):
        return None
    spec = fn()
    return spec if isinstance(spec, PlantSpec) else None


def declared_record(block: object) -> KernelRecord:
    """:func:`kernel_record_of` ``(block)``, or a record with no feature (``feature == ""``) naming the block's class.

    What a block holds of another block (a fault-tolerant law's base law, a law's bound) and
    what an engine reads of each block: always a record, so that an engine refusing it can
    name the block.
    """
    rec = kernel_record_of(block)
    return rec if rec is not None else KernelRecord(type(block).__name__, "")
