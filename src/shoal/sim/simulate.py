"""The single simulation entry point :func:`simulate` and the numpy reference engine.

Modules of :mod:`shoal.sim` (no import circle; numba is imported only when a kernel is built):
:mod:`~shoal.sim.problem` (FleetProblem, Actuator) <- :mod:`~shoal.sim.engines.scalar` (scalar kernel and
its preparation) <- :mod:`~shoal.sim.engines.simd_driver` (SIMD driver; kernel in
:mod:`~shoal.sim.engines.simd`) <- this module (entry point, numpy engine) <- :mod:`~shoal.sim.batch`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import replace
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.ports import Signals
from shoal.errors import SimulationError
from shoal.sim import cold_start, numpy_stepper
from shoal.sim.engine_choice import KernelCache, describe_choice
from shoal.sim.engines import blocks, simd_driver
from shoal.sim.integrators import Adaptive, ExplicitRK, Integrator, rk4
from shoal.sim.onboard import navigation_rows
from shoal.sim.problem import Actuator, FleetProblem, check_lock_onsets
from shoal.sim.result import DOF_BODY, DOF_EARTH, DOF_FORCE, Result

__all__ = ["Actuator", "Engine", "FleetProblem", "simulate"]

FloatArray = NDArray[np.float64]


class _Divergence(Exception):
    pass


Engine = Literal["auto", "numpy", "numba", "simd"]


def simulate(
    problem: FleetProblem,
    *,
    integrator: Integrator | None = None,
    record_every: int = 1,
    divergence_threshold: float | None = None,
    progress: Callable[[float], None] | None = None,
    engine: Engine | None = None,
    start_up_shared_by: int = 1,
    kernel_cache: KernelCache | None = None,
) -> Result:
    """Simulate the closed loop and return a :class:`Result`.

    Parameters
    ----------
    problem
        The validated run definition.
    integrator
        ``rk4(dt)``, ``heun``, ``euler`` or :class:`Adaptive`; default: the problem's own
        (``problem.integrator``, else ``rk4(0.01)``).
    record_every
        Keep one sample every ``record_every`` steps (memory stays bounded on long runs).
    divergence_threshold
        A run whose state leaves ``|x| < divergence_threshold`` or becomes
        non-finite stops with ``status="diverged"`` and the time it happened
        (default: ``problem.divergence_threshold``).
    progress
        Called with the fraction done from time to time.
    engine
        ``"simd"``: the vectorised kernel (:mod:`shoal.sim.engines.simd_driver`: healthy
        DSC schemes, rk4; agents in SIMD lanes; agrees with numpy to ~1e-12);
        ``"numba"``: the compiled scalar kernel (:mod:`shoal.sim.engines.scalar`: every
        scheme, faults, FDI and FTC, and any controller implementing
        :class:`~shoal.control.base.CompiledBlock` through a generated kernel,
        :mod:`shoal.sim.engines.blocks`; currents, sensors and the computed FDI,
        :mod:`shoal.sim.engines.scalar_onboard`;
        the numpy result to the bit); ``"numpy"``:
        the reference path.  ``"simd"``/``"numba"`` raise an error naming the
        reason if they cannot run the problem.  ``"auto"``: of simd, numba and numpy,
        those that support the problem, the one of least estimated time
        (:mod:`shoal.sim.engine_choice`: a compiled kernel's start-up, whether it is
        loaded in this process, in numba's disk cache or to be compiled, plus the run's
        agent-steps at the engine's rate).  All agree to 1e-9
        (tested on every bundled scenario).  Default: the problem's own (``problem.engine``).
        The engine that ran and why (for ``"auto"``, its estimates) are in
        ``Result.metadata["engine"]`` and ``["engine_reason"]``.
    start_up_shared_by
        For ``"auto"``: how many runs share a compiled kernel's start-up (a command that
        runs ``n`` problems in a row passes ``n``; each run bears ``1/n`` of it).
    kernel_cache
        For ``"auto"``: where the kernels' states are read (default
        :class:`shoal.sim.cold_start.DiskCache`: this process and numba's disk cache).
    """
    integ = integrator if integrator is not None else (problem.integrator or rk4(0.01))
    threshold = problem.divergence_threshold if divergence_threshold is None else divergence_threshold
    chosen: Engine = problem.engine if engine is None else engine  # type: ignore[assignment]
    if start_up_shared_by < 1:
        raise SimulationError(f"start_up_shared_by must be >= 1, got {start_up_shared_by}")
    auto = _Auto(start_up_shared_by, kernel_cache)
    res, ran, why = _dispatch(problem, integ, record_every, threshold, progress, chosen, auto)
    res.metadata["engine"] = ran
    res.metadata["engine_reason"] = "asked for" if chosen == ran else why
    signals = Signals.from_model(problem.plant.fleet)
    if (signals.pose_names, signals.velocity_names, signals.force_names) != (DOF_EARTH, DOF_BODY, DOF_FORCE):
        res = replace(res, signals=signals)  # another model than the thesis' 3-DOF one: its own labels
    return res


class _Auto(NamedTuple):
    """What ``auto`` weighs besides the problem: the runs sharing a start-up, the kernels' states."""

    shared_by: int = 1
    cache: KernelCache | None = None


def _dispatch(
    problem: FleetProblem,
    integ: Integrator,
    record_every: int,
    threshold: float,
    progress: Callable[[float], None] | None,
    engine: Engine,
    auto: _Auto = _Auto(),
) -> tuple[Result, str, str]:
    """Run ``problem`` on the engine of ``engine``'s choice: (result, engine that ran, why that one)."""
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if engine not in ("auto", "numpy", "numba", "simd"):
        raise SimulationError(f"engine must be 'auto', 'simd', 'numba' or 'numpy', got {engine!r}")
    if isinstance(integ, ExplicitRK) and integ.dt > 0:
        check_lock_onsets(problem, integ.dt)
    if problem.has_onboard:
        if isinstance(integ, Adaptive):
            raise SimulationError(
                "currents, sensors and the computed FDI need a fixed-step integrator (they live on the step grid); "
                "use simulation.integrator = 'rk4'"
            )
    passed: list[str] = []  # why each compiled engine passed on the problem
    simd_why = numba_why = None
    if engine in ("auto", "simd"):
        simd_why = simd_driver.unsupported_reason_many([problem], integ)
        if simd_why is not None:
            simd_why = simd_why.removeprefix("problem 0: ")
            if engine == "simd":
                raise SimulationError(f"engine='simd' cannot run this problem: {simd_why}; use engine='auto', 'numba' or 'numpy'")
            passed.append(f"simd: {simd_why}")
    if engine in ("auto", "numba"):
        numba_why = blocks.unsupported_reason(problem, integ)  # a block: its generated kernel
        if numba_why is not None:
            if engine == "numba":
                raise SimulationError(f"engine='numba' cannot run this problem: {numba_why}; use engine='auto' or 'numpy'")
            passed.append(f"numba: {numba_why}")
    order: list[str] = [e for e, why in (("simd", simd_why), ("numba", numba_why)) if why is None]
    if engine == "numpy":
        order = []
    elif engine in ("simd", "numba"):
        order = [engine]
    chosen = "; ".join(passed)
    if engine == "auto" and isinstance(integ, ExplicitRK) and order:
        best, ranked = cold_start.auto_estimates(problem, integ, order, cache=auto.cache, shared_by=auto.shared_by)  # type: ignore[arg-type]
        chosen = "; ".join([describe_choice(ranked, auto.shared_by), *passed])
        order = [best.engine] if best.engine != "numpy" else []
    for name in order:
        res = _run_compiled(name, problem, integ, record_every, threshold)
        if res is not None:
            if progress is not None:
                progress(1.0)
            return res, name, chosen or f"the {'SIMD' if name == 'simd' else 'scalar'} kernel runs every block of the problem"
        if engine != "auto":
            raise SimulationError(f"engine={engine!r} cannot run this problem: numba could not be imported; use engine='numpy'")
        chosen = "; ".join([chosen, f"{name}: numba could not be imported"]).strip("; ")
    if isinstance(integ, Adaptive):
        if problem.has_network:
            raise SimulationError(
                "a communication network needs a fixed-step integrator (its packets and delays live on the step grid); "
                "use simulation.integrator = 'rk4'"
            )
        return _simulate_adaptive(problem, integ, record_every, threshold), "numpy", chosen
    return _simulate_fixed(problem, integ, record_every, threshold, progress), "numpy", chosen


def _run_compiled(name: str, problem: FleetProblem, integ: Integrator, record_every: int, threshold: float) -> Result | None:
    """``problem`` on the SIMD (``"simd"``) or the scalar (``"numba"``) kernel; None where numba cannot be imported."""
    if name == "simd":
        many = simd_driver.simulate_many([problem], integ, record_every, threshold, check=False)
        return None if many is None else many[0]
    return blocks.simulate_compiled(problem, integ, record_every, threshold)  # type: ignore[arg-type]


def _simulate_fixed(
    problem: FleetProblem,
    integ: ExplicitRK,
    record_every: int,
    threshold: float,
    progress: Callable[[float], None] | None,
) -> Result:
    """The numpy engine's fixed-step run: :func:`numpy_stepper.start` and one :func:`numpy_stepper.steps` over it."""
    run = numpy_stepper.start(problem, integ)
    rec = numpy_stepper.Recorder(problem, run.n_steps // record_every + 2, record_every)
    ctrl = numpy_stepper.controller_of(problem, run)
    rec.keep(numpy_stepper.signals(problem, run, ctrl, 0))
    numpy_stepper.steps(problem, integ, run, run.n_steps, threshold, recorder=rec, progress=progress, ctrl=ctrl)
    meta = numpy_stepper.metadata(run, integ)
    meta["record_every"] = record_every
    res = rec.result(run.status, run.t_diverged, run.message, meta)
    if run.onboard is not None and run.onboard.nav_record is not None:
        res = replace(res, navigation=navigation_rows(run.onboard.nav_record, res.t, float(problem.t0), integ.dt))
    return res


def _simulate_adaptive(
    problem: FleetProblem,
    integ: Adaptive,
    record_every: int,
    threshold: float,
) -> Result:
    """Adaptive stepping with :func:`scipy.integrate.solve_ivp`, restarted at every event."""
    from scipy.integrate import solve_ivp

    deriv = numpy_stepper.closed_loop(problem, problem.controller, None)
    X0 = numpy_stepper.initial_state(problem)
    shape = X0.shape
    ref = problem.reference
    dt_rec = integ.dt * record_every
    n_rec = round((problem.t_final - problem.t0) / dt_rec) + 1
    t_eval_all: FloatArray = np.asarray(problem.t0 + dt_rec * np.arange(n_rec), dtype=float)
    t_eval_all = t_eval_all[t_eval_all <= problem.t_final + 1e-12]
    bounds = [problem.t0, *problem.event_times(), float(t_eval_all[-1])]
    act = problem.actuator
    status, t_div, message = "ok", None, ""
    ts_parts: list[FloatArray] = []
    ys_parts: list[FloatArray] = []
    acts: list[Actuator | None] = []
    x_start = X0.ravel()
    for seg, (ta, tb) in enumerate(itertools.pairwise(bounds)):
        if act is not None and seg > 0:
            s0 = ref.sample([ta])
            Xa = x_start.reshape(shape)
            d = problem.plant.fleet.dof
            cmd = problem.controller.control(Xa[:, 0:d], Xa[:, d : 2 * d], Xa[:, 2 * d :], s0.p[0], s0.v[0], s0.a[0], t=ta).tau
            act = act.at_event(ta, cmd)
        seg_act = act
        t_left = tb - 1e-9 * (tb - ta)  # switching signals seen from the left at the segment end

        def f(t: float, y: FloatArray, seg_act: Actuator | None = seg_act, t_left: float = t_left) -> FloatArray:
            X = y.reshape(shape)
            if not np.all(np.abs(X) < threshold):
                raise _Divergence(t)
            smp = ref.sample([t])
            return deriv(min(t, t_left), X, smp.p[0], smp.v[0], smp.a[0], seg_act).ravel()

        last = seg == len(bounds) - 2
        mask = (t_eval_all >= ta) & ((t_eval_all <= tb) if last else (t_eval_all < tb))
        te = t_eval_all[mask]
        try:
            sol = solve_ivp(
                f,
                (ta, tb),
                x_start,
                method=integ.method,
                t_eval=te if te.size else None,
                rtol=integ.rtol,
                atol=integ.atol,
                max_step=integ.max_step,
                dense_output=True,
            )
        except _Divergence as exc:
            t_div = float(exc.args[0])
            status = "diverged"
            message = f"state left |x| < {threshold:g} (or became NaN) near t = {t_div:.3f} s"
            keep = te[te < t_div]
            if keep.size:  # keep the samples before the divergence, as the fixed-step path does

                def g(t: float, y: FloatArray, seg_act: Actuator | None = seg_act, t_left: float = t_left) -> FloatArray:
                    smp = ref.sample([t])
                    return deriv(min(t, t_left), y.reshape(shape), smp.p[0], smp.v[0], smp.a[0], seg_act).ravel()

                part = solve_ivp(
                    g,
                    (ta, float(keep[-1])),
                    x_start,
                    method=integ.method,
                    t_eval=keep,
                    rtol=integ.rtol,
                    atol=integ.atol,
                    max_step=integ.max_step,
                )
                ts_parts.append(part.t)
                ys_parts.append(part.y.T)
                acts.extend([seg_act] * part.t.size)
            break
        if not sol.success:
            status, message = "failed", f"adaptive solver failed: {sol.message}"
            break
        if te.size:
            ts_parts.append(sol.t)
            ys_parts.append(sol.y.T)
            acts.extend([seg_act] * sol.t.size)
        x_start = sol.sol(tb)
    ts = np.concatenate(ts_parts) if ts_parts else np.zeros(0)
    ys = np.concatenate(ys_parts) if ys_parts else np.zeros((0, X0.size))
    rec = numpy_stepper.Recorder(problem, max(len(ts), 1))
    if len(ts):
        S = ref.sample(ts)
        for k in range(len(ts)):
            rec.keep(_adaptive_signals(problem, float(ts[k]), ys[k].reshape(shape), S.p[k], S.v[k], S.a[k], acts[k]))
    meta: dict[str, object] = {"integrator": f"adaptive-{integ.method}", "rtol": integ.rtol, "atol": integ.atol}
    return rec.result(status, t_div, message, meta)


def _adaptive_signals(
    problem: FleetProblem, t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray, act: Actuator | None
) -> numpy_stepper.StepSignals:
    """The signals of the adaptive path's sample at ``t`` (no network, no on-board blocks there)."""
    d = problem.plant.fleet.dof
    eta, nu, xc = X[:, 0:d], X[:, d : 2 * d], X[:, 2 * d :]
    out = problem.controller.control(eta, nu, xc, lp, lv, la, t=t)
    applied = out.tau if act is None else act(t, out.tau, eta)
    return numpy_stepper.StepSignals(t, eta, nu, out.tau, applied, out.z1d, out.z1d_dot, out.u, lp)
