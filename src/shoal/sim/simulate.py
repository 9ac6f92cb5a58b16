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
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shoal.errors import SimulationError
from shoal.models.fossen3 import DOF
from shoal.network.exchange import NetworkContext, through_network
from shoal.sim.engines import blocks, simd_driver
from shoal.sim.integrators import Adaptive, ExplicitRK, Integrator, rk4
from shoal.sim.onboard import ONBOARD_SCALAR_ONLY, OnboardRun, with_knowledge
from shoal.sim.problem import Actuator, FleetProblem, check_lock_onsets
from shoal.sim.result import Result, divergence_message

__all__ = ["Actuator", "Engine", "FleetProblem", "simulate"]

FloatArray = NDArray[np.float64]


class _Divergence(Exception):
    pass


def _assemble(X: FloatArray, d: int, eta_dot: FloatArray, nu_dot: FloatArray, xc_dot: FloatArray) -> FloatArray:
    """The closed-loop state derivative [eta_dot | nu_dot | xc_dot], laid out as the state ``X``."""
    Xd = np.empty_like(X)
    Xd[:, 0:d] = eta_dot
    Xd[:, d : 2 * d] = nu_dot
    Xd[:, 2 * d :] = xc_dot
    return Xd


def _closed_loop(problem: FleetProblem, ctrl: Any | None = None, onboard: OnboardRun | None = None) -> Callable[..., FloatArray]:
    """The closed-loop right-hand side; the actuator stage in effect is passed per call (it changes at events).

    ``ctrl`` replaces the problem's controller (the same controller seen through the network).
    ``onboard``: the run's current, sensors and computed FDI (:mod:`shoal.sim.onboard`).
    """
    plant = problem.plant
    ctrl = problem.controller if ctrl is None else ctrl
    d = plant.fleet.dof
    if onboard is not None:
        return _closed_loop_onboard(plant, ctrl, onboard)

    def deriv(t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray, act: Actuator | None) -> FloatArray:
        eta, nu, xc = X[:, 0:d], X[:, d : 2 * d], X[:, 2 * d :]
        out = ctrl.control(eta, nu, xc, lp, lv, la, t=t)
        tau = out.tau if act is None else act(t, out.tau, eta)
        eta_dot, nu_dot = plant.derivatives(eta, nu, tau)
        return _assemble(X, d, eta_dot, nu_dot, out.xc_dot)

    return deriv


def _closed_loop_onboard(plant: Any, ctrl: Any, onboard: OnboardRun) -> Callable[..., FloatArray]:
    """:func:`_closed_loop` with a current in the plant and the controller reading what ``onboard`` shows it."""
    d = plant.fleet.dof

    def deriv(t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray, act: Actuator | None) -> FloatArray:
        eta, nu, xc = X[:, 0:d], X[:, d : 2 * d], X[:, 2 * d :]
        eta_c, nu_c = onboard.view(eta, nu)
        out = ctrl.control(eta_c, nu_c, xc, lp, lv, la, t=t)
        cmd = onboard.command(t, eta_c, nu_c, out.tau)
        onboard.stage_command(cmd)
        tau = cmd if act is None else act(t, cmd, eta)
        if onboard.has_current:
            eta_dot, nu_dot = plant.derivatives_in_current(eta, nu, tau, onboard.current(t, eta))
        else:
            eta_dot, nu_dot = plant.derivatives(eta, nu, tau)
        return _assemble(X, d, eta_dot, nu_dot, out.xc_dot)

    return deriv


Engine = Literal["auto", "numpy", "numba", "simd"]

#: Below this many agent-steps ``engine="auto"`` keeps the numpy path: loading the
#: compiled kernel costs ~0.5-0.9 s per process, more than numpy needs for short runs.
AUTO_FAST_MIN_AGENT_STEPS = 20_000


def simulate(
    problem: FleetProblem,
    *,
    integrator: Integrator | None = None,
    record_every: int = 1,
    divergence_threshold: float = 1e6,
    progress: Callable[[float], None] | None = None,
    engine: Engine = "auto",
) -> Result:
    """Simulate the closed loop and return a :class:`Result`.

    Parameters
    ----------
    problem
        The validated run definition.
    integrator
        ``rk4(dt)`` (default ``rk4(0.01)``), ``heun``, ``euler`` or :class:`Adaptive`.
    record_every
        Keep one sample every ``record_every`` steps (memory stays bounded on long runs).
    divergence_threshold
        A run whose state leaves ``|x| < divergence_threshold`` or becomes
        non-finite stops with ``status="diverged"`` and the time it happened.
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
        reason if they cannot run the problem.  ``"auto"`` (default): the first
        of simd, numba, numpy that supports the problem, the compiled ones only
        for runs long enough to pay for loading a kernel.  All agree to 1e-9
        (tested on every bundled scenario).
    """
    integ = integrator if integrator is not None else rk4(0.01)
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if engine not in ("auto", "numpy", "numba", "simd"):
        raise SimulationError(f"engine must be 'auto', 'simd', 'numba' or 'numpy', got {engine!r}")
    if isinstance(integ, ExplicitRK) and integ.dt > 0:
        check_lock_onsets(problem, integ.dt)
    if problem.has_onboard:
        if engine == "simd":
            raise SimulationError(
                f"engine='simd' cannot run this problem: {ONBOARD_SCALAR_ONLY}; use engine='auto', 'numba' or 'numpy'"
            )
        if isinstance(integ, Adaptive):
            raise SimulationError(
                "currents, sensors and the computed FDI need a fixed-step integrator (they live on the step grid); "
                "use simulation.integrator = 'rk4'"
            )
    short = (
        engine == "auto"
        and isinstance(integ, ExplicitRK)
        and (problem.t_final - problem.t0) / integ.dt * problem.plant.fleet.n_agents < AUTO_FAST_MIN_AGENT_STEPS
    )
    if engine in ("auto", "simd") and not short:
        why = simd_driver.unsupported_reason_many([problem], integ)
        if why is None:
            many = simd_driver.simulate_many([problem], integ, record_every, divergence_threshold, check=False)
            if many is not None:
                if progress is not None:
                    progress(1.0)
                return many[0]
            why = "numba could not be imported"
        if engine == "simd":
            raise SimulationError(f"engine='simd' cannot run this problem: {why.removeprefix('problem 0: ')}; "
                                  "use engine='auto', 'numba' or 'numpy'")  # fmt: skip
    if engine in ("auto", "numba"):
        reason = blocks.unsupported_reason(problem, integ)  # a block: its generated kernel
        if reason is None and short:
            reason = "short run"
        if reason is None:
            res = blocks.simulate_compiled(problem, integ, record_every, divergence_threshold)  # type: ignore[arg-type]
            if res is not None:
                if progress is not None:
                    progress(1.0)
                return res
            reason = "numba could not be imported"
        if engine == "numba":
            raise SimulationError(f"engine='numba' cannot run this problem: {reason}; use engine='auto' or 'numpy'")
    if isinstance(integ, Adaptive):
        if problem.has_network:
            raise SimulationError(
                "a communication network needs a fixed-step integrator (its packets and delays live on the step grid); "
                "use simulation.integrator = 'rk4'"
            )
        return _simulate_adaptive(problem, integ, record_every, divergence_threshold)
    return _simulate_fixed(problem, integ, record_every, divergence_threshold, progress)


def _initial(problem: FleetProblem) -> FloatArray:
    s0 = problem.reference.sample([problem.t0])
    xc0 = problem.controller.initial_state(problem.eta0, problem.nu0, s0.p[0], s0.v[0])
    return np.concatenate([problem.eta0, problem.nu0, xc0], axis=1)


class _Recorder:
    def __init__(self, problem: FleetProblem, n_rec: int, ctrl: Any | None = None, ctx: Any | None = None) -> None:
        n, self.dof = problem.plant.fleet.n_agents, problem.plant.fleet.dof
        self.problem = problem
        self.ctrl = problem.controller if ctrl is None else ctrl
        self.ctx = ctx
        self.onboard: OnboardRun | None = None
        self.t = np.empty(n_rec)
        shape = (n_rec, n, self.dof)
        self.eta = np.empty(shape)
        self.nu = np.empty(shape)
        self.tau = np.empty(shape)
        self.tau_applied = np.empty(shape)
        self.z1d = np.empty(shape)
        self.z1d_dot = np.empty(shape)
        self.u = np.empty(shape)
        self.leader = np.empty((n_rec, DOF))
        self.k = 0

    def record(
        self, t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray, act: Actuator | None, t_sw: float
    ) -> None:
        k, d = self.k, self.dof
        eta, nu, xc = X[:, 0:d], X[:, d : 2 * d], X[:, 2 * d :]
        if self.ctx is not None:  # a step time: the network commits here if no stage has yet
            self.ctx.update(t, eta, lp, at_step=True)
        if self.onboard is None:
            out = self.ctrl.control(eta, nu, xc, lp, lv, la, t=t_sw)
        else:
            eta_c, nu_c = self.onboard.view(eta, nu)
            out = self.ctrl.control(eta_c, nu_c, xc, lp, lv, la, t=t_sw)
            out = replace(out, tau=self.onboard.command(t_sw, eta_c, nu_c, out.tau))
        self.t[k] = t
        self.eta[k] = eta
        self.nu[k] = nu
        self.tau[k] = out.tau
        self.tau_applied[k] = out.tau if act is None else act(t_sw, out.tau, eta)
        self.z1d[k] = out.z1d
        self.z1d_dot[k] = out.z1d_dot
        self.u[k] = out.u
        self.leader[k] = lp
        self.k += 1

    def result(self, status: str, t_div: float | None, message: str, meta: dict[str, object]) -> Result:
        k = self.k
        return Result(
            scheme=str(self.problem.controller.scheme),
            t=self.t[:k].copy(),
            eta=self.eta[:k].copy(),
            nu=self.nu[:k].copy(),
            tau=self.tau[:k].copy(),
            tau_applied=self.tau_applied[:k].copy(),
            z1d=self.z1d[:k].copy(),
            z1d_dot=self.z1d_dot[:k].copy(),
            u=self.u[:k].copy(),
            leader=self.leader[:k].copy(),
            sigma=np.asarray(self.problem.sigma, dtype=float),
            status=status,  # type: ignore[arg-type]
            t_diverged=t_div,
            message=message,
            metadata={**self.problem.metadata, **meta},
        )


def _simulate_fixed(
    problem: FleetProblem,
    integ: ExplicitRK,
    record_every: int,
    threshold: float,
    progress: Callable[[float], None] | None,
) -> Result:
    """Fixed-step explicit RK with switching events on the step grid.

    Switching signals (fault onsets, FDI reports) are evaluated from the left
    at the end of a step (stage time ``t_k + c h`` minus a tiny fraction of
    h), so an event at a grid time takes effect exactly in the step that
    starts there; events off the grid are moved to the nearest step and the
    move is recorded in ``Result.metadata["events_snapped"]``.
    """
    h = integ.dt
    if not (h > 0 and np.isfinite(h)):
        raise SimulationError(f"integration step dt must be positive, got {h}")
    n_steps = round((problem.t_final - problem.t0) / h)
    if n_steps < 1:
        raise SimulationError(f"t_final - t0 = {problem.t_final - problem.t0} s is shorter than one step dt={h}")
    ctrl: Any = problem.controller
    ctx: NetworkContext | None = None
    if problem.has_network:
        assert problem.network is not None
        why = blocks.network_reason(problem)
        if why is not None:  # a channel the network cannot reach would be exchanged ideally: refused, not ignored
            raise SimulationError(why)
        ctx = NetworkContext(problem.network, h, problem.plant.fleet.n_agents)
        ctrl = through_network(problem.controller, ctx)
    onboard: OnboardRun | None = None
    if problem.has_onboard:
        assert problem.onboard is not None
        onboard = OnboardRun(problem.onboard, problem.plant.fleet, problem.plant.uncertainty, h, n_steps, _initial(problem),
                             problem.t0)  # fmt: skip
        if problem.onboard.estimator is not None:  # the computed FDI informs the controllers; else the FDI model does
            ctrl = with_knowledge(ctrl, onboard.knowledge)
    closed = _closed_loop(problem, ctrl, onboard)
    dof = problem.plant.fleet.dof

    def deriv(
        t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray, act: Actuator | None, at_step: bool
    ) -> FloatArray:
        if ctx is not None:
            ctx.update(t, X[:, 0:dof], lp, at_step=at_step)
        return closed(t, X, lp, lv, la, act)

    c = np.asarray(integ.c)
    times = problem.t0 + h * np.arange(n_steps + 1)
    nodes = problem.reference.sample((times[:-1, None] + c[None, :] * h).ravel())
    s = c.size
    P = nodes.p.reshape(n_steps, s, DOF)
    V = nodes.v.reshape(n_steps, s, DOF)
    A = nodes.a.reshape(n_steps, s, DOF)
    end = problem.reference.sample([times[-1]])
    a_tab, b_tab = integ.a, integ.b
    event_steps: dict[int, float] = {}
    snapped = []
    for te in problem.event_times():
        k_e = round((te - problem.t0) / h)
        if abs(problem.t0 + k_e * h - te) > 1e-9 * max(1.0, abs(te)):
            snapped.append(f"{te:g}->{problem.t0 + k_e * h:g}")
        event_steps[k_e] = te
    left = 1.0 - 1e-9  # evaluate switching signals from the left at stage ends
    c_sw = np.where(c > 0, c * left, 0.0)
    n_rec = n_steps // record_every + 1
    rec = _Recorder(problem, n_rec + 1, ctrl, ctx)
    rec.onboard = onboard
    weights = tuple(float(w) for w in b_tab)
    act = problem.actuator
    X = _initial(problem)
    start = problem.reference.sample([times[0]])
    rec.record(times[0], X, start.p[0], start.v[0], start.a[0], act, times[0])
    status, t_div, message = "ok", None, ""
    K: list[FloatArray] = [X] * s
    report_every = max(1, n_steps // 100)
    for k in range(n_steps):
        t = times[k]
        if act is not None and k in event_steps:
            d = problem.plant.fleet.dof
            eta, nu, xc = X[:, 0:d], X[:, d : 2 * d], X[:, 2 * d :]
            if ctx is not None:
                ctx.update(t, eta, P[k, 0], at_step=True)
            if onboard is not None:
                eta, nu = onboard.view(eta, nu)
            cmd = ctrl.control(eta, nu, xc, P[k, 0], V[k, 0], A[k, 0], t=t).tau
            act = act.at_event(t, cmd)
        if onboard is not None:
            onboard.start_step()
        for i in range(s):
            Xi = X
            for j, aij in enumerate(a_tab[i]):
                if aij != 0.0:
                    Xi = Xi + (h * aij) * K[j]
            K[i] = deriv(t + c_sw[i] * h, Xi, P[k, i], V[k, i], A[k, i], act, i == 0)
        Xn = X + h * b_tab[0] * K[0]
        for i in range(1, s):
            Xn = Xn + (h * b_tab[i]) * K[i]
        X = Xn
        if not np.all(np.abs(X) < threshold):  # also catches NaN
            status = "diverged"
            t_div = float(times[k + 1])
            message = divergence_message(threshold, t_div)
            break
        if onboard is not None:
            onboard.after_step(k + 1, X, weights)
        if (k + 1) % record_every == 0:
            t_sw = times[k] + h * left
            if k + 1 < n_steps:
                rec.record(times[k + 1], X, P[k + 1, 0], V[k + 1, 0], A[k + 1, 0], act, t_sw)
            else:
                rec.record(times[k + 1], X, end.p[0], end.v[0], end.a[0], act, t_sw)
        if progress is not None and (k + 1) % report_every == 0:
            progress((k + 1) / n_steps)
    meta: dict[str, object] = {"integrator": integ.name, "dt": h, "record_every": record_every}
    if ctx is not None:
        meta.update(ctx.statistics())
    if onboard is not None:
        meta.update(onboard.metadata())
    if snapped:
        meta["events_snapped"] = ", ".join(snapped)
    return rec.result(status, t_div, message, meta)


def _simulate_adaptive(
    problem: FleetProblem,
    integ: Adaptive,
    record_every: int,
    threshold: float,
) -> Result:
    """Adaptive stepping with :func:`scipy.integrate.solve_ivp`, restarted at every event."""
    from scipy.integrate import solve_ivp

    deriv = _closed_loop(problem)
    X0 = _initial(problem)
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
    rec = _Recorder(problem, max(len(ts), 1))
    if len(ts):
        S = ref.sample(ts)
        for k in range(len(ts)):
            rec.record(float(ts[k]), ys[k].reshape(shape), S.p[k], S.v[k], S.a[k], acts[k], float(ts[k]))
    meta: dict[str, object] = {"integrator": f"adaptive-{integ.method}", "rtol": integ.rtol, "atol": integ.atol}
    return rec.result(status, t_div, message, meta)
