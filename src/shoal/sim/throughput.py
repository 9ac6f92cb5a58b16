"""High-throughput batched kernel for the common case: many DSC problems in SIMD lanes.

:func:`simulate_many` runs B problems of the same structure (agents, steps,
start time, scheme options) in *one* compiled time loop whose state is a
structure of arrays with the batch index innermost: every array is shaped
``[component, agent, lane]``, so the innermost loop of every formula runs over
the lanes of a chunk of problems and LLVM vectorises it (AVX2/AVX-512).  The
whole right-hand side (consensus generator, DSC law, plant) is written inline
in one function; ``sin``/``cos`` are evaluated by an inlined polynomial
(Cody-Waite reduction by pi/2, cephes minimax coefficients, ~1 ulp), because
calls into libm cannot be vectorised.  ``prange`` hands chunks of lanes to
numba's threads.

Supported (:func:`supports_many`): :class:`~shoal.control.schemes.ConsensusDSC`
(``scheme`` ``"semi_desired"`` or ``"centralized"``, ``second_derivative``
``"analytic"`` or ``"zero"``, ``norm`` ``"vector"`` or ``"component"``, any
``initial``), :class:`~shoal.control.schemes.DecentralizedDSC`;
:class:`~shoal.vehicles.uncertainty.NoUncertainty` /
:class:`~shoal.vehicles.uncertainty.ThesisUncertainty` (both frames) as the
plant uncertainty and as the controller's bound; linear and quadratic
damping; any graph (stored dense, at most :data:`MAX_AGENTS` agents); the
classical ``rk4`` tableau.  No actuator stage, faults or fault-tolerant
wrappers.  Every per-problem parameter may differ across the batch
(gains, models, graphs, offsets, uncertainty scales and frames).

Accuracy.  The kernel is compiled with the fast-math flags ``contract``
(FMA), ``arcp``, ``nsz`` and ``afn`` -- not ``fastmath=True``: ``nnan``/``ninf``
would let LLVM delete the NaN test of the divergence check, and ``reassoc``
would fold the three-part range reduction of the polynomial ``sin``/``cos``.
Results agree with ``simulate(p, engine="numpy")`` to about 1e-12 relative on
100 s runs (tested to rtol = atol = 1e-9 in ``tests/test_throughput.py``); they
are not bit-identical.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shoal.control.schemes import ConsensusDSC, DecentralizedDSC
from shoal.graphs.graph import CommGraph
from shoal.sim import fast
from shoal.sim.integrators import ExplicitRK, Integrator, rk4
from shoal.sim.result import Result
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import NoUncertainty, ThesisUncertainty

if TYPE_CHECKING:  # pragma: no cover
    from shoal.sim.simulate import FleetProblem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["MAX_AGENTS", "MIN_BATCH", "simulate_many", "supports_many", "unsupported_reason_many"]

#: Largest fleet the dense per-lane graph storage accepts (N^2 weights per problem).
MAX_AGENTS = 64
#: Smallest group :func:`shoal.sim.batch.simulate_batch` hands to this kernel (fewer problems leave
#: most SIMD lanes of a chunk as padding; the sequential per-problem kernel is faster there).
MIN_BATCH = 8
#: Lanes per chunk handed to one thread (a multiple of 8: one AVX-512 register of float64).
CHUNK = 128

_FLAGS = frozenset({"contract", "arcp", "nsz", "afn"})
_RK4 = rk4(0.01)
_KERNEL: Callable[..., Any] | None = None


# ---------------------------------------------------------------- support checks
def _is_rk4(integ: object) -> bool:
    return isinstance(integ, ExplicitRK) and integ.a == _RK4.a and integ.b == _RK4.b and integ.c == _RK4.c


def _unc_ok(model: object) -> bool:
    return type(model) in (NoUncertainty, ThesisUncertainty) and getattr(model, "frame", "") in (
        "earth_acceleration",
        "body_force",
    )


def _fleet_ok(fl: object, n: int) -> bool:
    """A FleetModel of n agents whose M and M^-1 have the xz-symmetry zeros the kernel skips."""
    if not isinstance(fl, FleetModel) or fl.n_agents != n:
        return False
    off = ((0, 1), (0, 2), (1, 0), (2, 0))
    return not any(fl.M[:, i, j].any() or fl.M_inv[:, i, j].any() for i, j in off)


def _problem_reason(p: FleetProblem) -> str | None:
    ctrl = p.controller
    n = p.plant.fleet.n_agents
    if n > MAX_AGENTS:
        return f"more than {MAX_AGENTS} agents (dense per-lane graph storage)"
    if getattr(p, "actuator", None) is not None:
        return "actuator stages are not supported by the throughput kernel"
    if type(ctrl) is ConsensusDSC:
        if ctrl.second_derivative not in ("analytic", "zero"):
            return f"second_derivative {ctrl.second_derivative!r} is not supported by the throughput kernel"
        if ctrl.consensus.norm not in ("vector", "component"):
            return "consensus norm not supported"
        if not isinstance(ctrl.graph, CommGraph) or ctrl.graph.n_agents != n:
            return "graph does not match the fleet"
        if fast._per_agent(ctrl.sigma, n) is None:
            return "sigma shape"
    elif type(ctrl) is DecentralizedDSC:
        try:
            np.broadcast_to(np.asarray(ctrl.beta, dtype=float), (n,))
            np.broadcast_to(np.asarray(ctrl.alpha, dtype=float), (n,))
        except (ValueError, TypeError):
            return "beta/alpha shape"
    else:
        return f"controller {type(ctrl).__name__} is not supported by the throughput kernel"
    if not (_unc_ok(p.plant.uncertainty) and _unc_ok(ctrl.bound)):
        return "only NoUncertainty and ThesisUncertainty are supported by the throughput kernel"
    if not (_fleet_ok(ctrl.fleet, n) and _fleet_ok(p.plant.fleet, n)):
        return "vehicle models do not have the xz-symmetric mass-matrix pattern"
    g = ctrl.gains
    if fast._per_agent(g.lambda1, n) is None or fast._per_agent(g.lambda2, n) is None:
        return "gain shapes"
    return None


def unsupported_reason_many(problems: Sequence[FleetProblem], integrator: Integrator | None = None) -> str | None:
    """Why :func:`simulate_many` cannot run ``problems`` with ``integrator``, or None if it can."""
    if not fast.numba_available():
        return "numba is not installed"
    integ = integrator if integrator is not None else _RK4
    if not _is_rk4(integ):
        return "the throughput kernel runs the classical rk4 tableau only"
    for k, p in enumerate(problems):
        why = _problem_reason(p)
        if why is not None:
            return f"problem {k}: {why}"
    return None


def supports_many(problems: Sequence[FleetProblem], integrator: Integrator | None = None) -> bool:
    """True if :func:`simulate_many` can run every problem of ``problems`` with ``integrator``."""
    try:
        return unsupported_reason_many(problems, integrator) is None
    except (AttributeError, TypeError, ValueError):
        return False


# ---------------------------------------------------------------- the kernel (compiled lazily)
_PIO2_1 = 1.57079625129699707031e00  # pi/2 in three parts (cephes DP1..DP3 doubled); k * _PIO2_1 exact
_PIO2_2 = 7.54978941586159635335e-08
_PIO2_3 = 5.39030285815811905290e-15
_TWO_OVER_PI = 0.63661977236758134308


def _k_sincos(x: Any) -> Any:
    """(sin x, cos x): reduction to [-pi/4, pi/4] by multiples of pi/2, cephes polynomials (~1 ulp)."""
    kf = math.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - kf * _PIO2_1) - kf * _PIO2_2) - kf * _PIO2_3
    z = r * r
    sp = r + r * z * (
        ((((1.58962301576546568060e-10 * z - 2.50507477628578072866e-8) * z + 2.75573136213857245213e-6) * z
            - 1.98412698295895385996e-4) * z + 8.33333333332211858878e-3) * z - 1.66666666666666307295e-1
    )  # fmt: skip
    cp = 1.0 - 0.5 * z + z * z * (
        ((((-1.13585365213876817300e-11 * z + 2.08757008419747316778e-9) * z - 2.75573141792967388112e-7) * z
            + 2.48015872888517045348e-5) * z - 1.38888888888730564116e-3) * z + 4.16666666666665929218e-2
    )  # fmt: skip
    q = np.int64(kf) & 3
    s = cp if (q & 1) != 0 else sp
    c = sp if (q & 1) != 0 else cp
    s = -s if (q & 2) != 0 else s
    c = -c if ((q + 1) & 2) != 0 else c
    return s, c


def _k_chunk(
    X0: Any, rix: Any, P: Any, V: Any, A: Any, LP: Any, LV: Any, LA: Any, times: Any, h: Any, rec_every: Any, thr: Any,
    ctrl: Any, second: Any, vec: Any, lam1: Any, lam2: Any, eps2: Any, xi1: Any, xi2: Any, sm: Any, sigma: Any,
    beta: Any, alpha: Any, lap: Any, nzm: Any, pin: Any, bsc: Any, usc: Any, fe: Any, Mc: Any, Dc: Any, qc: Any,
    Mp: Any, Mpi: Any, Dp: Any, qp: Any, same: Any,
    r_eta: Any, r_nu: Any, r_tau: Any, r_z1d: Any, r_z1dd: Any, r_u: Any, r_t: Any, r_lead: Any, out_rec: Any, out_div: Any,
) -> None:  # fmt: skip
    """The whole rk4 time loop of one chunk of W lanes; arrays ``[component, agent, lane]``."""
    nx, n, W = X0.shape
    n_steps = P.shape[1]
    X = X0.copy()
    Xi = X0.copy()
    Xn = np.empty_like(X0)
    z1 = np.zeros((3, n, W))
    e = np.zeros((3, n, W))
    w = np.zeros((3, n, W))
    zd = np.zeros((3, n, W))
    zdd = np.zeros((3, n, W))
    lp = np.empty((3, W))
    lv = np.empty((3, W))
    la = np.empty((3, W))
    T = np.empty((14, W))
    Dv = np.empty((6, W))
    bad = np.zeros(W, dtype=np.int64)
    alive = np.ones(W, dtype=np.int64)
    hb0, hb1 = h / 6.0, h / 3.0
    n_alive = W
    rec = 0
    for k in range(-1, n_steps):
        for st in range(5):
            if st < 4:
                if k < 0:
                    continue
                if st == 0:
                    for m in range(nx):
                        for i in range(n):
                            for b in range(W):
                                Xn[m, i, b] = X[m, i, b]
                                Xi[m, i, b] = X[m, i, b]
                for b in range(W):
                    r = rix[b]
                    for d in range(3):
                        lp[d, b] = P[r, k, st, d]
                        lv[d, b] = V[r, k, st, d]
                        la[d, b] = A[r, k, st, d]
                hb = hb0 if (st == 0 or st == 3) else hb1
                ha = h if st == 2 else 0.5 * h
            else:
                if k >= 0:
                    # end of the step: X <- Xn, divergence check
                    for m in range(nx):
                        for i in range(n):
                            for b in range(W):
                                v = Xn[m, i, b]
                                X[m, i, b] = v
                                Xi[m, i, b] = v
                    for m in range(nx):
                        for i in range(n):
                            for b in range(W):
                                if not (abs(X[m, i, b]) < thr):
                                    bad[b] = 1
                    for b in range(W):
                        if bad[b] != 0:
                            bad[b] = 0
                            if alive[b] != 0:
                                alive[b] = 0
                                n_alive -= 1
                                out_div[b] = k
                                out_rec[b] = rec
                            for m in range(nx):  # a dead lane continues on zeros (finite, cheap)
                                for i in range(n):
                                    X[m, i, b] = 0.0
                                    Xi[m, i, b] = 0.0
                    if n_alive == 0:
                        return
                    if (k + 1) % rec_every != 0:
                        break
                for b in range(W):
                    r = rix[b]
                    for d in range(3):
                        lp[d, b] = LP[r, k + 1, d]
                        lv[d, b] = LV[r, k + 1, d]
                        la[d, b] = LA[r, k + 1, d]
                hb = 0.0
                ha = 0.0
            # ---------------- desired trajectory z1, zd, zdd for every agent
            if ctrl == 0:  # decentralized: polar offsets from the leader (eq. 3.2.3)
                for i in range(n):
                    for b in range(W):
                        sn, cs = _k_sincos(lp[2, b] + alpha[i, b])
                        bb = beta[i, b]
                        wl = lv[2, b]
                        wd = la[2, b]
                        z1[0, i, b] = lp[0, b] + bb * cs
                        z1[1, i, b] = lp[1, b] + bb * sn
                        z1[2, i, b] = lp[2, b]
                        zd[0, i, b] = lv[0, b] - bb * sn * wl
                        zd[1, i, b] = lv[1, b] + bb * cs * wl
                        zd[2, i, b] = wl
                        zdd[0, i, b] = la[0, b] - bb * cs * wl * wl - bb * sn * wd
                        zdd[1, i, b] = la[1, b] - bb * sn * wl * wl + bb * cs * wd
                        zdd[2, i, b] = wd
            else:  # consensus generator (3.2.6)
                for d in range(3):
                    for i in range(n):
                        for b in range(W):
                            v = Xi[6 + d, i, b]
                            z1[d, i, b] = v
                            w[d, i, b] = v - sigma[d, i, b]
                for i in range(n):
                    for d in range(3):
                        for b in range(W):
                            e[d, i, b] = 0.0
                    for j in range(n):
                        if nzm[i, j] == 0:
                            continue
                        for d in range(3):
                            for b in range(W):
                                e[d, i, b] += lap[i, j, b] * w[d, j, b]
                    for d in range(3):
                        for b in range(W):
                            e[d, i, b] = e[d, i, b] + pin[i, b] * (w[d, i, b] - lp[d, b])
                for i in range(n):
                    if vec:
                        for b in range(W):
                            e0, e1, e2 = e[0, i, b], e[1, i, b], e[2, i, b]
                            den = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + sm[b]
                            zd[0, i, b] = -xi1[b] * e0 - xi2[b] * (e0 / den)
                            zd[1, i, b] = -xi1[b] * e1 - xi2[b] * (e1 / den)
                            zd[2, i, b] = -xi1[b] * e2 - xi2[b] * (e2 / den)
                    else:
                        for d in range(3):
                            for b in range(W):
                                ed = e[d, i, b]
                                zd[d, i, b] = -xi1[b] * ed - xi2[b] * (ed / (abs(ed) + sm[b]))
                if second == 0:  # analytic z1d_ddot: e_dot = disagreement of zd with the leader velocity
                    for i in range(n):
                        for d in range(3):
                            for b in range(W):
                                w[d, i, b] = 0.0
                        for j in range(n):
                            if nzm[i, j] == 0:
                                continue
                            for d in range(3):
                                for b in range(W):
                                    w[d, i, b] += lap[i, j, b] * zd[d, j, b]
                        for d in range(3):
                            for b in range(W):
                                w[d, i, b] = w[d, i, b] + pin[i, b] * (zd[d, i, b] - lv[d, b])
                    for i in range(n):
                        if vec:
                            for b in range(W):
                                e0, e1, e2 = e[0, i, b], e[1, i, b], e[2, i, b]
                                d0, d1, d2 = w[0, i, b], w[1, i, b], w[2, i, b]
                                nrm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                                den = nrm + sm[b]
                                ndot = (e0 * d0 + e1 * d1 + e2 * d2) / (nrm if nrm > 0.0 else 1.0)
                                q = ndot / (den * den)
                                zdd[0, i, b] = -xi1[b] * d0 - xi2[b] * (d0 / den - e0 * q)
                                zdd[1, i, b] = -xi1[b] * d1 - xi2[b] * (d1 / den - e1 * q)
                                zdd[2, i, b] = -xi1[b] * d2 - xi2[b] * (d2 / den - e2 * q)
                        else:
                            for d in range(3):
                                for b in range(W):
                                    a = abs(e[d, i, b]) + sm[b]
                                    dd = w[d, i, b]
                                    zdd[d, i, b] = -xi1[b] * dd - xi2[b] * (dd * sm[b] / (a * a))
            # ---------------- DSC law (dsc_law) and plant, agent by agent; branch-free lane loops
            for i in range(n):
                for b in range(W):  # controller: T = tau (0-2), u (3-5), sin, cos (6, 7), C nu (8-10), D nu (11-13)
                    psi = Xi[2, i, b]
                    sn, cs = _k_sincos(psi)
                    n0, n1, n2 = Xi[3, i, b], Xi[4, i, b], Xi[5, i, b]
                    zz0 = cs * n0 - sn * n1
                    zz1 = sn * n0 + cs * n1
                    rho = bsc[b] * abs(psi)
                    rr = rho * rho
                    e2s = eps2[b]
                    s1 = Xi[0, i, b] - z1[0, i, b]
                    s2 = zz0 - (zd[0, i, b] - lam1[0, i, b] * s1)
                    u0 = (zdd[0, i, b] - lam1[0, i, b] * (zz0 - zd[0, i, b])) - lam2[0, i, b] * s2 - s2 * rr / e2s
                    s1 = Xi[1, i, b] - z1[1, i, b]
                    s2 = zz1 - (zd[1, i, b] - lam1[1, i, b] * s1)
                    u1 = (zdd[1, i, b] - lam1[1, i, b] * (zz1 - zd[1, i, b])) - lam2[1, i, b] * s2 - s2 * rr / e2s
                    s1 = psi - z1[2, i, b]
                    s2 = n2 - (zd[2, i, b] - lam1[2, i, b] * s1)
                    u2 = (zdd[2, i, b] - lam1[2, i, b] * (n2 - zd[2, i, b])) - lam2[2, i, b] * s2
                    ab0 = (cs * u0 + sn * u1) + n2 * n1
                    ab1 = (-sn * u0 + cs * u1) - n2 * n0
                    ca = Mc[1, i, b] * n1 + Mc[2, i, b] * n2
                    cb = Mc[0, i, b] * n0
                    k0, k1, k2 = -ca * n2, cb * n2, ca * n0 - cb * n1
                    au, av, ar = abs(n0), abs(n1), abs(n2)
                    f0 = Dc[0, i, b] * n0 + Dc[1, i, b] * n1 + Dc[2, i, b] * n2
                    f1 = Dc[3, i, b] * n0 + Dc[4, i, b] * n1 + Dc[5, i, b] * n2
                    f2 = Dc[6, i, b] * n0 + Dc[7, i, b] * n1 + Dc[8, i, b] * n2
                    f0 -= qc[0, i, b] * au * n0
                    f1 -= (qc[1, i, b] * av + qc[2, i, b] * ar) * n1 + (qc[3, i, b] * av + qc[4, i, b] * ar) * n2
                    f2 -= (qc[5, i, b] * av + qc[6, i, b] * ar) * n1 + (qc[7, i, b] * av + qc[8, i, b] * ar) * n2
                    T[0, b] = Mc[0, i, b] * ab0 + k0 + f0
                    T[1, b] = (Mc[1, i, b] * ab1 + Mc[2, i, b] * u2) + k1 + f1
                    T[2, b] = (Mc[3, i, b] * ab1 + Mc[4, i, b] * u2) + k2 + f2
                    T[3, b] = u0
                    T[4, b] = u1
                    T[5, b] = u2
                    T[6, b] = sn
                    T[7, b] = cs
                    T[8, b] = k0
                    T[9, b] = k1
                    T[10, b] = k2
                    T[11, b] = f0
                    T[12, b] = f1
                    T[13, b] = f2
                if st == 4:
                    for b in range(W):
                        if alive[b] != 0:
                            for d in range(3):
                                r_eta[b, rec, i, d] = Xi[d, i, b]
                                r_nu[b, rec, i, d] = Xi[3 + d, i, b]
                                r_z1d[b, rec, i, d] = z1[d, i, b]
                                r_z1dd[b, rec, i, d] = zd[d, i, b]
                                r_tau[b, rec, i, d] = T[d, b]
                                r_u[b, rec, i, d] = T[3 + d, b]
                    continue
                if same == 0:  # C(nu) nu, D(nu) nu of the true model (else the controller's values are reused)
                    for b in range(W):
                        n0, n1, n2 = Xi[3, i, b], Xi[4, i, b], Xi[5, i, b]
                        ca = Mp[1, i, b] * n1 + Mp[2, i, b] * n2
                        cb = Mp[0, i, b] * n0
                        au, av, ar = abs(n0), abs(n1), abs(n2)
                        f0 = Dp[0, i, b] * n0 + Dp[1, i, b] * n1 + Dp[2, i, b] * n2
                        f1 = Dp[3, i, b] * n0 + Dp[4, i, b] * n1 + Dp[5, i, b] * n2
                        f2 = Dp[6, i, b] * n0 + Dp[7, i, b] * n1 + Dp[8, i, b] * n2
                        f0 -= qp[0, i, b] * au * n0
                        f1 -= (qp[1, i, b] * av + qp[2, i, b] * ar) * n1 + (qp[3, i, b] * av + qp[4, i, b] * ar) * n2
                        f2 -= (qp[5, i, b] * av + qp[6, i, b] * ar) * n1 + (qp[7, i, b] * av + qp[8, i, b] * ar) * n2
                        T[8, b] = -ca * n2
                        T[9, b] = cb * n2
                        T[10, b] = ca * n0 - cb * n1
                        T[11, b] = f0
                        T[12, b] = f1
                        T[13, b] = f2
                for b in range(W):  # plant: Dv = (eta_dot, nu_dot)
                    psi = Xi[2, i, b]
                    n0, n1, n2 = Xi[3, i, b], Xi[4, i, b], Xi[5, i, b]
                    sn, cs = T[6, b], T[7, b]
                    g0 = T[0, b] - T[8, b] - T[11, b]
                    g1 = T[1, b] - T[9, b] - T[12, b]
                    g2 = T[2, b] - T[10, b] - T[13, b]
                    a0 = Mpi[0, i, b] * g0
                    a1 = Mpi[1, i, b] * g1 + Mpi[2, i, b] * g2
                    a2 = Mpi[3, i, b] * g1 + Mpi[4, i, b] * g2
                    us = usc[b] * psi
                    _, cq = _k_sincos(psi * psi)
                    d0 = us * sn
                    d1 = us * cq
                    fb = fe[b]
                    Dv[0, b] = cs * n0 - sn * n1
                    Dv[1, b] = sn * n0 + cs * n1
                    Dv[2, b] = n2
                    Dv[3, b] = a0 + fb * (cs * d0 + sn * d1) - (1.0 - fb) * (Mpi[0, i, b] * d0)
                    Dv[4, b] = a1 + fb * (-sn * d0 + cs * d1) - (1.0 - fb) * (Mpi[1, i, b] * d1)
                    Dv[5, b] = a2 - (1.0 - fb) * (Mpi[3, i, b] * d1)
                # rk4 stage sums: Xn += hb * Xdot, next stage input Xi = X + ha * Xdot
                for m in range(6):
                    for b in range(W):
                        Xn[m, i, b] += hb * Dv[m, b]
                if ctrl != 0:
                    for d in range(3):
                        for b in range(W):
                            Xn[6 + d, i, b] += hb * zd[d, i, b]
                if st < 3:
                    for m in range(6):
                        for b in range(W):
                            Xi[m, i, b] = X[m, i, b] + ha * Dv[m, b]
                    if ctrl != 0:
                        for d in range(3):
                            for b in range(W):
                                Xi[6 + d, i, b] = X[6 + d, i, b] + ha * zd[d, i, b]
            if st == 4:
                for b in range(W):
                    if alive[b] != 0:
                        r_t[b, rec] = times[k + 1]
                        for d in range(3):
                            r_lead[b, rec, d] = lp[d, b]
                rec += 1
    for b in range(W):
        if alive[b] != 0:
            out_rec[b] = rec


def _k_many(
    X0: Any, rix: Any, P: Any, V: Any, A: Any, LP: Any, LV: Any, LA: Any, times: Any, h: Any, rec_every: Any, thr: Any,
    ctrl: Any, second: Any, vec: Any, lam1: Any, lam2: Any, eps2: Any, xi1: Any, xi2: Any, sm: Any, sigma: Any,
    beta: Any, alpha: Any, lap: Any, nzm: Any, pin: Any, bsc: Any, usc: Any, fe: Any, Mc: Any, Dc: Any, qc: Any,
    Mp: Any, Mpi: Any, Dp: Any, qp: Any, same: Any,
    r_eta: Any, r_nu: Any, r_tau: Any, r_z1d: Any, r_z1dd: Any, r_u: Any, r_t: Any, r_lead: Any, out_rec: Any, out_div: Any,
) -> None:  # fmt: skip
    """Every chunk (leading axis of the per-lane arrays) in parallel: one ``_k_chunk`` call each."""
    for c in prange(X0.shape[0]):
        _k_chunk(
            X0[c], rix[c], P, V, A, LP, LV, LA, times, h, rec_every, thr, ctrl, second, vec, lam1[c], lam2[c], eps2[c],
            xi1[c], xi2[c], sm[c], sigma[c], beta[c], alpha[c], lap[c], nzm, pin[c], bsc[c], usc[c], fe[c], Mc[c], Dc[c],
            qc[c], Mp[c], Mpi[c], Dp[c], qp[c], same, r_eta[c], r_nu[c], r_tau[c], r_z1d[c], r_z1dd[c], r_u[c], r_t[c],
            r_lead[c], out_rec[c], out_div[c],
        )  # fmt: skip


prange = range  # replaced by numba.prange when the kernel is built


def _build() -> Callable[..., Any]:
    """Compile (or load from numba's disk cache) the parallel kernel; imports numba lazily."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    import llvmlite.binding as llvm
    import numba

    # The fused loops read ~20 per-lane arrays and write 2-3: allow the vectoriser the runtime
    # no-alias checks (a few compares per loop entry) instead of giving up at its default of 8.
    llvm.set_option("", "-runtime-memory-check-threshold=1024")
    llvm.set_option("", "-vectorize-memory-check-threshold=4096")
    llvm.set_option("", "-vectorize-scev-check-threshold=1024")
    flags = set(_FLAGS)
    g = globals()
    g["_k_sincos"] = numba.njit(cache=True, error_model="numpy", fastmath=flags, inline="always")(g["_k_sincos"])
    g["_k_chunk"] = numba.njit(cache=True, error_model="numpy", fastmath=flags)(g["_k_chunk"])
    g["prange"] = numba.prange
    _KERNEL = numba.njit(cache=True, error_model="numpy", fastmath=flags, parallel=True)(g["_k_many"])
    return _KERNEL


# ---------------------------------------------------------------- driver
def _lanes(rows: list[FloatArray], n_chunks: int, width: int) -> FloatArray:
    """Stack per-problem arrays along a last lane axis, pad by repeating the last problem, split into chunks."""
    arr = np.stack(rows, axis=-1)
    pad = n_chunks * width - arr.shape[-1]
    if pad:
        arr = np.concatenate([arr, np.repeat(arr[..., -1:], pad, axis=-1)], axis=-1)
    arr = arr.reshape(*arr.shape[:-1], n_chunks, width)
    return np.ascontiguousarray(np.moveaxis(arr, -2, 0))


def _mass5(M: FloatArray) -> FloatArray:
    """(5, N): M[0,0], M[1,1], M[1,2], M[2,1], M[2,2] of (N, 3, 3) xz-symmetric matrices."""
    return np.stack([M[:, 0, 0], M[:, 1, 1], M[:, 1, 2], M[:, 2, 1], M[:, 2, 2]])


def _group_key(p: FleetProblem, n_steps: int) -> tuple[int, int, float, int, int, int]:
    ctrl = p.controller
    if isinstance(ctrl, ConsensusDSC):
        return (p.plant.fleet.n_agents, n_steps, float(p.t0), 1, 0 if ctrl.second_derivative == "analytic" else 2,
                int(ctrl.consensus.norm == "vector"))  # fmt: skip
    return (p.plant.fleet.n_agents, n_steps, float(p.t0), 0, 0, 1)


def _unc(model: object) -> tuple[float, float]:
    """(bound scale |s|, value scale s) of NoUncertainty / ThesisUncertainty."""
    if isinstance(model, ThesisUncertainty):
        return abs(float(model.scale)), float(model.scale)
    return 0.0, 0.0


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def simulate_many(
    problems: Sequence[FleetProblem],
    integrator: Integrator | None = None,
    record_every: int = 1,
    divergence_threshold: float = 1e6,
    n_threads: int | None = None,
    *,
    chunk: int | None = None,
    stats: dict[str, float] | None = None,
) -> list[Result] | None:
    """Run ``problems`` in the SIMD batch kernel; ``None`` if any of them is not supported.

    Parameters are those of :func:`shoal.sim.batch.simulate_batch`; ``chunk``
    is the number of lanes per thread task (default :data:`CHUNK`, reduced so
    small batches still give every thread work); ``stats`` gets wall times
    ``prepare``, ``kernel`` (including the first compilation or cache load) and
    ``results``.  Problems are grouped by (agents, steps, start time, scheme
    options), one kernel call per group; results come back in input order.
    """
    from shoal.errors import SimulationError

    integ = integrator if integrator is not None else _RK4
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if not problems or not supports_many(problems, integ):
        return None
    assert isinstance(integ, ExplicitRK)
    try:
        kernel = _build()
    except ImportError:
        return None
    timings = {"prepare": 0.0, "kernel": 0.0, "results": 0.0}
    groups: dict[tuple[int, int, float, int, int, int], list[int]] = {}
    for k, p in enumerate(problems):
        _, n_steps = fast._steps(p, integ, record_every)
        groups.setdefault(_group_key(p, n_steps), []).append(k)
    results: list[Result | None] = [None] * len(problems)
    prev = None
    if n_threads is not None:
        import numba

        prev = int(numba.get_num_threads())
        numba.set_num_threads(int(n_threads))
    try:
        for key, idx in groups.items():
            ok = _run_group(kernel, problems, key, idx, integ, record_every, divergence_threshold, chunk, results, timings)
            if not ok:
                return None
    finally:
        if prev is not None:
            import numba

            numba.set_num_threads(prev)
    if stats is not None:
        stats.update(timings)
    out = [r for r in results if r is not None]
    return out if len(out) == len(problems) else None


def _run_group(
    kernel: Any,
    problems: Sequence[FleetProblem],
    key: tuple[int, int, float, int, int, int],
    idx: list[int],
    integ: ExplicitRK,
    record_every: int,
    threshold: float,
    chunk: int | None,
    results: list[Result | None],
    timings: dict[str, float],
) -> bool:
    t_prep = time.perf_counter()
    n, n_steps, t0, ctrl, second, vec = key
    h = float(integ.dt)
    _, _, c, _, _ = fast._tableau(integ)
    times = np.asarray(t0 + h * np.arange(n_steps + 1), dtype=np.float64)
    B = len(idx)
    width = int(chunk) if chunk is not None else CHUNK
    per_thread = -(-B // max(1, _threads()))
    width = max(8, min(width, -(-per_thread // 8) * 8))
    n_chunks = -(-B // width)

    ref_slot: dict[int, int] = {}
    samples: list[tuple[FloatArray, ...]] = []
    rix = np.empty(B, dtype=np.int64)
    for b, k in enumerate(idx):
        ref = problems[k].reference
        slot = ref_slot.get(id(ref))
        if slot is None:
            slot = ref_slot[id(ref)] = len(samples)
            samples.append(fast._reference_samples(ref, times, c, h))
        rix[b] = slot
    P, V, A, LP, LV, LA = (np.ascontiguousarray(np.stack([s[j] for s in samples])) for j in range(6))

    n_xc = 3 if ctrl == 1 else 0
    cols: dict[str, list[FloatArray]] = {name: [] for name in (
        "X0", "lam1", "lam2", "eps2", "xi1", "xi2", "sm", "sigma", "beta", "alpha", "lap", "pin", "bsc", "usc", "fe",
        "Mc", "Dc", "qc", "Mp", "Mpi", "Dp", "qp")}  # fmt: skip
    same = 1
    nz = np.zeros((n, n), dtype=bool)
    for b, k in enumerate(idx):
        p = problems[k]
        ct = p.controller
        assert isinstance(ct, ConsensusDSC | DecentralizedDSC)
        X0 = fast._initial_state(p, n_xc, LP[rix[b], 0], LV[rix[b], 0])
        if X0 is None:
            return False
        cols["X0"].append(X0.T)
        g = ct.gains
        cols["lam1"].append(np.broadcast_to(np.asarray(g.lambda1, dtype=float), (n, 3)).T)
        cols["lam2"].append(np.broadcast_to(np.asarray(g.lambda2, dtype=float), (n, 3)).T)
        cols["eps2"].append(np.asarray(2.0 * float(g.epsilon)))
        if isinstance(ct, ConsensusDSC):
            cg = ct.consensus
            cols["xi1"].append(np.asarray(float(cg.xi1)))
            cols["xi2"].append(np.asarray(float(cg.xi2)))
            cols["sm"].append(np.asarray(float(cg.smoothing)))
            cols["sigma"].append(np.broadcast_to(np.asarray(ct.sigma, dtype=float), (n, 3)).T)
            L = np.asarray(ct.graph.laplacian, dtype=float)
            nz |= L != 0.0
            cols["lap"].append(L)
            cols["pin"].append(np.asarray(ct.graph.pinning, dtype=float))
            cols["beta"].append(np.zeros(n))
            cols["alpha"].append(np.zeros(n))
        else:
            for name in ("xi1", "xi2", "sm"):
                cols[name].append(np.asarray(0.0))
            cols["sigma"].append(np.zeros((3, n)))
            cols["lap"].append(np.zeros((n, n)))
            cols["pin"].append(np.zeros(n))
            cols["beta"].append(np.broadcast_to(np.asarray(ct.beta, dtype=float), (n,)))
            cols["alpha"].append(np.broadcast_to(np.asarray(ct.alpha, dtype=float), (n,)))
        cols["bsc"].append(np.asarray(_unc(ct.bound)[0]))
        unc = p.plant.uncertainty
        cols["usc"].append(np.asarray(_unc(unc)[1]))
        cols["fe"].append(np.asarray(1.0 if unc.frame == "earth_acceleration" else 0.0))
        fc, fp = ct.fleet, p.plant.fleet
        cols["Mc"].append(_mass5(fc.M))
        cols["Dc"].append(fc.D.reshape(n, 9).T)
        cols["qc"].append(fc.quadratic.T)
        cols["Mp"].append(_mass5(fp.M))
        cols["Mpi"].append(_mass5(fp.M_inv))
        cols["Dp"].append(fp.D.reshape(n, 9).T)
        cols["qp"].append(fp.quadratic.T)
        if fc is not fp and not (
            np.array_equal(fc.M, fp.M) and np.array_equal(fc.D, fp.D) and np.array_equal(fc.quadratic, fp.quadratic)
        ):
            same = 0
    arrs = {name: _lanes(rows, n_chunks, width) for name, rows in cols.items()}
    rixs = _lanes([np.asarray(r) for r in rix], n_chunks, width).astype(np.int64)
    nzm = np.ascontiguousarray(nz.astype(np.int64))
    n_rec = fast._n_records(n_steps, record_every)
    rshape = (n_chunks, width, n_rec, n, 3)
    r_eta, r_nu, r_tau, r_z1d, r_z1dd, r_u = (np.empty(rshape) for _ in range(6))
    r_t = np.empty((n_chunks, width, n_rec))
    r_lead = np.empty((n_chunks, width, n_rec, 3))
    out_rec = np.zeros((n_chunks, width), dtype=np.int64)
    out_div = np.full((n_chunks, width), -1, dtype=np.int64)
    timings["prepare"] += time.perf_counter() - t_prep

    t_k = time.perf_counter()
    kernel(
        arrs["X0"], rixs, P, V, A, LP, LV, LA, times, h, int(record_every), float(threshold), int(ctrl), int(second),
        int(vec), arrs["lam1"], arrs["lam2"], arrs["eps2"], arrs["xi1"], arrs["xi2"], arrs["sm"], arrs["sigma"],
        arrs["beta"], arrs["alpha"], arrs["lap"], nzm, arrs["pin"], arrs["bsc"], arrs["usc"], arrs["fe"], arrs["Mc"],
        arrs["Dc"], arrs["qc"], arrs["Mp"], arrs["Mpi"], arrs["Dp"], arrs["qp"], int(same),
        r_eta, r_nu, r_tau, r_z1d, r_z1dd, r_u, r_t, r_lead, out_rec, out_div,
    )  # fmt: skip
    timings["kernel"] += time.perf_counter() - t_k

    t_r = time.perf_counter()
    flat = [a.reshape(n_chunks * width, *a.shape[2:]) for a in (r_eta, r_nu, r_tau, r_z1d, r_z1dd, r_u, r_t, r_lead)]
    f_rec, f_div = out_rec.reshape(-1), out_div.reshape(-1)
    meta: dict[str, object] = {"integrator": integ.name, "dt": integ.dt, "record_every": record_every}
    for b, k in enumerate(idx):
        p = problems[k]
        m = int(f_rec[b])
        status, t_div, message = "ok", None, ""
        if f_div[b] >= 0:
            status = "diverged"
            t_div = float(times[f_div[b] + 1])
            message = (
                f"state left |x| < {threshold:g} (or became NaN) at t = {t_div:.3f} s; "
                "the closed loop is unstable for these gains/faults, or dt is too large"
            )
        tau = flat[2][b, :m]
        results[k] = Result(
            scheme=str(p.controller.scheme),
            t=flat[6][b, :m],
            eta=flat[0][b, :m],
            nu=flat[1][b, :m],
            tau=tau,
            tau_applied=tau.copy(),
            z1d=flat[3][b, :m],
            z1d_dot=flat[4][b, :m],
            u=flat[5][b, :m],
            leader=flat[7][b, :m],
            sigma=np.asarray(p.sigma, dtype=float),
            status=status,  # type: ignore[arg-type]
            t_diverged=t_div,
            message=message,
            metadata={**p.metadata, **meta},
        )
    timings["results"] += time.perf_counter() - t_r
    return True
