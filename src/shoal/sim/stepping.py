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
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from shoal.errors import SimulationError
from shoal.math.dataclass_tree import rewrite_leaves
from shoal.sim import numpy_stepper
from shoal.sim.engines import blocks, scalar
from shoal.sim.integrators import ExplicitRK, rk4
from shoal.sim.numpy_stepper import StepSignals
from shoal.sim.problem import FleetProblem, check_lock_onsets
from shoal.sim.result import divergence_message

FloatArray = NDArray[np.float64]

__all__ = ["INPUTS", "BatchState", "RunState", "StepSignals", "advance", "init"]

#: The ports :func:`advance` lets a caller drive from outside, with their shape per agent.
INPUTS = {"tau": "the thrust command of every agent (N, DOF), body frame, in place of the controllers'"}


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
class BatchState:
    """The states of a batch of problems, one :class:`RunState` each (same order)."""

    states: list[RunState]

    def __len__(self) -> int:
        return len(self.states)

    @property
    def done(self) -> bool:
        """True when every run of the batch is done."""
        return all(s.done for s in self.states)

    def copy(self) -> BatchState:
        """An independent copy."""
        return copy.deepcopy(self)


# ---------------------------------------------------------------------------------------------- init


def _reseeded(problem: FleetProblem, seed: int) -> FleetProblem:
    """``problem`` with every ``seed`` field of its network and on-board blocks drawn from ``seed``.

    The seeds are found by name at any depth of the problem's dataclass fields (no block
    class is named here), in field order, and drawn from ``SeedSequence([seed, 3])``.
    """
    count = 0

    def number(name: str, value: Any) -> Any:
        nonlocal count
        if name == "seed" and isinstance(value, int) and not isinstance(value, bool):
            count += 1
            return int(draws[count - 1])
        return None

    draws = np.random.SeedSequence([int(seed), 3]).generate_state(64, dtype=np.uint32)
    changes: dict[str, Any] = {}
    for f in fields(problem):
        if f.name in ("network", "onboard") and getattr(problem, f.name) is not None:
            changes[f.name] = rewrite_leaves(getattr(problem, f.name), number)
    return replace(problem, **changes) if changes else problem


def _engine_for(problem: FleetProblem, integ: ExplicitRK, engine: str) -> tuple[str, str]:
    """(engine, why) for a stepped run: the compiled scalar kernel where it runs the problem, else numpy."""
    if engine == "simd":
        raise SimulationError("engine='simd' has no step function (it runs whole runs only); use 'auto', 'numba' or 'numpy'")
    if engine == "numpy":
        return "numpy", "asked for"
    why = blocks.unsupported_reason(problem, integ)
    if why is None:
        return "numba", "asked for" if engine == "numba" else "the scalar kernel runs every block of the problem"
    if engine == "numba":
        raise SimulationError(f"engine='numba' cannot run this problem: {why}; use engine='auto' or 'numpy'")
    return "numpy", f"numba: {why}"


def _init_one(problem: FleetProblem, seed: int | None, engine: str | None) -> RunState:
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
        if crun is None:  # pragma: no cover - unsupported_reason said it runs
            name, why = "numpy", "numba: the scalar kernel cannot prepare the problem"
        else:
            st = RunState(name, why, integ, threshold, seed, problem, crun, crun.prepared.X0.copy())
            st.outputs = _kernel_window(st, -1, 0, None)  # the initial record, as simulate's first
            return st
    nrun = numpy_stepper.start(problem, integ)
    st = RunState(name, why, integ, threshold, seed, problem, nrun, nrun.X)
    st.outputs = numpy_stepper.signals(problem, nrun, numpy_stepper.controller_of(problem, nrun), 0)
    return st


@overload
def init(problem: FleetProblem, seed: int | None = None, *, engine: str | None = None) -> RunState: ...
@overload
def init(problem: Sequence[FleetProblem], seed: int | None = None, *, engine: str | None = None) -> BatchState: ...
def init(
    problem: FleetProblem | Sequence[FleetProblem], seed: int | None = None, *, engine: str | None = None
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

    Raises
    ------
    SimulationError
        An adaptive integrator, an engine that cannot run the problem (naming why).
    """
    if isinstance(problem, FleetProblem):
        return _init_one(problem, seed, engine)
    probs = list(problem)
    if not probs:
        raise SimulationError("init needs at least one problem, got an empty sequence")
    return BatchState([_init_one(p, None if seed is None else seed + b, engine) for b, p in enumerate(probs)])


# ---------------------------------------------------------------------------------------------- advance


def _command(problem: FleetProblem, inputs: Mapping[str, Any] | None) -> FloatArray | None:
    """The thrust command of ``inputs`` (validated), or None."""
    if not inputs:
        return None
    unknown = sorted(set(inputs) - set(INPUTS))
    if unknown:
        raise SimulationError(f"inputs: unknown port {unknown[0]!r}; the ports are {', '.join(sorted(INPUTS))}")
    n, dof = problem.plant.fleet.n_agents, problem.plant.fleet.dof
    try:
        cmd = np.ascontiguousarray(np.broadcast_to(np.asarray(inputs["tau"], dtype=np.float64), (n, dof)))
    except (TypeError, ValueError):
        raise SimulationError(f"inputs['tau'] must be numbers of shape ({n}, {dof}) (agents x dof)") from None
    if not np.all(np.isfinite(cmd)):
        agent = int(np.argwhere(~np.isfinite(cmd))[0][0]) + 1
        raise SimulationError(f"inputs['tau'] of agent {agent} is not a finite number")
    return cmd


def _advance_numpy(st: RunState, steps: int, cmd: FloatArray | None) -> StepSignals:
    run: numpy_stepper.NumpyRun = st.run
    numpy_stepper.steps(st.problem, st.integrator, run, steps, st.threshold, command=cmd)
    st.X, st.k = run.X, run.k
    st.status, st.t_diverged, st.message = run.status, run.t_diverged, run.message
    if st.status != "ok":
        return _raw_signals(st)
    return numpy_stepper.signals(st.problem, run, numpy_stepper.controller_of(st.problem, run), run.k, cmd)


def _kernel_window(st: RunState, k_first: int, k_last: int, cmd: FloatArray | None) -> StepSignals:
    """Run the compiled kernel over steps ``k_first .. k_last - 1`` (-1: the initial record) and return the last record."""
    crun: scalar.CompiledRun = st.run
    n = st.X.shape[0]
    base = crun.prepared.stepper
    stepper = base._replace(
        k_first=k_first,
        k_last=k_last,
        record_every=1,
        cmd=np.zeros((n, base.cmd.shape[1])) if cmd is None else cmd,
        has_cmd=0 if cmd is None else 1,
    )
    rec = scalar._records(max(1, k_last - k_first), 1, n)
    k_rec, k_div = blocks.run_kernel(st.problem, crun.arguments(st.X, stepper, rec))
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


def _raw_signals(st: RunState) -> StepSignals:
    """A diverged run's pose and velocity, the controllers' signals NaN (they mean nothing there)."""
    d = st.problem.plant.fleet.dof
    nan = np.full((st.X.shape[0], d), np.nan)
    return StepSignals(st.t, st.X[:, 0:d].copy(), st.X[:, d : 2 * d].copy(), nan, nan.copy(), nan.copy(), nan.copy(),
                       nan.copy(), np.full(d, np.nan))  # fmt: skip


def _advance_one(problem: FleetProblem, st: RunState, steps: int, inputs: Mapping[str, Any] | None) -> StepSignals:
    """Advance one run; the state's own problem is stepped (``init`` may have re-seeded it), the caller's is checked."""
    if not isinstance(st, RunState):
        raise SimulationError(f"advance needs the RunState that init returned, got {type(st).__name__}")
    if problem.plant.fleet.n_agents != st.X.shape[0] or problem.t_final != st.problem.t_final:
        raise SimulationError("advance: this state was made from another problem; pass the problem given to init")
    cmd = _command(problem, inputs)
    if st.done or steps == 0:
        assert st.outputs is not None
        return st.outputs
    k1 = min(st.n_steps, st.k + steps)
    st.outputs = _advance_numpy(st, steps, cmd) if st.engine == "numpy" else _kernel_window(st, st.k, k1, cmd)
    return st.outputs


def _stack(outs: list[StepSignals]) -> StepSignals:
    """The signals of a batch, stacked along a leading axis (``t``: an array of the problems' times)."""
    cols = {f.name: np.stack([np.asarray(getattr(o, f.name)) for o in outs]) for f in fields(StepSignals)}
    return StepSignals(**cols)


@overload
def advance(
    problem: FleetProblem, state: RunState, steps: int = 1, inputs: Mapping[str, Any] | None = None
) -> tuple[RunState, StepSignals]: ...
@overload
def advance(
    problem: Sequence[FleetProblem], state: BatchState, steps: int = 1, inputs: Mapping[str, Any] | None = None
) -> tuple[BatchState, StepSignals]: ...
def advance(
    problem: FleetProblem | Sequence[FleetProblem],
    state: RunState | BatchState,
    steps: int = 1,
    inputs: Mapping[str, Any] | None = None,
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
        return state, _advance_one(problem, state, int(steps), inputs)
    probs = list(problem)
    if not isinstance(state, BatchState) or len(state) != len(probs):
        raise SimulationError(f"advance: {len(probs)} problems need the BatchState of init(problems) with as many states")
    per: list[Mapping[str, Any] | None] = [inputs] * len(probs)
    if inputs and "tau" in inputs and np.ndim(inputs["tau"]) == 3:
        tau = np.asarray(inputs["tau"], dtype=float)
        if tau.shape[0] != len(probs):
            raise SimulationError(f"inputs['tau'] of a batch must have shape (B={len(probs)}, N, DOF), got {tau.shape}")
        per = [{**inputs, "tau": tau[b]} for b in range(len(probs))]
    outs = [_advance_one(p, s, int(steps), i) for p, s, i in zip(probs, state.states, per, strict=True)]
    return state, _stack(outs)
