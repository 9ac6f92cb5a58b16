"""One step function: :func:`init` and :func:`advance` over an explicit :class:`RunState`.

::

    import shoal
    from shoal import sim

    problem = shoal.load("thesis/3.7.2").problem(scheme="semi_desired")
    state = sim.init(problem)                       # engine fixed here ("auto": compiled where it can)
    for _ in range(100):
        state, out = sim.advance(problem, state)    # one step: out.eta, out.tau, ... of every agent
    state, out = sim.advance(problem, state, steps=500, inputs={"tau": my_thrust})   # a command from outside

A :class:`RunState` holds everything that evolves in the run: the closed-loop state, the step
counter, the discrete state of the blocks (network rings and packets in flight, the
estimator's mean and covariance, the FDI's state, held actuator values, sensor lock and
bias, the random draws), and the engine chosen at :func:`init`.  It is plain data: it
copies (:meth:`RunState.copy`) and pickles, and a run advanced in any number of chunks, or
saved and resumed in another process, gives the same numbers as one :func:`shoal.sim.simulate`
call on the same engine, to the bit.  :func:`advance` advances the state it is given *in
place* (its arrays are reused) and returns it: copy a state first to branch a run.

``init`` and ``advance`` also take a sequence of problems (a batch): the state is then a
:class:`BatchState` of one :class:`RunState` per problem and the outputs are stacked along a
leading batch axis.

What a study changes per episode or per draw (a gain, a fault's onset or severity, the
network's loss, the initial state) is given to :func:`init` as ``values``, dotted paths into
the problem, without rebuilding it from its scenario::

    state = sim.init(problem, values={"actuator.faults[0].onset": 12.0, "network.default.loss": 0.3})
    batch = sim.init([problem] * 64, values=[{"eta0": x0} for x0 in draws])   # one per problem

(:func:`with_values` gives the changed problem itself).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from shoal.errors import SimulationError
from shoal.math.dataclass_tree import replace_path, rewrite_leaves
from shoal.sim import numpy_stepper
from shoal.sim.engines import blocks, dof_loop, scalar, scalar_network, scalar_onboard, scalar_steps, simd_steps
from shoal.sim.integrators import ExplicitRK, rk4
from shoal.sim.numpy_stepper import StepSignals
from shoal.sim.problem import FleetProblem, check_lock_onsets
from shoal.sim.result import divergence_message

FloatArray = NDArray[np.float64]

__all__ = [
    "INPUTS",
    "BatchState",
    "Received",
    "RunState",
    "SimdRuns",
    "StackedRuns",
    "StepSignals",
    "advance",
    "estimate",
    "init",
    "received",
    "received_each",
    "with_values",
]

#: What :func:`init` and :func:`with_values` take: dotted paths into a problem and their new values.
Values = Mapping[str, Any]

#: the names of the signals of :class:`StepSignals` (and of the kernel's records)
_SIGNALS = tuple(f.name for f in fields(StepSignals))

#: The ports :func:`advance` lets a caller drive from outside, with their shape per agent.
INPUTS = {
    "tau": "the thrust command of every agent (N, DOF), body frame, in place of the controllers'",
    "tau_residual": "a thrust (N, DOF), body frame, added to the controllers' command (before the actuators and faults)",
}


@dataclass
class RunState:
    """Everything that evolves in one run, and the engine that advances it (fixed at :func:`init`).

    Attributes
    ----------
    engine
        ``"numpy"`` or ``"numba"`` (the compiled scalar kernel).
    engine_reason
        Why that engine (``"asked for"``, or what ``"auto"`` found).
    integrator
        The fixed-step integrator of the run.
    threshold
        The divergence threshold.
    seed
        The seed the random processes were drawn from (None: the scenario's own seeds).
    problem
        The problem as run (the scenario's, or re-seeded by ``seed``).
    run
        The engine's state: a :class:`~shoal.sim.numpy_stepper.NumpyRun` or, compiled, a
        :class:`~shoal.sim.engines.scalar.CompiledRun` whose state arrays the kernel updates.
    X
        The closed-loop state ``[eta | nu | controller states]`` (N, nx) (compiled: the
        kernel's array; numpy: ``run.X``).
    k
        Steps done.
    status, t_diverged, message
        ``"ok"`` or ``"diverged"`` (then :func:`advance` does nothing), when and why.
    outputs
        The signals at step ``k`` (what :func:`advance` returned last; at :func:`init`, those
        at the start time).
    """

    engine: str
    engine_reason: str
    integrator: ExplicitRK
    threshold: float
    seed: int | None
    problem: FleetProblem
    run: Any
    X: FloatArray
    k: int = 0
    status: str = "ok"
    t_diverged: float | None = None
    message: str = ""
    outputs: StepSignals | None = None

    @property
    def n_steps(self) -> int:
        """Steps of the whole run."""
        return round((self.problem.t_final - self.problem.t0) / self.integrator.dt)

    @property
    def t(self) -> float:
        """The time of the state (s)."""
        return float(self.problem.t0 + self.k * self.integrator.dt)

    @property
    def done(self) -> bool:
        """True at the end of the run or after a divergence."""
        return self.status != "ok" or self.k >= self.n_steps

    def copy(self) -> RunState:
        """An independent copy (to branch a run: :func:`advance` changes the state it is given)."""
        return copy.deepcopy(self)


@dataclass
class StackedRuns:
    """Problems of one structure advanced together by one compiled call per step window.

    ``members``: their indices in the batch; ``group``: the stacked kernel records
    (:class:`shoal.sim.batch.StackedGroup`, whose arrays the kernel updates in place);
    ``X`` (B, N, nx) their states; ``k`` the steps done (the same for all); ``live`` (B,)
    0 for a problem that diverged (it takes no more steps); ``k_stop`` (B,) where each stopped.
    """

    members: list[int]
    group: Any
    integrator: ExplicitRK
    threshold: float
    X: FloatArray
    k: int
    n_steps: int
    live: NDArray[np.int64]
    k_stop: NDArray[np.int64]
    outputs: StepSignals | None = None


@dataclass
class SimdRuns:
    """Problems of one structure advanced together on the SIMD lane kernel (``engine = "simd"``).

    ``members``: their indices in the batch; ``run``: the kernel's lane-layout state
    (:class:`shoal.sim.engines.simd_steps.SimdSteps`, advanced in place); ``k`` the steps done (the
    same for all); ``live`` (B,) 0 for a problem that diverged; ``k_stop`` (B,) where each stopped.
    """

    members: list[int]
    run: simd_steps.SimdSteps
    integrator: ExplicitRK
    threshold: float
    k: int
    n_steps: int
    live: NDArray[np.int64]
    k_stop: NDArray[np.int64]
    outputs: StepSignals | None = None
    engine: str = "simd"

    @property
    def X(self) -> FloatArray:
        """The closed-loop states (B, N, nx) (a copy, read from the lanes; zeros for a diverged problem)."""
        return simd_steps.state(self.run)


@dataclass
class BatchState:
    """The state of a batch of problems (same order as given to :func:`init`).

    Problems the SIMD lane kernel runs (DSC fleets of 3-DOF vehicles, with or without actuator faults,
    the fault-tolerant compensation and the packet network; no on-board blocks; ``engine`` ``"auto"`` or
    ``"simd"``) are advanced together on it (:class:`SimdRuns`); others the compiled scalar kernel can
    stack (one structure: agents, controller states, steps; no network or on-board blocks) together on
    it (:class:`StackedRuns`);
    one compiled call per group and step window either way; the rest each by its own :class:`RunState`.

    Attributes
    ----------
    singles
        Problem index -> its own :class:`RunState`.
    stacks
        The stacked groups (:class:`SimdRuns` and :class:`StackedRuns`).
    outputs
        The signals of every problem at its last step, stacked along a leading batch axis.
    """

    size: int
    singles: dict[int, RunState]
    stacks: list[StackedRuns | SimdRuns]
    outputs: StepSignals | None = None
    #: (agents, DOF) of the batch's problems, found by the first :func:`advance` with inputs (a learning
    #: environment's every step would otherwise look at every problem again)
    fleet_size: tuple[int, int] | None = None

    def __len__(self) -> int:
        return self.size

    @property
    def k(self) -> NDArray[np.int64]:
        """Steps done by each problem (B,)."""
        out = np.zeros(self.size, dtype=np.int64)
        for b, st in self.singles.items():
            out[b] = st.k
        for g in self.stacks:
            out[g.members] = np.where(g.live != 0, g.k, g.k_stop)
        return out

    @property
    def status(self) -> list[str]:
        """``"ok"`` or ``"diverged"`` for each problem."""
        out = ["ok"] * self.size
        for b, st in self.singles.items():
            out[b] = st.status
        for g in self.stacks:
            for j in np.flatnonzero(g.live == 0):
                out[g.members[j]] = "diverged"
        return out

    @property
    def diverged(self) -> NDArray[np.bool_]:
        """True for each problem that diverged (B,)."""
        out = np.zeros(self.size, dtype=bool)
        for b, st in self.singles.items():
            out[b] = st.status != "ok"
        for g in self.stacks:
            out[g.members] = g.live == 0
        return out

    @property
    def done(self) -> bool:
        """True when every run of the batch is done."""
        return all(s.done for s in self.singles.values()) and all(g.k >= g.n_steps or not g.live.any() for g in self.stacks)

    def copy(self) -> BatchState:
        """An independent copy."""
        return copy.deepcopy(self)


# ---------------------------------------------------------------------------------------------- init


def with_values(problem: FleetProblem, values: Values | None) -> FleetProblem:
    """``problem`` with the fields at the dotted paths of ``values`` replaced (the problem itself if none).

    A path names fields of the problem and of the blocks it holds, with ``[i]`` for an entry
    of a list: ``"controller.gains.lambda1"``, ``"controller.base.gains.epsilon"`` (a
    fault-tolerant law wraps the healthy one), ``"actuator.faults[0].onset"``,
    ``"actuator.faults[0].severity"``, ``"network.default.loss"``, ``"eta0"``, ``"t_final"``.  Every
    block on the way is rebuilt by :func:`dataclasses.replace`, so its own checks see the new
    value (a severity of 1.5 is refused as it is in a scenario file).  The FDI's reports are
    the controller's knowledge (``"controller.fdi.reports[0].severity"``): changing a true
    fault does not change what the FDI reported.

    Raises
    ------
    SimulationError
        ``values[PATH]: ...``: a path that does not exist (the fields that do are listed) or a
        value its block refuses.
    """
    if not values:
        return problem
    if not isinstance(values, Mapping):
        raise SimulationError(
            f"values must map dotted paths to values (e.g. {{'network.default.loss': 0.2}}), got {type(values).__name__}"
        )
    out = problem
    for path, value in values.items():
        try:
            out = replace_path(out, str(path), value)
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            raise SimulationError(msg if msg.startswith(f"{path}:") else f"values[{path!r}]: {msg}") from None
    if not isinstance(out, FleetProblem):  # pragma: no cover - replace keeps the type
        raise SimulationError("values: the result is not a problem")
    return out


def _reseeded(problem: FleetProblem, seed: int) -> FleetProblem:
    """``problem`` with every ``seed`` field of its network and on-board blocks drawn from ``seed``.

    The seeds are found by name at any depth of the problem's dataclass fields (no block
    class is named here), in field order; the k-th is drawn from ``SeedSequence([seed, 3, k])``.
    """
    count = 0

    def number(name: str, value: Any) -> Any:
        nonlocal count
        if name == "seed" and isinstance(value, int) and not isinstance(value, bool):
            count += 1
            return int(np.random.SeedSequence([int(seed), 3, count - 1]).generate_state(1, dtype=np.uint32)[0])
        return None

    changes: dict[str, Any] = {}
    for f in fields(problem):
        if f.name in ("network", "onboard") and getattr(problem, f.name) is not None:
            changes[f.name] = rewrite_leaves(getattr(problem, f.name), number)
    return replace(problem, **changes) if changes else problem


def _engine_for(problem: FleetProblem, integ: ExplicitRK, engine: str) -> tuple[str, str]:
    """(engine, why) for a stepped run: the compiled scalar kernel where it runs the problem, else numpy."""
    if engine == "simd":
        raise SimulationError(
            "engine='simd' steps batches only: init([problem, ...], engine='simd'); one problem steps on 'auto', "
            "'numba' or 'numpy'"
        )
    if engine == "numpy":
        return "numpy", "asked for"
    why = blocks.unsupported_reason(problem, integ)
    if why is None:
        return "numba", "asked for" if engine == "numba" else "the scalar kernel runs every block of the problem"
    if engine == "numba":
        raise SimulationError(f"engine='numba' cannot run this problem: {why}; use engine='auto' or 'numpy'")
    return "numpy", f"numba: {why}"


def _init_one(problem: FleetProblem, seed: int | None, engine: str | None, values: Values | None = None) -> RunState:
    problem = with_values(problem, values)
    integ = problem.integrator if problem.integrator is not None else rk4(0.01)
    if not isinstance(integ, ExplicitRK):
        raise SimulationError(
            "init/advance need a fixed-step integrator (an adaptive one has no step grid); "
            "use simulation.integrator = 'rk4' or simulate() for an adaptive run"
        )
    check_lock_onsets(problem, integ.dt)
    if seed is not None:
        problem = _reseeded(problem, seed)
    name, why = _engine_for(problem, integ, problem.engine if engine is None else engine)
    threshold = float(problem.divergence_threshold)
    if name == "numba":
        crun = blocks.prepare_compiled(problem, integ, 1, threshold)
        if crun is None:  # a model of any DOF: the loop generated for it (dof_loop)
            drun = dof_loop.prepare_dof(problem, integ, threshold)
            st = RunState(name, why, integ, threshold, seed, problem, drun, drun.X0.copy())
            st.outputs = _dof_window(st, 0, 0, None)  # the initial record, as simulate's first
            return st
        st = RunState(name, why, integ, threshold, seed, problem, crun, crun.prepared.X0.copy())
        st.outputs = _kernel_window(st, -1, 0, None)  # the initial record, as simulate's first
        return st
    nrun = numpy_stepper.start(problem, integ)
    st = RunState(name, why, integ, threshold, seed, problem, nrun, nrun.X)
    st.outputs = numpy_stepper.signals(problem, nrun, numpy_stepper.controller_of(problem, nrun), 0)
    return st


@overload
def init(
    problem: FleetProblem, seed: int | None = None, *, engine: str | None = None, values: Values | None = None
) -> RunState: ...
@overload
def init(
    problem: Sequence[FleetProblem],
    seed: int | None = None,
    *,
    engine: str | None = None,
    values: Values | Sequence[Values] | None = None,
) -> BatchState: ...
def init(
    problem: FleetProblem | Sequence[FleetProblem],
    seed: int | None = None,
    *,
    engine: str | None = None,
    values: Values | Sequence[Values] | None = None,
) -> RunState | BatchState:
    """The state of a run (or of a batch of runs) at its start time.

    Parameters
    ----------
    problem
        The problem of one run (:meth:`shoal.Scenario.problem`), or a sequence of them.
    seed
        ``None``: the scenario's own seeds.  An integer: every random process of the run
        (network losses and jitter, sensor noise, a Gauss-Markov current) draws its seed
        from it (a batch: problem ``b`` from ``seed + b``).
    engine
        ``"auto"`` (the compiled scalar kernel where it runs every block of the problem, else
        numpy), ``"numba"`` or ``"numpy"``; default: the problem's own.  Fixed for the run.
    values
        Fields of the problem to change for this run, by dotted path (:func:`with_values`):
        gains, fault onsets and severities, the network's loss, the initial state.  A batch:
        one mapping for every problem, or a sequence of mappings (one per problem).  The
        state's :attr:`RunState.problem` is the changed problem; :func:`advance` takes the
        problem given here.

    Raises
    ------
    SimulationError
        An adaptive integrator, an engine that cannot run the problem (naming why), a path
        of ``values`` that does not exist or a value its block refuses.
    """
    if isinstance(problem, FleetProblem):
        if values is not None and not isinstance(values, Mapping):
            raise SimulationError("values of one problem must be one mapping of dotted paths to values")
        return _init_one(problem, seed, engine, values)
    probs = list(problem)
    if not probs:
        raise SimulationError("init needs at least one problem, got an empty sequence")
    probs = _batch_values(probs, values)
    sizes = sorted({(p.plant.fleet.n_agents, p.plant.fleet.dof) for p in probs})
    if len(sizes) > 1:  # the outputs are stacked along the batch
        raise SimulationError(f"a batch needs problems of one fleet size (agents, dof), got {sizes}; init each size apart")
    if seed is not None:
        probs = [_reseeded(p, seed + b) for b, p in enumerate(probs)]
    stacks = _stack(probs, engine)
    stacked = {b for g in stacks for b in g.members}
    singles = {b: _init_one(p, None, _single_engine(p, engine)) for b, p in enumerate(probs) if b not in stacked}
    if seed is not None:
        for b, st in singles.items():
            st.seed = seed + b
    state = BatchState(len(probs), singles, stacks)
    state.outputs = _gather(state)
    return state


def _single_engine(problem: FleetProblem, engine: str | None) -> str | None:
    """The engine of a problem of a batch that runs alone: what the SIMD kernel does not run keeps the scalar path."""
    asked = problem.engine if engine is None else engine
    return "auto" if asked == "simd" else engine


def _batch_values(probs: list[FleetProblem], values: Values | Sequence[Values] | None) -> list[FleetProblem]:
    """The problems of a batch with ``values`` applied (one mapping for all, or one per problem)."""
    if values is None:
        return probs
    if isinstance(values, Mapping):
        return [with_values(p, values) for p in probs]
    per = list(values)
    if len(per) != len(probs):
        raise SimulationError(f"values: {len(per)} mappings for {len(probs)} problems; give one per problem (or one for all)")
    out = []
    for b, (p, v) in enumerate(zip(probs, per, strict=True)):
        try:
            out.append(with_values(p, v))
        except SimulationError as exc:
            raise SimulationError(f"problem {b} of the batch: {exc}") from None
    return out


def _stack(probs: list[FleetProblem], engine: str | None) -> list[StackedRuns | SimdRuns]:
    """The problems of ``probs`` the SIMD kernel runs (``engine`` ``"auto"`` or ``"simd"``), then those the
    compiled scalar batch step kernel can stack, grouped by structure."""
    integs = {p.integrator if p.integrator is not None else rk4(0.01) for p in probs}
    asked = {p.engine if engine is None else engine for p in probs}
    if len(integs) != 1 or not scalar.numba_available():
        return []
    integ = next(iter(integs))
    if not isinstance(integ, ExplicitRK):
        return []
    out: list[StackedRuns | SimdRuns] = []
    if not asked - {"auto", "simd"}:
        out += _simd_stacks(probs, integ)
    taken = {b for g in out for b in g.members}
    if asked - {"auto", "numba", "simd"} or len(taken) == len(probs):
        return out
    rest = [b for b in range(len(probs)) if b not in taken]
    for g in _scalar_stacks([probs[b] for b in rest], integ):
        g.members = [rest[j] for j in g.members]
        out.append(g)
    return out


def _simd_stacks(probs: list[FleetProblem], integ: ExplicitRK) -> list[StackedRuns | SimdRuns]:
    """The problems of ``probs`` the SIMD kernel runs, one :class:`SimdRuns` per group (a single problem too)."""
    from shoal.sim.engines import simd_driver

    for p in probs:
        check_lock_onsets(p, integ.dt)
    out: list[StackedRuns | SimdRuns] = []
    idx = simd_driver.supported_indices(probs, integ)
    for key, members in simd_steps.groups(probs, idx, integ).items():
        run = simd_steps.prepare(probs, members, integ, key)
        if run is None:
            continue
        B = len(members)
        g = SimdRuns(list(members), run, integ, run.threshold, 0, run.n_steps, np.ones(B, dtype=np.int64),
                     np.zeros(B, dtype=np.int64))  # fmt: skip
        g.outputs = _simd_window(g, -1, 0, None)  # the initial record
        out.append(g)
    return out


def _scalar_stacks(probs: list[FleetProblem], integ: ExplicitRK) -> list[StackedRuns]:
    """The problems of ``probs`` the compiled scalar batch step kernel can stack, grouped by structure."""
    from shoal.sim import batch  # the stacking of simulate_batch (imports simulate: not at module level)

    thresholds = {float(p.divergence_threshold) for p in probs}
    if len(thresholds) != 1:
        return []
    threshold = thresholds.pop()
    for p in probs:
        check_lock_onsets(p, integ.dt)
    plan = batch.plan_batch(probs, integ, 1)
    stacks = []
    for key, idx in plan.groups.items():
        if len(idx) < 2:
            continue
        g = batch.stack_group(probs, plan, key, idx, integ, 1, threshold)
        if g is None:
            continue
        B = len(g.idx)
        run = StackedRuns(list(g.idx), g, integ, threshold, g.X0, 0, key[2], np.ones(B, dtype=np.int64),
                          np.zeros(B, dtype=np.int64))  # fmt: skip
        run.outputs = _stacked_window(run, -1, 0, None)  # the initial record
        stacks.append(run)
    if stacks:
        scalar_steps.steps_kernel()
    return stacks


def _stacked_window(run: StackedRuns, k_first: int, k_last: int, cmd: FloatArray | None, mode: int = 1) -> StepSignals:
    """Steps ``k_first .. k_last - 1`` of every live problem of ``run`` in one compiled call; their last signals."""
    g = run.group
    B, n = run.X.shape[0], run.X.shape[1]
    rows = max(1, k_last - k_first)
    rec = scalar._records(rows, 1, n, (B,))
    outcome = np.zeros((B, 2), dtype=np.int64)
    cmds = np.zeros((B, n, g.stepper.window.cmd.shape[1])) if cmd is None else cmd
    window = np.array([k_first, k_last], dtype=np.int64)
    scalar_steps.run_window(run.X, g.stepper, window, cmds, 0 if cmd is None else mode, run.live, g.ref_idx, g.lead,
                            g.law, g.mc, g.mp, g.fdi, g.act, rec, outcome)  # fmt: skip
    run.k = max(k_last, 0)
    last = np.clip(outcome[:, 0] - 1, 0, None)
    sel = np.arange(B)
    cols = {name: np.asarray(getattr(rec, name)[sel, last]) for name in _SIGNALS}
    gone = (outcome[:, 1] >= 0) & (run.live != 0)
    if gone.any():
        run.live[gone] = 0
        run.k_stop[gone] = outcome[gone, 1] + 1
        d = cols["eta"].shape[2]
        for j in np.flatnonzero(gone):
            cols["t"][j] = g.times[run.k_stop[j]]
            cols["eta"][j], cols["nu"][j] = run.X[j, :, 0:d], run.X[j, :, d : 2 * d]
            for name in ("tau", "tau_applied", "z1d", "z1d_dot", "u", "leader"):
                cols[name][j] = np.nan
    dead = (run.live == 0) & ~gone
    if dead.any() and run.outputs is not None:  # a problem that stopped earlier keeps its last signals
        for name in _SIGNALS:
            cols[name][dead] = np.asarray(getattr(run.outputs, name))[dead]
    out = StepSignals(**cols)
    run.outputs = out
    return out


def _simd_window(run: SimdRuns, k_first: int, k_last: int, cmd: FloatArray | None, mode: int = 2) -> StepSignals:
    """Steps ``k_first .. k_last - 1`` of every live problem of ``run`` in one SIMD kernel call; their last signals
    (a problem that diverged: NaN from then on; one that stopped earlier keeps its last signals)."""
    w = simd_steps.window(run.run, k_first, k_last, cmd, mode)
    run.k = max(k_last, 0)
    cols: dict[str, Any] = {"t": w.t, **w.signals, "leader": w.leader}
    gone = (w.k_div >= 0) & (run.live != 0)
    if gone.any():
        run.live[gone] = 0
        run.k_stop[gone] = w.k_div[gone] + 1
        cols["t"][gone] = run.run.lead[0][run.k_stop[gone]]
        cols["leader"][gone] = np.nan
    dead = (run.live == 0) & ~gone
    if dead.any() and run.outputs is not None:
        for name in _SIGNALS:
            cols[name][dead] = np.asarray(getattr(run.outputs, name))[dead]
    out = StepSignals(**cols)
    run.outputs = out
    return out


def _gather(state: BatchState) -> StepSignals:
    """The outputs of every problem of ``state``, stacked in batch order."""
    if not state.singles and len(state.stacks) == 1 and state.stacks[0].members == list(range(state.size)):
        assert state.stacks[0].outputs is not None
        return state.stacks[0].outputs  # one stack of the whole batch, in order (new arrays at every window)
    parts: dict[int, StepSignals] = {b: st.outputs for b, st in state.singles.items() if st.outputs is not None}
    cols: dict[str, Any] = {}
    for f in fields(StepSignals):
        first = next(iter(parts.values()), None)
        shape: tuple[int, ...]
        if first is not None:
            shape = np.shape(getattr(first, f.name))
        else:
            assert state.stacks[0].outputs is not None
            shape = np.shape(getattr(state.stacks[0].outputs, f.name))[1:]
        arr = np.empty((state.size, *shape))
        for b, o in parts.items():
            arr[b] = getattr(o, f.name)
        for g in state.stacks:
            assert g.outputs is not None
            arr[g.members] = getattr(g.outputs, f.name)
        cols[f.name] = arr
    return StepSignals(**cols)


# ---------------------------------------------------------------------------------------------- advance


def _own_copy(x: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    """``x`` broadcast to ``shape`` as a writable C-contiguous copy of its own: a read-only view (what
    ``np.broadcast_to`` gives) would be another argument type to the compiled kernels, so a second compile."""
    return np.array(np.broadcast_to(x, shape), dtype=np.float64, order="C")


def _command(problem: FleetProblem, inputs: Mapping[str, Any] | None) -> tuple[FloatArray | None, int]:
    """The command of ``inputs`` (validated) and its mode: 0 none, 1 in place of the controllers' (``tau``),
    2 added to theirs (``tau_residual``)."""
    if not inputs:
        return None, 0
    unknown = sorted(set(inputs) - set(INPUTS))
    if unknown:
        raise SimulationError(f"inputs: unknown port {unknown[0]!r}; the ports are {', '.join(sorted(INPUTS))}")
    if len(inputs) > 1:
        raise SimulationError(
            "inputs: give 'tau' (in place of the controllers' command) or 'tau_residual' (added to it), not both"
        )
    port = next(iter(inputs))
    n, dof = problem.plant.fleet.n_agents, problem.plant.fleet.dof
    try:
        cmd = _own_copy(np.asarray(inputs[port], dtype=np.float64), (n, dof))
    except (TypeError, ValueError):
        raise SimulationError(f"inputs[{port!r}] must be numbers of shape ({n}, {dof}) (agents x dof)") from None
    if not np.all(np.isfinite(cmd)):
        agent = int(np.argwhere(~np.isfinite(cmd))[0][0]) + 1
        raise SimulationError(f"inputs[{port!r}] of agent {agent} is not a finite number")
    return cmd, 1 if port == "tau" else 2


def _numpy_command(cmd: FloatArray | None, mode: int) -> numpy_stepper.Command | None:
    """The numpy engine's form of a command: the array (in place of the controllers') or a Residual."""
    return numpy_stepper.Residual(cmd) if mode == 2 and cmd is not None else cmd


def _rows(rec: Any, n: int) -> StepSignals:
    """The first ``n`` rows of recorded signals (a :class:`numpy_stepper.Recorder` or the kernel's records), copied."""
    return StepSignals(**{name: np.array(getattr(rec, name)[:n]) for name in _SIGNALS})


def _advance_numpy(
    st: RunState, steps: int, cmd: numpy_stepper.Command | None, record: bool
) -> tuple[StepSignals, StepSignals | None]:
    run: numpy_stepper.NumpyRun = st.run
    rec = numpy_stepper.Recorder(st.problem, max(1, min(steps, st.n_steps - st.k)), 1) if record else None
    ctrl = numpy_stepper.controller_of(st.problem, run)  # once per call: the steps and the last signals share it
    numpy_stepper.steps(st.problem, st.integrator, run, steps, st.threshold, recorder=rec, command=cmd, ctrl=ctrl)
    st.X, st.k = run.X, run.k
    st.status, st.t_diverged, st.message = run.status, run.t_diverged, run.message
    rows = None if rec is None else _rows(rec, rec.k)
    if st.status != "ok":
        return _raw_signals(st), rows
    if rows is not None and rows.eta.shape[0]:  # the last recorded step is the last step
        return StepSignals(**{name: np.array(getattr(rows, name)[-1]) for name in _SIGNALS}), rows
    return numpy_stepper.signals(st.problem, run, ctrl, run.k, cmd), rows


def _kernel_window(
    st: RunState, k_first: int, k_last: int, cmd: FloatArray | None, trace: list[StepSignals] | None = None, mode: int = 1
) -> StepSignals:
    """Run the compiled kernel over steps ``k_first .. k_last - 1`` (-1: the initial record) and return the last record;
    ``trace`` (if given) receives the signals of every step taken."""
    crun: scalar.CompiledRun = st.run
    n = st.X.shape[0]
    base = crun.prepared.stepper
    window = scalar.Window(
        k_first, k_last, np.zeros((n, base.window.cmd.shape[1])) if cmd is None else cmd, 0 if cmd is None else mode
    )
    stepper = base._replace(record_every=1, window=window)
    rec = scalar._records(max(1, k_last - k_first), 1, n)
    k_rec, k_div = blocks.run_kernel(st.problem, crun.arguments(st.X, stepper, rec), crun.kernel)
    if trace is not None:
        trace.append(_rows(rec, k_rec))
    if k_div >= 0:
        st.k = k_div + 1
        st.status = "diverged"
        st.t_diverged = float(base.times[st.k])
        st.message = divergence_message(st.threshold, st.t_diverged)
        return _raw_signals(st)
    st.k = max(k_last, 0)
    row = k_rec - 1
    return StepSignals(
        float(rec.t[row]), rec.eta[row].copy(), rec.nu[row].copy(), rec.tau[row].copy(), rec.tau_applied[row].copy(),
        rec.z1d[row].copy(), rec.z1d_dot[row].copy(), rec.u[row].copy(), rec.leader[row].copy(),
    )  # fmt: skip


def _dof_window(
    st: RunState, k_first: int, k_last: int, cmd: FloatArray | None, trace: list[StepSignals] | None = None, mode: int = 1
) -> StepSignals:
    """The generated loop of a model of any DOF over steps ``k_first .. k_last - 1``; the last record (``trace``: every
    step taken). Its window records step ``k_first`` too (the state it starts from): the trace leaves it out."""
    w = dof_loop.run_window(st.run, st.X, k_first, k_last, cmd, mode)
    if trace is not None:
        r = w.rows
        trace.append(StepSignals(w.t[1:r].copy(), w.eta[1:r].copy(), w.nu[1:r].copy(), w.sig[0, 1:r].copy(),
                                 w.sig[0, 1:r].copy(), w.sig[1, 1:r].copy(), w.sig[2, 1:r].copy(), w.sig[3, 1:r].copy(),
                                 w.leader[1:r].copy()))  # fmt: skip
    if w.k_div >= 0:
        st.k = w.k_div + 1
        st.status = "diverged"
        st.t_diverged = float(st.run.times[st.k])
        st.message = divergence_message(st.threshold, st.t_diverged)
        return _raw_signals(st)
    st.k = k_last
    j = w.rows - 1
    return StepSignals(float(w.t[j]), w.eta[j].copy(), w.nu[j].copy(), w.sig[0, j].copy(), w.sig[0, j].copy(),
                       w.sig[1, j].copy(), w.sig[2, j].copy(), w.sig[3, j].copy(), w.leader[j].copy())  # fmt: skip


def _raw_signals(st: RunState) -> StepSignals:
    """A diverged run's pose and velocity, the controllers' signals NaN (they mean nothing there)."""
    d = st.problem.plant.fleet.dof
    nan = np.full((st.X.shape[0], d), np.nan)
    return StepSignals(st.t, st.X[:, 0:d].copy(), st.X[:, d : 2 * d].copy(), nan, nan.copy(), nan.copy(), nan.copy(),
                       nan.copy(), np.full(d, np.nan))  # fmt: skip


def _advance_one(
    problem: FleetProblem, st: RunState, steps: int, inputs: Mapping[str, Any] | None, record: bool = False
) -> StepSignals:
    """Advance one run; the state's own problem is stepped (``init`` may have re-seeded it), the caller's is checked.

    Returns the signals at the last step or, with ``record``, those of every step taken (a leading time axis)."""
    if not isinstance(st, RunState):
        raise SimulationError(f"advance needs the RunState that init returned, got {type(st).__name__}")
    if problem.plant.fleet.n_agents != st.X.shape[0] or problem.t_final != st.problem.t_final:
        raise SimulationError("advance: this state was made from another problem; pass the problem given to init")
    cmd, mode = _command(problem, inputs)
    if st.done or steps == 0:
        assert st.outputs is not None
        return _rows(StepSignals(**{k: np.asarray(getattr(st.outputs, k))[None] for k in _SIGNALS}), 0) if record else st.outputs
    k1 = min(st.n_steps, st.k + steps)
    if st.engine == "numpy":
        st.outputs, rows = _advance_numpy(st, steps, _numpy_command(cmd, mode), record)
    else:
        trace: list[StepSignals] | None = [] if record else None
        if isinstance(st.run, dof_loop.DofRun):
            st.outputs = _dof_window(st, st.k, k1, cmd, trace, mode)
        else:
            st.outputs = _kernel_window(st, st.k, k1, cmd, trace, mode)
        rows = trace[0] if trace else None
    return rows if record and rows is not None else st.outputs


def _batch_command(
    probs: list[FleetProblem], inputs: Mapping[str, Any] | None, state: BatchState
) -> tuple[FloatArray | None, int]:
    """The command of ``inputs`` for a batch, (B, N, DOF), and its mode (:func:`_command`)."""
    if not inputs:
        return None, 0
    if state.fleet_size is None:
        plants = {id(p.plant): p.plant for p in probs}  # a batch of copies of one problem shares its plant: sized once
        sizes = {(pl.fleet.n_agents, pl.fleet.dof) for pl in plants.values()}
        if len(sizes) != 1:
            raise SimulationError("inputs for a batch need problems of one fleet size (agents x dof)")
        state.fleet_size = sizes.pop()
    n, dof = state.fleet_size
    port = next(iter(inputs))
    _, mode = _command(probs[0], {k: np.zeros((n, dof)) for k in inputs})  # unknown ports, two ports: refused
    try:
        raw = np.asarray(inputs[port], dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"inputs[{port!r}] of a batch must be numbers of shape (B={len(probs)}, {n}, {dof})") from None
    if raw.ndim == 3 and raw.shape[0] != len(probs):
        raise SimulationError(f"inputs[{port!r}] of a batch must have shape (B={len(probs)}, N, DOF), got {raw.shape}")
    try:
        cmd = _own_copy(raw, (len(probs), n, dof))
    except ValueError:
        raise SimulationError(
            f"inputs[{port!r}] of a batch must have shape (B={len(probs)}, {n}, {dof}) or ({n}, {dof})"
        ) from None
    if not np.all(np.isfinite(cmd)):
        b = int(np.argwhere(~np.isfinite(cmd))[0][0])
        try:
            _command(probs[b], {port: cmd[b]})
        except SimulationError as exc:
            raise SimulationError(f"problem {b} of the batch: {exc}") from None
    return cmd, mode


@overload
def advance(
    problem: FleetProblem, state: RunState, steps: int = 1, inputs: Mapping[str, Any] | None = None, *, record: bool = False
) -> tuple[RunState, StepSignals]: ...
@overload
def advance(
    problem: Sequence[FleetProblem],
    state: BatchState,
    steps: int = 1,
    inputs: Mapping[str, Any] | None = None,
    *,
    record: bool = False,
) -> tuple[BatchState, StepSignals]: ...
def advance(
    problem: FleetProblem | Sequence[FleetProblem],
    state: RunState | BatchState,
    steps: int = 1,
    inputs: Mapping[str, Any] | None = None,
    *,
    record: bool = False,
) -> tuple[RunState | BatchState, StepSignals]:
    """Advance a run (or a batch) by ``steps`` steps: ``(state, outputs)``.

    Parameters
    ----------
    problem
        The problem the state was made from (a batch: the same sequence).
    state
        From :func:`init` or an earlier :func:`advance`; advanced *in place* and returned
        (its arrays are reused: :meth:`RunState.copy` first to keep the old one).
    steps
        Steps to take (fewer at the end of the run; none once it diverged).
    inputs
        Ports driven from outside for these steps, held constant over them:
        ``{"tau": array (N, DOF)}`` (a batch: (B, N, DOF) or one (N, DOF) for all) replaces
        the controllers' thrust command (the faults and actuator limits still act on it; the
        controllers' own states still evolve).  See :data:`INPUTS`.

    record
        One problem only: return the signals of every step taken in this call (a leading time
        axis: ``outputs.t`` (T,), ``outputs.eta`` (T, N, DOF), ...), not only the last step's.

    Returns
    -------
    state, outputs
        ``outputs``: the :class:`~shoal.sim.numpy_stepper.StepSignals` at the last step
        (time, pose, velocity, commanded and delivered thrust, desired trajectory, leader).
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise SimulationError(f"steps must be a whole number >= 0, got {steps!r}")
    if isinstance(problem, FleetProblem):
        if not isinstance(state, RunState):
            raise SimulationError("advance: one problem needs the RunState of init(problem), not a batch state")
        return state, _advance_one(problem, state, int(steps), inputs, record)
    if record:
        raise SimulationError("advance(record=True) records one problem's steps; for a batch, record each output in turn")
    probs = list(problem)
    if not isinstance(state, BatchState) or len(state) != len(probs):
        raise SimulationError(f"advance: {len(probs)} problems need the BatchState of init(problems) with as many states")
    tau, mode = _batch_command(probs, inputs, state)
    port = "tau" if mode == 1 else "tau_residual"
    for b, st in state.singles.items():
        _advance_one(probs[b], st, int(steps), None if tau is None else {port: tau[b]})
    for g in state.stacks:
        if g.k >= g.n_steps or not g.live.any() or steps == 0:
            continue
        window = _simd_window if isinstance(g, SimdRuns) else _stacked_window
        window(g, g.k, min(g.n_steps, g.k + int(steps)), None if tau is None else tau[g.members], mode)  # type: ignore[arg-type]
    state.outputs = _gather(state)
    return state, state.outputs


@dataclass(frozen=True)
class Received:
    """What every receiver of a run's network holds now, per link (the network's first channel).

    Attributes
    ----------
    sender, receiver
        The link's agents (0-based; the sender ``N`` is the leader), (E,).
    value
        The last message received on the link (E, DOF): the sender's channel value at its send
        time, quantized as the link quantizes it (not moved on by an extrapolating hold).
    sent_at
        When that message was sent (s), (E,): its age is ``state.t - sent_at``.
    has
        Whether anything has been received on the link (E,).
    """

    sender: NDArray[np.int64]
    receiver: NDArray[np.int64]
    value: FloatArray
    sent_at: FloatArray
    has: NDArray[np.bool_]


def received_each(state: BatchState) -> list[Received | None]:
    """:func:`received` of every member of the batch ``state``, in batch order (one pass over its runs: what
    a learning environment observes at every step)."""
    out: list[Received | None] = [None] * state.size
    for b, st in state.singles.items():
        out[b] = received(st)
    for g in state.stacks:
        for j, b in enumerate(g.members):
            out[b] = _lane_received(g, j)
    return out


def _lane_received(g: StackedRuns | SimdRuns, j: int) -> Received | None:
    """What the receivers of member ``j`` of the stack ``g`` hold: from its lane on the SIMD kernel; None
    without a network (the scalar stacks run none)."""
    if not isinstance(g, SimdRuns) or g.run.net is None:
        return None
    cc, _, lane = g.run.lay.where[j]
    return Received(*g.run.net.held(int(cc), int(lane)))


def _one_run(state: object, name: str) -> None:
    """Refuse anything but one run's :class:`RunState` (problems stepped together have no sensing to read:
    a batch's singles do)."""
    if not isinstance(state, RunState):
        raise SimulationError(
            f"{name}() reads one run's state (a RunState: batch.singles[b] of a batch); problems stepped together "
            f"(batch.stacks, on the SIMD or scalar kernel) have no sensing, got {type(state).__name__}"
        )


def received(state: RunState | BatchState, member: int | None = None) -> Received | None:
    """What the receivers of a run's network hold (:class:`Received`), on any engine; None without a network.

    ``state`` one run's :class:`RunState`, or a :class:`BatchState` and ``member`` the index of the
    problem in it (one run alone, or stepped with others on the SIMD lane kernel: its lanes hold the
    network).  The observation of a learning agent (``shoal.rl``'s ``neighbours``) and of a debugger:
    what each vehicle has *heard* from each neighbour, and how old it is.
    """
    if isinstance(state, BatchState):
        if member is None or not 0 <= member < state.size:
            raise SimulationError(f"received() of a batch needs member = the index of one of its {state.size} problems, "
                                  f"got {member!r}")  # fmt: skip
        if member in state.singles:
            return received(state.singles[member])
        for g in state.stacks:
            if member in g.members:
                return _lane_received(g, g.members.index(member))
        return None
    _one_run(state, "received")
    if state.engine == "numba":
        tables = getattr(state.run, "tables", None)
        if tables is None or tables.n_channels == 0:
            return None
        return Received(*scalar_network.held(tables, 0))
    channels = getattr(getattr(state.run, "network", None), "channels", None)
    if not channels:
        return None
    ch = next(iter(channels.values()))
    if ch.state is None:
        return None
    sender, receiver, value, sent_at, has = ch.network.held(ch.state)
    return Received(sender, receiver, value[:, : state.problem.plant.fleet.dof], sent_at, has)


def estimate(state: RunState) -> tuple[FloatArray, FloatArray] | None:
    """The navigation estimate the controllers of ``state`` compute from now: (eta_hat, nu_hat), each (N, DOF).

    Either engine; None where sensing is off (the controllers then read the true state).
    """
    _one_run(state, "estimate")
    if state.engine == "numba":
        prepared = getattr(state.run, "prepared", None)
        return scalar_onboard.held_estimate(getattr(prepared, "onb", None))
    onboard = getattr(state.run, "onboard", None)
    if onboard is None or getattr(onboard.params, "sensing", None) is None:
        return None
    return np.array(onboard.eta_hat, dtype=float), np.array(onboard.nu_hat, dtype=float)
