"""The single simulation entry point :func:`simulate`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.control.base import Controller
from shoal.errors import SimulationError
from shoal.formation.reference import Reference
from shoal.sim.integrators import Adaptive, ExplicitRK, Integrator, rk4
from shoal.sim.plant import FleetPlant
from shoal.sim.result import Result

FloatArray = NDArray[np.float64]

#: An actuator stage maps (t, commanded tau (N,3)) to delivered tau; identity when healthy.
Actuator = Callable[[float, FloatArray], FloatArray]


@dataclass(frozen=True)
class FleetProblem:
    """Everything that defines one closed-loop run, validated once.

    Parameters
    ----------
    plant
        True vehicles and uncertainty.
    controller
        The fleet controller (scheme).
    reference
        Virtual-leader trajectory.
    eta0, nu0
        Initial earth pose and body velocity, (N, 3).
    t_final
        End time (s).
    sigma
        Formation offsets (N, 3), for error reporting.
    t0
        Start time (s).
    """

    plant: FleetPlant
    controller: Controller
    reference: Reference
    eta0: FloatArray
    nu0: FloatArray
    t_final: float
    sigma: FloatArray
    t0: float = 0.0
    metadata: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.plant.fleet.n_agents
        for name in ("eta0", "nu0", "sigma"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n, 3):
                raise SimulationError(f"{name} must have shape ({n}, 3) for {n} agents, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0][0]) + 1
                raise SimulationError(f"{name} of agent {bad} is not a finite number; give finite initial values")
            object.__setattr__(self, name, arr)
        if not (np.isfinite(self.t_final) and self.t_final > self.t0):
            raise SimulationError(f"t_final must be a finite time after t0={self.t0}, got {self.t_final}")


class _Divergence(Exception):
    pass


def _closed_loop(problem: FleetProblem, actuator: Actuator | None) -> Callable[..., FloatArray]:
    plant, ctrl = problem.plant, problem.controller

    def deriv(t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray) -> FloatArray:
        eta, nu, xc = X[:, 0:3], X[:, 3:6], X[:, 6:]
        out = ctrl.control(eta, nu, xc, lp, lv, la)
        tau = out.tau if actuator is None else actuator(t, out.tau)
        eta_dot, nu_dot = plant.derivatives(eta, nu, tau)
        Xd = np.empty_like(X)
        Xd[:, 0:3] = eta_dot
        Xd[:, 3:6] = nu_dot
        Xd[:, 6:] = out.xc_dot
        return Xd

    return deriv


def simulate(
    problem: FleetProblem,
    *,
    integrator: Integrator | None = None,
    record_every: int = 1,
    actuator: Actuator | None = None,
    divergence_threshold: float = 1e6,
    progress: Callable[[float], None] | None = None,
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
    actuator
        Optional plant-side actuator stage (faults); identity if omitted.
    divergence_threshold
        A run whose state leaves ``|x| < divergence_threshold`` or becomes
        non-finite stops with ``status="diverged"`` and the time it happened.
    progress
        Called with the fraction done from time to time.
    """
    integ = integrator if integrator is not None else rk4(0.01)
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if isinstance(integ, Adaptive):
        return _simulate_adaptive(problem, integ, record_every, actuator, divergence_threshold)
    return _simulate_fixed(problem, integ, record_every, actuator, divergence_threshold, progress)


def _initial(problem: FleetProblem) -> FloatArray:
    s0 = problem.reference.sample([problem.t0])
    xc0 = problem.controller.initial_state(problem.eta0, problem.nu0, s0.p[0], s0.v[0])
    return np.concatenate([problem.eta0, problem.nu0, xc0], axis=1)


class _Recorder:
    def __init__(self, problem: FleetProblem, n_rec: int, actuator: Actuator | None) -> None:
        n = problem.plant.fleet.n_agents
        self.problem = problem
        self.actuator = actuator
        self.t = np.empty(n_rec)
        shape = (n_rec, n, 3)
        self.eta = np.empty(shape)
        self.nu = np.empty(shape)
        self.tau = np.empty(shape)
        self.tau_applied = np.empty(shape)
        self.z1d = np.empty(shape)
        self.z1d_dot = np.empty(shape)
        self.u = np.empty(shape)
        self.leader = np.empty((n_rec, 3))
        self.k = 0

    def record(self, t: float, X: FloatArray, lp: FloatArray, lv: FloatArray, la: FloatArray) -> None:
        k = self.k
        eta, nu, xc = X[:, 0:3], X[:, 3:6], X[:, 6:]
        out = self.problem.controller.control(eta, nu, xc, lp, lv, la)
        self.t[k] = t
        self.eta[k] = eta
        self.nu[k] = nu
        self.tau[k] = out.tau
        self.tau_applied[k] = out.tau if self.actuator is None else self.actuator(t, out.tau)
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
    actuator: Actuator | None,
    threshold: float,
    progress: Callable[[float], None] | None,
) -> Result:
    h = integ.dt
    if not (h > 0 and np.isfinite(h)):
        raise SimulationError(f"integration step dt must be positive, got {h}")
    n_steps = round((problem.t_final - problem.t0) / h)
    if n_steps < 1:
        raise SimulationError(f"t_final - t0 = {problem.t_final - problem.t0} s is shorter than one step dt={h}")
    deriv = _closed_loop(problem, actuator)
    c = np.asarray(integ.c)
    times = problem.t0 + h * np.arange(n_steps + 1)
    nodes = problem.reference.sample((times[:-1, None] + c[None, :] * h).ravel())
    s = c.size
    P = nodes.p.reshape(n_steps, s, 3)
    V = nodes.v.reshape(n_steps, s, 3)
    A = nodes.a.reshape(n_steps, s, 3)
    end = problem.reference.sample([times[-1]])
    a_tab, b_tab = integ.a, integ.b
    n_rec = n_steps // record_every + 1
    rec = _Recorder(problem, n_rec + 1, actuator)
    X = _initial(problem)
    start = problem.reference.sample([times[0]])
    rec.record(times[0], X, start.p[0], start.v[0], start.a[0])
    status, t_div, message = "ok", None, ""
    K: list[FloatArray] = [X] * s
    report_every = max(1, n_steps // 100)
    for k in range(n_steps):
        t = times[k]
        for i in range(s):
            Xi = X
            for j, aij in enumerate(a_tab[i]):
                if aij != 0.0:
                    Xi = Xi + (h * aij) * K[j]
            K[i] = deriv(t + c[i] * h, Xi, P[k, i], V[k, i], A[k, i])
        Xn = X + h * b_tab[0] * K[0]
        for i in range(1, s):
            Xn = Xn + (h * b_tab[i]) * K[i]
        X = Xn
        if not np.all(np.abs(X) < threshold):  # also catches NaN
            status = "diverged"
            t_div = float(times[k + 1])
            message = (
                f"state left |x| < {threshold:g} (or became NaN) at t = {t_div:.3f} s; "
                "the closed loop is unstable for these gains/faults, or dt is too large"
            )
            break
        if (k + 1) % record_every == 0:
            if k + 1 < n_steps:
                rec.record(times[k + 1], X, P[k + 1, 0], V[k + 1, 0], A[k + 1, 0])
            else:
                rec.record(times[k + 1], X, end.p[0], end.v[0], end.a[0])
        if progress is not None and (k + 1) % report_every == 0:
            progress((k + 1) / n_steps)
    meta = {"integrator": integ.name, "dt": h, "record_every": record_every}
    return rec.result(status, t_div, message, meta)


def _simulate_adaptive(
    problem: FleetProblem,
    integ: Adaptive,
    record_every: int,
    actuator: Actuator | None,
    threshold: float,
) -> Result:
    from scipy.integrate import solve_ivp

    deriv = _closed_loop(problem, actuator)
    X0 = _initial(problem)
    shape = X0.shape
    ref = problem.reference

    check = {"on": True}

    def f(t: float, y: FloatArray) -> FloatArray:
        s = ref.sample([t])
        X = y.reshape(shape)
        if check["on"] and not np.all(np.abs(X) < threshold):
            raise _Divergence(t)
        return deriv(t, X, s.p[0], s.v[0], s.a[0]).ravel()

    dt_rec = integ.dt * record_every
    n_rec = round((problem.t_final - problem.t0) / dt_rec) + 1
    t_eval: FloatArray = np.asarray(problem.t0 + dt_rec * np.arange(n_rec), dtype=float)
    t_eval = t_eval[t_eval <= problem.t_final + 1e-12]
    status, t_div, message = "ok", None, ""

    def solve(t_end: float, te: FloatArray) -> tuple[FloatArray, FloatArray, bool, str]:
        sol = solve_ivp(
            f,
            (problem.t0, t_end),
            X0.ravel(),
            method=integ.method,
            t_eval=te,
            rtol=integ.rtol,
            atol=integ.atol,
            max_step=integ.max_step,
        )
        return sol.t, sol.y.T, bool(sol.success), str(sol.message)

    try:
        ts, ys, ok, msg = solve(float(t_eval[-1]), t_eval)
        if not ok:
            status, message = "failed", f"adaptive solver failed: {msg}"
    except _Divergence as exc:
        t_div = float(exc.args[0])
        status = "diverged"
        message = f"state left |x| < {threshold:g} (or became NaN) near t = {t_div:.3f} s"
        check["on"] = False
        keep: FloatArray = t_eval[t_eval < t_div]
        ts, ys, _, _ = solve(float(keep[-1]) if keep.size else problem.t0, keep)
    rec = _Recorder(problem, len(ts), actuator)
    S = ref.sample(ts) if len(ts) else None
    for k in range(len(ts)):
        assert S is not None
        rec.record(float(ts[k]), ys[k].reshape(shape), S.p[k], S.v[k], S.a[k])
    meta = {"integrator": f"adaptive-{integ.method}", "rtol": integ.rtol, "atol": integ.atol}
    return rec.result(status, t_div, message, meta)
