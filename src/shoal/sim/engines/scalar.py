"""Compiled (numba) fast path of the fixed-step simulation.

:func:`simulate_fast` runs exactly the closed loop of
:func:`shoal.sim.simulate._simulate_fixed` -- same Butcher-tableau stages,
same controller and plant arithmetic up to the order of a few floating-point
operations -- but with the whole time loop inside one ``numba.njit`` kernel
written with scalar loops, so the per-step numpy overhead on (N, 3) arrays
disappears.

The controller dataclass is translated once into plain arrays and scalars
(gains, adjacency/Laplacian, pinning, offsets, mass matrices, damping,
quadratic coefficients) plus integer mode flags; the kernel is one generic
function switching on those flags.  The reference trajectory is sampled
beforehand, vectorised, exactly as the numpy path does.

numba is optional: without it :func:`supports` is ``False`` and
:func:`simulate_fast` returns ``None``, and the caller uses the numpy path.

This module is the engine's face: :func:`simulate_fast` and the names the rest of the
package reaches through it.  The work is done, by role, in
:mod:`~shoal.sim.engines.scalar_translate` (what is supported; the problem's controller,
faults and uncertainty as the kernel's tables), :mod:`~shoal.sim.engines.scalar_prepare`
(step grid, tableau, leader samples, events, initial state, records, network and on-board
tables; the Result), :mod:`~shoal.sim.engines.scalar_records` (the kernel's arguments) and
:mod:`~shoal.sim.engines.scalar_kernel` (the compiled time loop and its build).

Supported, by the feature each block declares (its ``kernel_record()``, a
:class:`~shoal.blocks.contract.KernelRecord`; the engine never looks at a block's class):
the laws ``"law.decentralized_dsc"``, ``"law.consensus_dsc"`` (every
``second_derivative``, ``norm``, ``initial`` and scheme name), ``"law.state_consensus_dsc"``
and ``"law.model_dependent"`` (both ``damping_compensation`` values, every
``initial_estimate``); ``"uncertainty.none"`` and ``"uncertainty.thesis"`` (either frame) as
the plant uncertainty and as the controller's bound; ``"vehicle.fossen3"`` vehicle models
(linear and quadratic damping); any explicit Runge-Kutta tableau.

Faults: ``"ftc.dsc"`` (:class:`~shoal.control.fault_tolerant.FaultTolerantDSC`) wrapping
any of the DSC laws above (per-agent and stacked compensation; its ``"fdi.reports"``
become per-agent arrays of detection time and varsigma), and ``"actuators.faulty"``
(:class:`~shoal.faults.actuator.FaultyActuators`) as the actuator stage (any controller)
with ``"fault.loe"`` (constant severity), ``"fault.float"``, ``"fault.lock"`` and
``"fault.hard_over"`` faults, actuator limits, body or earth frame.
Switching events are handled exactly as in ``_simulate_fixed``: on the step
grid (``events_snapped`` in the metadata when moved), lock-in-place values
captured at the start of the event step, switching signals evaluated at the
stage times ``t_k + c_i h (1 - 1e-9)``.

Communication network: with a non-ideal ``problem.network`` the controllers' disagreements
come through :mod:`shoal.sim.engines.scalar_network` (every key of ``[network]``; the numpy engine's
run to round-off, the same counter-based draws); without one the kernel is compiled
without any network code (its arguments are ``None``).

Not supported (``None``, with the reason naming the block and its feature): LOE faults
with a time-varying ``effectiveness`` expression (``"fault.loe_effectiveness"``), a
fault-tolerant wrapper around the model-dependent law, any block that declares another
feature or none (:class:`~shoal.vehicles.uncertainty.ExpressionUncertainty`, other
actuator stages and controllers, and subclasses of the built-in blocks that do not declare
their own record: :func:`~shoal.blocks.contract.kernel_record_of`), adaptive integrators.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from shoal.sim.engines import scalar_kernel

# The names the other modules and the tests reach through this module: importable from here as before the
# split (the kernel functions ``_k_*`` through ``__getattr__`` below, which sees their compiled versions).
from shoal.sim.engines.kernel_tables import (  # noqa: F401
    _F_UNC_SCALE,
    _FF_ONSET,
    _FI_AGENT,
    _I_ACT,
    _I_FRAME,
    _I_UNC,
    _N_FFL,
    _N_FINT,
    _N_GRAPH_SLOTS,
    ACT_NONE,
)
from shoal.sim.engines.layout import DOF  # noqa: F401
from shoal.sim.engines.scalar_kernel import _build_batch_kernel, _build_kernel, time_loop_source  # noqa: F401
from shoal.sim.engines.scalar_prepare import (  # noqa: F401
    CompiledRun,
    PreparedRun,
    Storage,
    _actuators,
    _add_metadata,
    _events,
    _finish_run,
    _graph_arrays,
    _initial_state,
    _laws,
    _make_result,
    _n_records,
    _network,
    _network_graphs,
    _onboard,
    _per_distinct_reference,
    _prepare_run,
    _records,
    _reference_nodes,
    _reference_samples,
    _reports,
    _steps,
    _tableau,
    prepare_fast,
)
from shoal.sim.engines.scalar_records import (  # noqa: F401
    Actuators,
    FloatArray,
    Graphs,
    IntArray,
    Laws,
    LeaderSamples,
    Model,
    Outputs,
    Records,
    Reports,
    Scratch,
    Stepper,
    Window,
)
from shoal.sim.engines.scalar_translate import (  # noqa: F401
    _fault_reason,
    _fleet_arrays,
    _graph_ok,
    _integrator_ok,
    _Params,
    _per_agent,
    _static_reason,
    _translate,
    _translate_faults,
    _uncertainty_code,
    feature_reason,
    law_records,
    numba_available,
    supports,
    unsupported_reason,
)
from shoal.sim.integrators import ExplicitRK
from shoal.sim.problem import FleetProblem
from shoal.sim.result import Result

__all__ = ["numba_available", "simulate_fast", "supports", "unsupported_reason"]


def simulate_fast(
    problem: FleetProblem,
    integrator: ExplicitRK,
    record_every: int,
    divergence_threshold: float,
    *,
    storage: Storage = "auto",
) -> Result | None:
    """Run ``problem`` with the compiled kernel; ``None`` if it is not supported.

    The result equals that of the numpy fixed-step path to
    round-off: same recorded samples, status, ``t_diverged``, message and
    metadata.  The first call in a fresh environment compiles the kernel
    (seconds); later calls load it from numba's on-disk cache.
    ``storage`` picks the graph storage of the kernel (``"auto"``: CSR when
    the graphs are sparse, see :func:`~shoal.sim.engines.scalar_prepare._graph_arrays`); results agree either way.
    """
    if unsupported_reason(problem, integrator) is not None:
        return None
    try:
        kernel = _build_kernel()
    except ImportError:  # numba present but not importable (e.g. too new a numpy for it)
        return None
    run = prepare_fast(problem, integrator, record_every, divergence_threshold, storage=storage)
    if run is None:
        return None
    # the kernel advances the state it is given in place: a copy (the on-board tables hold views of X0)
    k_rec, k_div = kernel(*run.arguments(run.prepared.X0.copy(), run.prepared.stepper, run.prepared.rec))
    return _finish_run(problem, integrator, run.prepared, int(k_rec), int(k_div), run.tables)


if not TYPE_CHECKING:  # hidden from mypy, which would accept any attribute of this module otherwise

    def __getattr__(name: str) -> Any:
        """``scalar._k_run`` and the other kernel functions: :mod:`~shoal.sim.engines.scalar_kernel`'s
        (its compiled dispatchers once :func:`_build_kernel` has run, the plain functions before)."""
        if name in scalar_kernel._JITTED or name == "_k_batch":
            return getattr(scalar_kernel, name)
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
