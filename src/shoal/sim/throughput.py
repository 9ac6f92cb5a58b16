"""The SIMD engine: healthy DSC fleets with the batch (or the agents) in vector lanes.

:func:`simulate_many` runs B problems of the same structure (agents, steps,
start time, scheme options) in *one* compiled time loop whose state is a
structure of arrays ``[component, agent, lane]``: the innermost loop of every
formula runs over lanes and LLVM vectorises it (AVX2/AVX-512).  Two layouts
(:class:`_Layout`): ``"lanes"`` puts one problem in each lane (groups of at
least :data:`MIN_BATCH`; the graph coupling runs along the agent axis, one CSR
pattern for the group, so cost is linear in the edges), ``"slots"`` puts every
agent of a problem in a lane of its own (single runs and small groups; coupling
by an edge list between lanes).  Per agent and RK stage the kernel makes three
fused lane loops plus one per graph neighbour; ``sin``/``cos`` are an inlined
polynomial (Cody-Waite reduction by pi/2, cephes minimax coefficients, ~1 ulp),
because calls into libm cannot be vectorised; the kernel is compiled with
numba's ``noalias`` flag so that no runtime alias checks are needed;
``prange`` hands chunks of lanes (:data:`CHUNK`) to numba's threads.

Supported (:func:`supports_many`): :class:`~shoal.control.schemes.ConsensusDSC`
(``scheme`` ``"semi_desired"`` or ``"centralized"``, ``second_derivative``
``"analytic"`` or ``"zero"``, ``norm`` ``"vector"`` or ``"component"``, any
``initial``), :class:`~shoal.control.schemes.DecentralizedDSC`;
:class:`~shoal.vehicles.uncertainty.NoUncertainty` /
:class:`~shoal.vehicles.uncertainty.ThesisUncertainty` (both frames) as the
plant uncertainty and as the controller's bound; linear and quadratic
damping; any graph and fleet size; the classical ``rk4`` tableau.  No actuator
stage, faults or fault-tolerant wrappers (those run in :mod:`shoal.sim.fast`).
Every per-problem parameter may differ across the batch (gains, models,
graphs, offsets, uncertainty scales and frames).

Accuracy.  The kernel is compiled with the fast-math flags ``contract``
(FMA), ``arcp``, ``nsz`` and ``afn`` -- not ``fastmath=True``: ``nnan``/``ninf``
would let LLVM delete the NaN test of the divergence check, and ``reassoc``
would fold the three-part range reduction of the polynomial ``sin``/``cos``.
Results agree with ``simulate(p, engine="numpy")`` to about 1e-12 relative on
100 s runs (tested to rtol = atol = 1e-9 in ``tests/test_throughput.py``); they
are not bit-identical to it, but they are the same to the bit whatever the
layout, chunking or thread count.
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

__all__ = ["CHUNK", "MIN_BATCH", "simulate_many", "supported_indices", "supports_many", "unsupported_reason_many"]

#: Smallest group laid out one problem per lane (``"lanes"``); smaller groups, single runs
#: included, put every agent in a lane of its own (``"slots"``) so the SIMD lanes stay full.
MIN_BATCH = 8
#: Lanes per chunk handed to one thread in the ``"lanes"`` layout (a multiple of 8; 32-64 measured
#: best here: the chunk's state and parameters stay in L1/L2).
CHUNK = 32
#: Lanes of a ``"slots"`` chunk are rounded up to a multiple of this (spare lanes hold shadows).
SLOT_ROUND = 8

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


def _problem_reason(p: FleetProblem, memo: dict[int, bool] | None = None) -> str | None:
    """Why the kernel cannot run problem ``p`` (None: it can); ``memo`` caches fleet checks by object."""
    ctrl = p.controller
    n = p.plant.fleet.n_agents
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
    memo = {} if memo is None else memo
    for fl in (ctrl.fleet, p.plant.fleet):
        if id(fl) not in memo:
            memo[id(fl)] = _fleet_ok(fl, n)
    if not (memo[id(ctrl.fleet)] and memo[id(p.plant.fleet)]):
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
    memo: dict[int, bool] = {}
    for k, p in enumerate(problems):
        why = _problem_reason(p, memo)
        if why is not None:
            return f"problem {k}: {why}"
    return None


def supported_indices(problems: Sequence[FleetProblem], integrator: Integrator | None = None) -> list[int]:
    """Indices of the problems :func:`simulate_many` can run (all with ``integrator``)."""
    if unsupported_reason_many([], integrator) is not None:
        return []
    memo: dict[int, bool] = {}
    out = []
    for k, p in enumerate(problems):
        try:
            if _problem_reason(p, memo) is None:
                out.append(k)
        except (AttributeError, TypeError, ValueError):
            continue
    return out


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


def _k_cd(M: Any, D: Any, q: Any, n0: Any, n1: Any, n2: Any, i: Any, b: Any) -> Any:
    """C(nu) nu and D(nu) nu (linear + quadratic damping) of agent i, lane b; xz-symmetric M."""
    ca = M[1, i, b] * n1 + M[2, i, b] * n2
    cb = M[0, i, b] * n0
    au, av, ar = abs(n0), abs(n1), abs(n2)
    f0 = D[0, i, b] * n0 + D[1, i, b] * n1 + D[2, i, b] * n2
    f1 = D[3, i, b] * n0 + D[4, i, b] * n1 + D[5, i, b] * n2
    f2 = D[6, i, b] * n0 + D[7, i, b] * n1 + D[8, i, b] * n2
    f0 -= q[0, i, b] * au * n0
    f1 -= (q[1, i, b] * av + q[2, i, b] * ar) * n1 + (q[3, i, b] * av + q[4, i, b] * ar) * n2
    f2 -= (q[5, i, b] * av + q[6, i, b] * ar) * n1 + (q[7, i, b] * av + q[8, i, b] * ar) * n2
    return -ca * n2, cb * n2, ca * n0 - cb * n1, f0, f1, f2


def _k_dsc(
    Xi: Any, z1: Any, zd: Any, zdd: Any, lam1: Any, lam2: Any, Mc: Any, Dc: Any, qc: Any, bsc: Any, ie2: Any,
    i: Any, b: Any,
) -> Any:  # fmt: skip
    """DSC law (dsc_law) of agent i, lane b: tau, u, sin psi, cos psi, C nu, D nu of the controller's model."""
    psi = Xi[2, i, b]
    sn, cs = _k_sincos(psi)
    n0, n1, n2 = Xi[3, i, b], Xi[4, i, b], Xi[5, i, b]
    zz0 = cs * n0 - sn * n1
    zz1 = sn * n0 + cs * n1
    rho = bsc * abs(psi)
    rr = rho * rho
    s1 = Xi[0, i, b] - z1[0, i, b]
    s2 = zz0 - (zd[0, i, b] - lam1[0, i, b] * s1)
    u0 = (zdd[0, i, b] - lam1[0, i, b] * (zz0 - zd[0, i, b])) - lam2[0, i, b] * s2 - s2 * rr * ie2
    s1 = Xi[1, i, b] - z1[1, i, b]
    s2 = zz1 - (zd[1, i, b] - lam1[1, i, b] * s1)
    u1 = (zdd[1, i, b] - lam1[1, i, b] * (zz1 - zd[1, i, b])) - lam2[1, i, b] * s2 - s2 * rr * ie2
    s1 = psi - z1[2, i, b]
    s2 = n2 - (zd[2, i, b] - lam1[2, i, b] * s1)
    u2 = (zdd[2, i, b] - lam1[2, i, b] * (n2 - zd[2, i, b])) - lam2[2, i, b] * s2
    ab0 = (cs * u0 + sn * u1) + n2 * n1
    ab1 = (-sn * u0 + cs * u1) - n2 * n0
    k0, k1, k2, f0, f1, f2 = _k_cd(Mc, Dc, qc, n0, n1, n2, i, b)
    t0 = Mc[0, i, b] * ab0 + k0 + f0
    t1 = (Mc[1, i, b] * ab1 + Mc[2, i, b] * u2) + k1 + f1
    t2 = (Mc[3, i, b] * ab1 + Mc[4, i, b] * u2) + k2 + f2
    return t0, t1, t2, u0, u1, u2, sn, cs, k0, k1, k2, f0, f1, f2


def _k_laplacian_add(acc: Any, x: Any, ptr: Any, nbr: Any, lapv: Any, eidx: Any, ewt: Any, n: Any, W: Any) -> None:
    """acc += L x for every agent and lane: along the agent axis (CSR ``ptr``/``nbr``, weights
    ``lapv[edge, lane]``; lanes layout) and between lanes (ELL ``eidx``/``ewt``; slots layout)."""
    for i in range(n):
        for q in range(ptr[i], ptr[i + 1]):
            j = nbr[q]
            for b in range(W):
                lw = lapv[q, b]
                acc[0, i, b] += lw * x[0, j, b]
                acc[1, i, b] += lw * x[1, j, b]
                acc[2, i, b] += lw * x[2, j, b]
    for q in range(eidx.shape[0]):  # slot layout: lane b's q-th neighbour is lane eidx[q, b]
        for b in range(W):
            j, lw = eidx[q, b], ewt[q, b]
            acc[0, 0, b] += lw * x[0, 0, j]
            acc[1, 0, b] += lw * x[1, 0, j]
            acc[2, 0, b] += lw * x[2, 0, j]


def _k_chunk(
    X: Any, Xi: Any, Xn: Any, z1: Any, e: Any, w: Any, ed: Any, zd: Any, zdd: Any, nd: Any, lp: Any, lv: Any, la: Any,
    bad: Any, badp: Any, alive: Any, pid: Any, eidx: Any, ewt: Any, cmap: Any, rix: Any, P: Any, V: Any,
    A: Any, LP: Any, LV: Any, LA: Any, times: Any, h: Any, rec_every: Any, thr: Any,
    ctrl: Any, second: Any, vec: Any, lam1: Any, lam2: Any, ie2: Any, xi1: Any, xi2: Any, sm: Any, sigma: Any,
    beta: Any, alpha: Any, ptr: Any, nbr: Any, lapv: Any, pin: Any, bsc: Any, usc: Any, fe: Any, Mc: Any, Dc: Any,
    qc: Any, Mp: Any, Mpi: Any, Dp: Any, qp: Any, same: Any,
    r_eta: Any, r_nu: Any, r_tau: Any, r_z1d: Any, r_z1dd: Any, r_u: Any, r_t: Any, r_lead: Any, out_rec: Any, out_div: Any,
) -> None:  # fmt: skip
    """The whole rk4 time loop of one chunk of W lanes; arrays ``[component, agent, lane]``.

    Every formula is one loop over the lanes; per agent and stage there are
    three fused loops plus one per graph neighbour (CSR pattern ``ptr``/``nbr``
    shared by the chunk, weights ``lapv[edge, lane]``).
    """
    nx, n, W = X.shape
    n_steps = P.shape[1]
    hb0, hb1 = h / 6.0, h / 3.0
    n_alive = W
    rec = 0
    for k in range(-1, n_steps):
        for st in range(5):
            if st < 4:
                if k < 0:
                    continue
                cs_ = cmap[st]
                for b in range(W):
                    r = rix[b]
                    lp[0, b], lp[1, b], lp[2, b] = P[r, k, cs_, 0], P[r, k, cs_, 1], P[r, k, cs_, 2]
                    lv[0, b], lv[1, b], lv[2, b] = V[r, k, cs_, 0], V[r, k, cs_, 1], V[r, k, cs_, 2]
                    la[0, b], la[1, b], la[2, b] = A[r, k, cs_, 0], A[r, k, cs_, 1], A[r, k, cs_, 2]
                hb = hb0 if (st == 0 or st == 3) else hb1
                ha = h if st == 2 else 0.5 * h
            else:
                if k >= 0:  # end of the step: X <- Xn, divergence check
                    for m in range(nx):
                        for i in range(n):
                            for b in range(W):
                                v = Xn[m, i, b]
                                X[m, i, b] = v
                                Xi[m, i, b] = v
                                bad[b] = bad[b] | (0 if abs(v) < thr else 1)
                    for b in range(W):  # the lanes of one problem (slot layout) diverge together
                        badp[b] = 0
                    for b in range(W):
                        badp[pid[b]] |= bad[b]
                    for b in range(W):
                        bad[b] = badp[pid[b]]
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
                                    Xn[m, i, b] = 0.0
                    if n_alive == 0:
                        return
                    if (k + 1) % rec_every != 0:
                        break
                for b in range(W):
                    r = rix[b]
                    lp[0, b], lp[1, b], lp[2, b] = LP[r, k + 1, 0], LP[r, k + 1, 1], LP[r, k + 1, 2]
                    lv[0, b], lv[1, b], lv[2, b] = LV[r, k + 1, 0], LV[r, k + 1, 1], LV[r, k + 1, 2]
                    la[0, b], la[1, b], la[2, b] = LA[r, k + 1, 0], LA[r, k + 1, 1], LA[r, k + 1, 2]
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
            else:  # consensus generator (3.2.6): e_i = sum_j L_ij w_j + p_i (w_i - leader)
                for i in range(n):
                    for b in range(W):
                        v0, v1, v2 = Xi[6, i, b], Xi[7, i, b], Xi[8, i, b]
                        z1[0, i, b], z1[1, i, b], z1[2, i, b] = v0, v1, v2
                        w0, w1, w2 = v0 - sigma[0, i, b], v1 - sigma[1, i, b], v2 - sigma[2, i, b]
                        w[0, i, b], w[1, i, b], w[2, i, b] = w0, w1, w2
                        pi = pin[i, b]
                        e[0, i, b] = pi * (w0 - lp[0, b])
                        e[1, i, b] = pi * (w1 - lp[1, b])
                        e[2, i, b] = pi * (w2 - lp[2, b])
                _k_laplacian_add(e, w, ptr, nbr, lapv, eidx, ewt, n, W)
                for i in range(n):
                    if vec:
                        for b in range(W):
                            e0, e1, e2 = e[0, i, b], e[1, i, b], e[2, i, b]
                            nrm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                            iden = 1.0 / (nrm + sm[b])
                            nd[0, i, b] = iden
                            nd[1, i, b] = 1.0 / (nrm if nrm > 0.0 else 1.0)
                            zd[0, i, b] = -xi1[b] * e0 - xi2[b] * (e0 * iden)
                            zd[1, i, b] = -xi1[b] * e1 - xi2[b] * (e1 * iden)
                            zd[2, i, b] = -xi1[b] * e2 - xi2[b] * (e2 * iden)
                    else:
                        for b in range(W):
                            e0, e1, e2 = e[0, i, b], e[1, i, b], e[2, i, b]
                            zd[0, i, b] = -xi1[b] * e0 - xi2[b] * (e0 / (abs(e0) + sm[b]))
                            zd[1, i, b] = -xi1[b] * e1 - xi2[b] * (e1 / (abs(e1) + sm[b]))
                            zd[2, i, b] = -xi1[b] * e2 - xi2[b] * (e2 / (abs(e2) + sm[b]))
                if second == 0:  # analytic z1d_ddot from e_dot = disagreement of zd with the leader velocity
                    for i in range(n):
                        for b in range(W):
                            pi = pin[i, b]
                            ed[0, i, b] = pi * (zd[0, i, b] - lv[0, b])
                            ed[1, i, b] = pi * (zd[1, i, b] - lv[1, b])
                            ed[2, i, b] = pi * (zd[2, i, b] - lv[2, b])
                    _k_laplacian_add(ed, zd, ptr, nbr, lapv, eidx, ewt, n, W)
                    for i in range(n):
                        if vec:
                            for b in range(W):
                                e0, e1, e2 = e[0, i, b], e[1, i, b], e[2, i, b]
                                d0, d1, d2 = ed[0, i, b], ed[1, i, b], ed[2, i, b]
                                iden = nd[0, i, b]
                                qq = (e0 * d0 + e1 * d1 + e2 * d2) * nd[1, i, b] * (iden * iden)
                                zdd[0, i, b] = -xi1[b] * d0 - xi2[b] * (d0 * iden - e0 * qq)
                                zdd[1, i, b] = -xi1[b] * d1 - xi2[b] * (d1 * iden - e1 * qq)
                                zdd[2, i, b] = -xi1[b] * d2 - xi2[b] * (d2 * iden - e2 * qq)
                        else:
                            for b in range(W):
                                s = sm[b]
                                a0, a1, a2 = abs(e[0, i, b]) + s, abs(e[1, i, b]) + s, abs(e[2, i, b]) + s
                                d0, d1, d2 = ed[0, i, b], ed[1, i, b], ed[2, i, b]
                                zdd[0, i, b] = -xi1[b] * d0 - xi2[b] * (d0 * s / (a0 * a0))
                                zdd[1, i, b] = -xi1[b] * d1 - xi2[b] * (d1 * s / (a1 * a1))
                                zdd[2, i, b] = -xi1[b] * d2 - xi2[b] * (d2 * s / (a2 * a2))
            # ---------------- DSC law, plant and rk4 stage sums: one fused lane loop per agent
            for i in range(n):
                if st == 4:  # record (dead lanes too: their records past out_rec are never read)
                    for b in range(W):
                        t0, t1, t2, u0, u1, u2, sn, cs, k0, k1, k2, f0, f1, f2 = _k_dsc(
                            Xi, z1, zd, zdd, lam1, lam2, Mc, Dc, qc, bsc[b], ie2[b], i, b
                        )
                        r_tau[rec, i, 0, b], r_tau[rec, i, 1, b], r_tau[rec, i, 2, b] = t0, t1, t2
                        r_u[rec, i, 0, b], r_u[rec, i, 1, b], r_u[rec, i, 2, b] = u0, u1, u2
                        r_eta[rec, i, 0, b], r_eta[rec, i, 1, b], r_eta[rec, i, 2, b] = Xi[0, i, b], Xi[1, i, b], Xi[2, i, b]
                        r_nu[rec, i, 0, b], r_nu[rec, i, 1, b], r_nu[rec, i, 2, b] = Xi[3, i, b], Xi[4, i, b], Xi[5, i, b]
                        r_z1d[rec, i, 0, b], r_z1d[rec, i, 1, b], r_z1d[rec, i, 2, b] = z1[0, i, b], z1[1, i, b], z1[2, i, b]
                        r_z1dd[rec, i, 0, b], r_z1dd[rec, i, 1, b], r_z1dd[rec, i, 2, b] = zd[0, i, b], zd[1, i, b], zd[2, i, b]
                    continue
                for b in range(W):
                    t0, t1, t2, u0, u1, u2, sn, cs, k0, k1, k2, f0, f1, f2 = _k_dsc(
                        Xi, z1, zd, zdd, lam1, lam2, Mc, Dc, qc, bsc[b], ie2[b], i, b
                    )
                    psi = Xi[2, i, b]
                    n0, n1, n2 = Xi[3, i, b], Xi[4, i, b], Xi[5, i, b]
                    if same == 0:  # C(nu) nu, D(nu) nu of the true model (else the controller's are reused)
                        k0, k1, k2, f0, f1, f2 = _k_cd(Mp, Dp, qp, n0, n1, n2, i, b)
                    g0 = t0 - k0 - f0
                    g1 = t1 - k1 - f1
                    g2 = t2 - k2 - f2
                    a0 = Mpi[0, i, b] * g0
                    a1 = Mpi[1, i, b] * g1 + Mpi[2, i, b] * g2
                    a2 = Mpi[3, i, b] * g1 + Mpi[4, i, b] * g2
                    us = usc[b] * psi
                    _, cq = _k_sincos(psi * psi)
                    d0 = us * sn
                    d1 = us * cq
                    fb = fe[b]
                    x0 = cs * n0 - sn * n1
                    x1 = sn * n0 + cs * n1
                    x3 = a0 + fb * (cs * d0 + sn * d1) - (1.0 - fb) * (Mpi[0, i, b] * d0)
                    x4 = a1 + fb * (-sn * d0 + cs * d1) - (1.0 - fb) * (Mpi[1, i, b] * d1)
                    x5 = a2 - (1.0 - fb) * (Mpi[3, i, b] * d1)
                    # rk4 stage sums: Xn += hb * Xdot, next stage input Xi = X + ha * Xdot
                    Xn[0, i, b] += hb * x0
                    Xn[1, i, b] += hb * x1
                    Xn[2, i, b] += hb * n2
                    Xn[3, i, b] += hb * x3
                    Xn[4, i, b] += hb * x4
                    Xn[5, i, b] += hb * x5
                    Xi[0, i, b] = X[0, i, b] + ha * x0
                    Xi[1, i, b] = X[1, i, b] + ha * x1
                    Xi[2, i, b] = X[2, i, b] + ha * n2
                    Xi[3, i, b] = X[3, i, b] + ha * x3
                    Xi[4, i, b] = X[4, i, b] + ha * x4
                    Xi[5, i, b] = X[5, i, b] + ha * x5
                if ctrl != 0:
                    for b in range(W):
                        v0, v1, v2 = zd[0, i, b], zd[1, i, b], zd[2, i, b]
                        Xn[6, i, b] += hb * v0
                        Xn[7, i, b] += hb * v1
                        Xn[8, i, b] += hb * v2
                        Xi[6, i, b] = X[6, i, b] + ha * v0
                        Xi[7, i, b] = X[7, i, b] + ha * v1
                        Xi[8, i, b] = X[8, i, b] + ha * v2
            if st == 4:
                tk = times[k + 1]
                for b in range(W):
                    r_t[rec, b] = tk
                    r_lead[rec, 0, b], r_lead[rec, 1, b], r_lead[rec, 2, b] = lp[0, b], lp[1, b], lp[2, b]
                rec += 1
    for b in range(W):
        if alive[b] != 0:
            out_rec[b] = rec


def _k_many(
    X0: Any, pid: Any, eidx: Any, ewt: Any, cmap: Any, rix: Any, P: Any, V: Any, A: Any, LP: Any, LV: Any,
    LA: Any, times: Any, h: Any, rec_every: Any, thr: Any, ctrl: Any, second: Any, vec: Any, lam1: Any, lam2: Any,
    ie2: Any, xi1: Any, xi2: Any, sm: Any, sigma: Any, beta: Any, alpha: Any, ptr: Any, nbr: Any, lapv: Any, pin: Any,
    bsc: Any, usc: Any, fe: Any, Mc: Any, Dc: Any, qc: Any, Mp: Any, Mpi: Any, Dp: Any, qp: Any, same: Any,
    r_eta: Any, r_nu: Any, r_tau: Any, r_z1d: Any, r_z1dd: Any, r_u: Any, r_t: Any, r_lead: Any, out_rec: Any, out_div: Any,
) -> None:  # fmt: skip
    """Every chunk (leading axis of the per-lane arrays) in parallel: one ``_k_chunk`` call each.

    The work arrays are allocated here and passed in, so that ``_k_chunk`` (compiled with
    ``noalias`` arguments) needs no runtime alias checks in its lane loops.
    """
    for c in prange(X0.shape[0]):
        _, n, W = X0[c].shape
        _k_chunk(
            X0[c].copy(), X0[c].copy(), X0[c].copy(), np.zeros((3, n, W)), np.zeros((3, n, W)), np.zeros((3, n, W)),
            np.zeros((3, n, W)), np.zeros((3, n, W)), np.zeros((3, n, W)), np.zeros((2, n, W)), np.zeros((3, W)),
            np.zeros((3, W)), np.zeros((3, W)), np.zeros(W, dtype=np.int64), np.zeros(W, dtype=np.int64),
            np.ones(W, dtype=np.int64), pid[c], eidx[c], ewt[c], cmap, rix[c], P, V, A, LP, LV, LA, times, h,
            rec_every, thr, ctrl, second, vec, lam1[c], lam2[c], ie2[c], xi1[c], xi2[c], sm[c], sigma[c], beta[c],
            alpha[c], ptr, nbr, lapv[c], pin[c], bsc[c], usc[c], fe[c], Mc[c], Dc[c], qc[c], Mp[c], Mpi[c], Dp[c], qp[c],
            same, r_eta[c], r_nu[c], r_tau[c], r_z1d[c], r_z1dd[c], r_u[c], r_t[c], r_lead[c], out_rec[c],
            out_div[c],
        )  # fmt: skip


prange = range  # replaced by numba.prange when the kernel is built


def _compile_noalias(dispatcher: Any) -> bool:
    """Compile ``dispatcher`` with numba's ``noalias`` flag: every array argument is marked ``noalias``.

    numba has the flag (``Flags.noalias``) but no public option for it; the dispatcher's
    flag hook is used instead.  ``_k_many`` passes each chunk's own work and output arrays
    and only reads the shared ones, so the promise holds, and LLVM vectorises the lane loops
    without runtime alias checks (which otherwise cost more than the loop at small chunks).
    Returns False (slower code, same results) where the hook does not exist.
    """
    compiler = getattr(dispatcher, "_compiler", None)
    base = getattr(compiler, "_customize_flags", None)
    if base is None:
        return False

    def customize(flags: Any) -> Any:
        flags = base(flags)
        flags.noalias = True
        return flags

    compiler._customize_flags = customize  # type: ignore[union-attr]
    return True


def _build() -> Callable[..., Any]:
    """Compile (or load from numba's disk cache) the parallel kernel; imports numba lazily."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    import numba

    flags = set(_FLAGS)
    g = globals()
    for name in ("_k_sincos", "_k_cd", "_k_dsc", "_k_laplacian_add"):
        g[name] = numba.njit(cache=True, error_model="numpy", fastmath=flags, inline="always")(g[name])
    chunk = numba.njit(cache=True, error_model="numpy", fastmath=flags)(g["_k_chunk"])
    _compile_noalias(chunk)
    g["_k_chunk"] = chunk
    g["prange"] = numba.prange
    _KERNEL = numba.njit(cache=True, error_model="numpy", fastmath=flags, parallel=True)(g["_k_many"])
    return _KERNEL


# ---------------------------------------------------------------- driver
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
    check: bool = True,
) -> list[Result] | None:
    """Run ``problems`` in the SIMD kernel; ``None`` if any of them is not supported.

    Parameters are those of :func:`shoal.sim.batch.simulate_batch`.  Problems are
    grouped by (agents, steps, start time, scheme options), one kernel call per
    group; results come back in input order.  A group of at least
    :data:`MIN_BATCH` problems runs one problem per lane, a smaller one (a single
    run included) one agent per lane (:class:`_Layout`); the numbers are the same
    either way.  ``chunk`` is the number of lanes per thread task (default
    :data:`CHUNK` for the lanes layout, all of a thread's share of the group for
    the slots layout; reduced so small groups still give every thread work);
    ``stats`` gets wall times ``prepare``, ``kernel`` (including the first
    compilation or cache load) and ``results``.  ``check=False`` skips the support
    check for callers that made it (:func:`supported_indices`).
    """
    from shoal.errors import SimulationError

    integ = integrator if integrator is not None else _RK4
    if record_every < 1:
        raise SimulationError(f"record_every must be >= 1, got {record_every}")
    if not problems or (check and not supports_many(problems, integ)):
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


#: Per-problem kernel inputs whose last axis is the agent; the others are one number per problem.
_PER_AGENT = ("X0", "lam1", "lam2", "sigma", "beta", "alpha", "pin", "Mc", "Dc", "qc", "Mp", "Mpi", "Dp", "qp")
_PER_PROBLEM = ("ie2", "xi1", "xi2", "sm", "bsc", "usc", "fe")


def _columns(p: FleetProblem, n: int, n_xc: int, lp0: FloatArray, lv0: FloatArray) -> dict[str, FloatArray] | None:
    """The kernel inputs of one problem (agent axis last), its Laplacian under ``"L"``; None if unsupported."""
    ct = p.controller
    assert isinstance(ct, ConsensusDSC | DecentralizedDSC)
    X0 = fast._initial_state(p, n_xc, lp0, lv0)
    if X0 is None:
        return None
    g = ct.gains
    col: dict[str, FloatArray] = {
        "X0": X0.T,
        "lam1": np.broadcast_to(np.asarray(g.lambda1, dtype=float), (n, 3)).T,
        "lam2": np.broadcast_to(np.asarray(g.lambda2, dtype=float), (n, 3)).T,
        "ie2": np.asarray(1.0 / (2.0 * float(g.epsilon))),
    }
    if isinstance(ct, ConsensusDSC):
        cg = ct.consensus
        col.update(xi1=np.asarray(float(cg.xi1)), xi2=np.asarray(float(cg.xi2)), sm=np.asarray(float(cg.smoothing)))
        col["sigma"] = np.broadcast_to(np.asarray(ct.sigma, dtype=float), (n, 3)).T
        col["L"] = np.asarray(ct.graph.laplacian, dtype=float)
        col["pin"] = np.asarray(ct.graph.pinning, dtype=float)
        col["beta"] = col["alpha"] = np.zeros(n)
    else:
        col.update(xi1=np.asarray(0.0), xi2=np.asarray(0.0), sm=np.asarray(0.0), sigma=np.zeros((3, n)))
        col.update(L=np.zeros((n, n)), pin=np.zeros(n))
        col["beta"] = np.broadcast_to(np.asarray(ct.beta, dtype=float), (n,))
        col["alpha"] = np.broadcast_to(np.asarray(ct.alpha, dtype=float), (n,))
    col["bsc"] = np.asarray(_unc(ct.bound)[0])
    unc = p.plant.uncertainty
    col["usc"] = np.asarray(_unc(unc)[1])
    col["fe"] = np.asarray(1.0 if unc.frame == "earth_acceleration" else 0.0)
    fc, fp = ct.fleet, p.plant.fleet
    col.update(Mc=_mass5(fc.M), Dc=fc.D.reshape(n, 9).T, qc=fc.quadratic.T)
    col.update(Mp=_mass5(fp.M), Mpi=_mass5(fp.M_inv), Dp=fp.D.reshape(n, 9).T, qp=fp.quadratic.T)
    same = fc is fp or (np.array_equal(fc.M, fp.M) and np.array_equal(fc.D, fp.D) and np.array_equal(fc.quadratic, fp.quadratic))
    col["same"] = np.asarray(1.0 if same else 0.0)
    return col


class _Layout:
    """Where each problem's agents sit in the kernel's ``[component, agent, lane]`` arrays.

    ``"lanes"``: one problem per lane, agents on the agent axis (every formula is a loop
    over problems; graph coupling along the agent axis, one CSR pattern for the group).
    ``"slots"``: every agent of a problem in a lane of its own (agent axis of length 1), so
    that a single problem still fills the SIMD lanes; coupling by an edge list between
    lanes.  Lanes left over in a chunk are *shadows* of the chunk's last agent (same
    parameters, state and neighbours, hence the same trajectory; their output is dropped).
    """

    def __init__(self, cols: list[dict[str, FloatArray]], rix: IntArray, n: int, mode: str, threads: int,
                 chunk: int | None) -> None:  # fmt: skip
        self.mode = mode
        B = len(cols)
        if mode == "lanes":
            width = int(chunk) if chunk is not None else CHUNK
            per_thread = -(-B // max(1, threads))
            width = max(8, min(width, -(-per_thread // 8) * 8))
            groups = [list(range(c, min(B, c + width))) for c in range(0, B, width)]
            self.n_k, slots = n, 1
        else:
            per = max(1, int(chunk) // n) if chunk is not None else -(-B // max(1, threads))
            groups = [list(range(c, min(B, c + per))) for c in range(0, B, per)]
            slots = n
            width = -(-(max(len(g) for g in groups) * n) // SLOT_ROUND) * SLOT_ROUND
            self.n_k = 1
        self.width, self.n_chunks = width, len(groups)
        #: (chunk, first lane) of every problem
        self.where = [(c, j * slots) for c, g in enumerate(groups) for j in range(len(g))]
        self.arrays = {name: self._stack([cols[b][name] for b in range(B)], groups, name in _PER_AGENT, n)
                       for name in _PER_AGENT + _PER_PROBLEM}  # fmt: skip
        self.rix = self._stack([np.asarray(r) for r in rix], groups, False, n).astype(np.int64)
        self._graph([c["L"] for c in cols], groups, n)

    def _stack(self, rows: list[FloatArray], groups: list[list[int]], per_agent: bool, n: int) -> FloatArray:
        """Per-problem rows -> ``[chunk, ..., lane]`` (``[chunk, ..., 1, lane]`` for agent arrays in slots)."""
        W = self.width
        out = []
        for g in groups:
            if self.mode == "lanes":
                arr = np.stack([rows[b] for b in g], axis=-1)
            elif per_agent:
                arr = np.concatenate([rows[b] for b in g], axis=-1)[..., None, :]
            else:
                arr = np.repeat(np.stack([rows[b] for b in g], axis=-1), n, axis=-1)
            pad = W - arr.shape[-1]
            if pad:
                arr = np.concatenate([arr, np.repeat(arr[..., -1:], pad, axis=-1)], axis=-1)
            out.append(arr)
        return np.ascontiguousarray(np.stack(out))

    def _graph(self, laps: list[FloatArray], groups: list[list[int]], n: int) -> None:
        W, nc = self.width, self.n_chunks
        self.pid = np.empty((nc, W), dtype=np.int64)
        if self.mode == "lanes":
            nz = np.zeros((n, n), dtype=bool)
            for L in laps:
                nz |= L != 0.0
            rows_i, cols_j = np.nonzero(nz)  # one pattern (the group's union, CSR) shared by every lane
            ptr = np.zeros(n + 1, dtype=np.int64)
            np.add.at(ptr, rows_i + 1, 1)
            self.ptr, self.nbr = np.cumsum(ptr), np.ascontiguousarray(cols_j, dtype=np.int64)
            self.lapv = self._stack([L[rows_i, cols_j] for L in laps], groups, False, n)
            self.pid[:] = np.arange(W)
            self.eidx = np.zeros((nc, 0, W), dtype=np.int64)
            self.ewt = np.zeros((nc, 0, W))
            return
        self.ptr, self.nbr = np.zeros(2, dtype=np.int64), np.zeros(1, dtype=np.int64)
        self.lapv = np.zeros((nc, 0, W))
        # ELL: lane b's neighbours (its Laplacian row, in column order) in slots q = 0..k_max-1,
        # padded with weight 0 on the lane itself
        rows: list[list[list[tuple[int, float]]]] = []
        for c, g in enumerate(groups):
            lanes: list[list[tuple[int, float]]] = []
            for j, b in enumerate(g):
                L = laps[b]
                for i in range(n):
                    nzj = np.nonzero(L[i])[0]
                    lanes.append([(int(jj) + j * n, float(L[i, jj])) for jj in nzj])
            n_real = len(lanes)
            lanes += [lanes[-1]] * (W - n_real)  # shadows hear what the last agent hears
            self.pid[c] = np.concatenate([np.repeat(np.arange(len(g)), n), np.full(W - n_real, len(g) - 1)])
            rows.append(lanes)
        k_max = max(len(lane) for lanes in rows for lane in lanes)
        self.eidx = np.empty((nc, k_max, W), dtype=np.int64)
        self.ewt = np.zeros((nc, k_max, W))
        self.eidx[:] = np.arange(W)
        for c, lanes in enumerate(rows):
            for b, lane in enumerate(lanes):
                for q, (jj, wt) in enumerate(lane):
                    self.eidx[c, q, b], self.ewt[c, q, b] = jj, wt

    def take(self, arr: FloatArray, b: int, n: int, m: int) -> FloatArray:
        """Problem b's first m records of a ``[chunk, record, agent, 3, lane]`` output as ``(m, n, 3)``."""
        c, off = self.where[b]
        if self.mode == "lanes":
            return np.ascontiguousarray(arr[c, :m, :, :, off])
        # a strided view, not a copy: the records of a single run are ~11 MB at every-step recording
        return arr[c, :m, 0, :, off : off + n].transpose(0, 2, 1)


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
    layout: str | None = None,
) -> bool:
    t_prep = time.perf_counter()
    n, n_steps, t0, ctrl, second, vec = key
    h = float(integ.dt)
    _, _, c, _, _ = fast._tableau(integ)
    times = np.asarray(t0 + h * np.arange(n_steps + 1), dtype=np.float64)
    B = len(idx)

    samples, rix = fast._per_distinct_reference([problems[k] for k in idx], lambda ref: fast._reference_nodes(ref, times, c, h))
    cmap = np.concatenate([samples[0][3], samples[0][3][:1]])  # node of stages 0-3 (4: recording, unused)
    P, V, A, LP, LV, LA = (
        np.ascontiguousarray(samples[0][j][None] if len(samples) == 1 else np.stack([s[j] for s in samples]))
        for j in (0, 1, 2, 4, 5, 6)
    )

    n_xc = 3 if ctrl == 1 else 0
    cols = []
    for b, k in enumerate(idx):
        col = _columns(problems[k], n, n_xc, LP[rix[b], 0], LV[rix[b], 0])
        if col is None:
            return False
        cols.append(col)
    same = int(all(col["same"] for col in cols))
    mode = layout if layout is not None else ("slots" if B < MIN_BATCH else "lanes")
    lay = _Layout(cols, rix, n, mode, _threads(), chunk)
    arrs, nc, W, nk = lay.arrays, lay.n_chunks, lay.width, lay.n_k
    n_rec = fast._n_records(n_steps, record_every)
    rshape = (nc, n_rec, nk, 3, W)
    r_eta, r_nu, r_tau, r_z1d, r_z1dd, r_u = (np.empty(rshape) for _ in range(6))
    r_t = np.empty((nc, n_rec, W))
    r_lead = np.empty((nc, n_rec, 3, W))
    out_rec = np.zeros((nc, W), dtype=np.int64)
    out_div = np.full((nc, W), -1, dtype=np.int64)
    timings["prepare"] += time.perf_counter() - t_prep

    t_k = time.perf_counter()
    kernel(
        arrs["X0"], lay.pid, lay.eidx, lay.ewt, cmap, lay.rix, P, V, A, LP, LV, LA, times, h,
        int(record_every), float(threshold), int(ctrl), int(second), int(vec), arrs["lam1"], arrs["lam2"], arrs["ie2"],
        arrs["xi1"], arrs["xi2"], arrs["sm"], arrs["sigma"], arrs["beta"], arrs["alpha"], lay.ptr, lay.nbr, lay.lapv,
        arrs["pin"], arrs["bsc"], arrs["usc"], arrs["fe"], arrs["Mc"], arrs["Dc"], arrs["qc"], arrs["Mp"], arrs["Mpi"],
        arrs["Dp"], arrs["qp"], same, r_eta, r_nu, r_tau, r_z1d, r_z1dd, r_u, r_t, r_lead, out_rec, out_div,
    )  # fmt: skip
    timings["kernel"] += time.perf_counter() - t_k

    t_r = time.perf_counter()
    meta: dict[str, object] = {"integrator": integ.name, "dt": integ.dt, "record_every": record_every}
    for b, k in enumerate(idx):
        p = problems[k]
        cc, off = lay.where[b]
        m = int(out_rec[cc, off])
        status, t_div, message = "ok", None, ""
        if out_div[cc, off] >= 0:
            status = "diverged"
            t_div = float(times[out_div[cc, off] + 1])
            message = (
                f"state left |x| < {threshold:g} (or became NaN) at t = {t_div:.3f} s; "
                "the closed loop is unstable for these gains/faults, or dt is too large"
            )
        tau = lay.take(r_tau, b, n, m)
        results[k] = Result(
            scheme=str(p.controller.scheme),
            t=r_t[cc, :m, off].copy(),
            eta=lay.take(r_eta, b, n, m),
            nu=lay.take(r_nu, b, n, m),
            tau=tau,
            tau_applied=tau.copy(),
            z1d=lay.take(r_z1d, b, n, m),
            z1d_dot=lay.take(r_z1dd, b, n, m),
            u=lay.take(r_u, b, n, m),
            leader=np.ascontiguousarray(r_lead[cc, :m, :, off]),
            sigma=np.asarray(p.sigma, dtype=float),
            status=status,  # type: ignore[arg-type]
            t_diverged=t_div,
            message=message,
            metadata={**p.metadata, **meta},
        )
    timings["results"] += time.perf_counter() - t_r
    return True
