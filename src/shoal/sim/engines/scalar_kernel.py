"""The scalar kernel: the whole fixed-step time loop in one numba function, with scalar loops.

:func:`_k_run` steps the closed loop (controllers through :func:`_k_control`, fault-tolerant
compensation, actuator stage, plant, the network of
:mod:`~shoal.sim.engines.scalar_network` and the on-board blocks of
:mod:`~shoal.sim.engines.scalar_onboard`) on the records of
:mod:`~shoal.sim.engines.scalar_records`; its Runge-Kutta stage inputs and step (the tableau, data),
work arrays and records are the small functions :func:`_k_stage_input`, :func:`_k_advance`,
:func:`_k_workspace` and :func:`_k_store`, inlined into it.  :func:`_k_batch` runs it on stacked
problems in parallel.  The functions are plain Python until :func:`_build_kernel` compiles them
(:data:`_JITTED`, replaced in this module's namespace by their dispatchers);
:func:`time_loop_source` gives the loop's source to the generated block kernels of
:mod:`~shoal.sim.engines.codegen`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from types import CodeType
from typing import Any

import numpy as np

from shoal.models import consensus, dsc, faults, fossen3, tracking, uncertainty
from shoal.models.compiled import register_models
from shoal.sim.engines import scalar_network, scalar_onboard
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed
from shoal.sim.engines.kernel_tables import (
    _F_ALPHA1,
    _F_ALPHA2,
    _F_BOUND_SCALE,
    _F_DELTA1,
    _F_DELTA2,
    _F_EPS,
    _F_GAMMA,
    _F_SMOOTH,
    _F_UNC_SCALE,
    _F_XI1,
    _F_XI2,
    _FF_EFF,
    _FF_ONSET,
    _FI_ACT,
    _FI_AGENT,
    _FI_KIND,
    _FI_MAX,
    _I_ACT,
    _I_CTRL,
    _I_DAMPCOMP,
    _I_FRAME,
    _I_FTC,
    _I_LIMITS,
    _I_NORM,
    _I_SECOND,
    ACT_EARTH,
    ACT_NONE,
    CTRL_CONSENSUS,
    CTRL_DECENTRALIZED,
    CTRL_MODEL_DEPENDENT,
    FAULT_FLOAT,
    FAULT_LOCK,
    FAULT_LOE,
    FRAME_EARTH_ACCELERATION,
    FTC_NONE,
    FTC_STACKED,
    NORM_VECTOR,
    SECOND_ANALYTIC,
    SECOND_FILTER,
)
from shoal.sim.engines.layout import COL_ETA, COL_NU, COL_PSI, COL_XC, DOF
from shoal.sim.engines.scalar_records import (
    Actuators,
    Graphs,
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

__all__ = ["time_loop_source"]


# Plain Python functions at module level.  ``_build_kernel`` imports numba
# (lazily: importing this module does not) and replaces each of these names
# in the module namespace by its ``numba.njit(cache=True)`` dispatcher, so
# that the kernels call each other compiled and are cached on disk (numba resolves a
# kernel's globals in its own module when it compiles it).  A name imported from here by
# value before the build stays the plain function: other modules reach the kernels as
# ``scalar_kernel._k_run`` (``scalar._k_run`` forwards) or import them after the build
# (the generated block kernels of :mod:`~shoal.sim.engines.codegen`).
# Closures are avoided on purpose: numba cannot cache them.
#
# The arguments are the records of :mod:`~shoal.sim.engines.scalar_records` (named tuples: numba types each by its fields, so
# a run of another size or controller reuses the compiled kernel).  Loops over the DOF
# components run to ``DOF`` (a module global: a compile-time constant for numba); the
# calls of the model functions of :mod:`shoal.models.fossen3`, which take and return the
# components as tuples, and the rotation in yaw (``psi = eta[COL_PSI]``) are written out
# for the 3-DOF model (surge, sway, yaw): they are the vehicle model's, and another
# model needs its own plant functions and kernel anyway.


def _k_disagree(g: Any, slot: Any, vals: Any, l0: Any, l1: Any, l2: Any, out: Any) -> None:
    """out_i = sum_j L_ij x_j + a_i0 (x_i - x_0)  (CommGraph.disagreement); ``g``: :class:`Graphs`.

    Two storages of the Laplacian of graph ``slot``: dense ``lap[slot]``
    (O(N^2) per call), or CSR (``rp.shape[1] > 0``: row pointers ``rp[slot]``,
    column indices ``ci[slot]``, values ``cv[slot]`` of the nonzero entries,
    diagonal included, columns ascending), linear in the number of edges.
    Both add the nonzero products in the same (column) order, so they agree
    to the bit up to the sign of a zero.  The leader's value (l0, l1, l2) and the
    sums are the 3-DOF model's components.
    """
    lap, pin, rp, ci, cv = g
    n = vals.shape[0]
    csr = rp.shape[1] > 0
    for i in range(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        if csr:
            for k in range(rp[slot, i], rp[slot, i + 1]):
                j = ci[slot, k]
                lij = cv[slot, k]
                s0 += lij * vals[j, 0]
                s1 += lij * vals[j, 1]
                s2 += lij * vals[j, 2]
        else:
            for j in range(n):
                lij = lap[slot, i, j]
                s0 += lij * vals[j, 0]
                s1 += lij * vals[j, 1]
                s2 += lij * vals[j, 2]
        p = pin[slot, i]
        out[i, 0] = s0 + p * (vals[i, 0] - l0)
        out[i, 1] = s1 + p * (vals[i, 1] - l1)
        out[i, 2] = s2 + p * (vals[i, 2] - l2)


def _k_take(ex: Any, ich: Any, out: Any) -> None:
    """out = ex[ich]: the disagreement of the controller's channel ``ich`` through the network
    (computed by ``scalar_network._n_exchange`` before the evaluation)."""
    for i in range(out.shape[0]):
        for d in range(DOF):
            out[i, d] = ex[ich, i, d]


def _k_received(g: Any, slot: Any, vals: Any, l0: Any, l1: Any, l2: Any, net: Any, ich: Any, out: Any) -> None:
    """out = what the controller's channel ``ich`` receives: the disagreement of ``vals`` over graph
    ``slot`` of ``g`` with the leader's value (l0, l1, l2) (:func:`_k_disagree`) without a network
    (``net`` None, the other branch pruned at compile time), else the channel's disagreement through the
    network (:func:`_k_take` of ``net[A_EX]``, computed by ``scalar_network._n_exchange``)."""
    if net is None:
        _k_disagree(g, slot, vals, l0, l1, l2, out)
    else:
        _k_take(net[scalar_network.A_EX], ich, out)


def _k_control(Xc: Any, X: Any, t: Any, tn: Any, at_step: Any, lp: Any, lv: Any, la: Any, law: Any, mc: Any, out: Any,
               scr: Any, net: Any) -> None:  # fmt: skip
    """The controllers' evaluation at time ``t``: ControlOutput without S2 into ``out`` (:class:`Outputs`).

    This is the one place where :func:`_k_run` names its controllers: the generated kernel of a
    compiled block (:mod:`shoal.sim.engines.codegen`) runs the same ``_k_run`` source with its own
    ``_k_control`` of this signature (``t`` is the time a block's ``step`` gets; the built-in laws
    are time-invariant).  With a network, every channel is exchanged first (``_n_exchange``); then
    the laws of :mod:`shoal.models`: each agent's inputs gathered (own state, the graph sums of what
    it receives, :func:`_k_received`), the outputs computed and stored by the loops over the agents
    of the functions named below (:data:`_FORCEINLINED`: inlined by LLVM).  The graph sums stay here,
    in the order of the laws: a function that passes the graph and the network on to ``_k_received``
    costs their reference counts.

    ``Xc``: the state the controllers compute from (the on-board view), ``X``: the true state (its
    positions set the links' ranges); ``tn``, ``at_step``: the network's time of this evaluation and
    whether it is a step's first (``NetworkContext.update``); ``lp``, ``lv``, ``la``: the leader
    (DOF,); ``law``: :class:`Laws`; ``mc``: the controller's :class:`Model`; ``scr``:
    :class:`Scratch`.  ``net``: None (the graph's disagreements; numba compiles the None case
    without the network branches) or the arrays of :mod:`shoal.sim.engines.scalar_network`.
    """
    if net is not None:
        scalar_network._n_exchange(Xc, X, tn, at_step, lp, lv, law, net)
    X = Xc  # from here on the laws read the controller's view, never the true state
    ipar, fpar, lam1, lam2, sigma, beta, alpha, g = law
    tau, xcd, z1d, z1dd, u = out
    zdd, w1, w2, w3 = scr.zdd, scr.w1, scr.w2, scr.w3
    ctrl = ipar[_I_CTRL]
    if ctrl == CTRL_MODEL_DEPENDENT:  # ModelDependentTracking (tracking.ren_cao_thrust)
        _k_md_inputs(X, sigma, w1, w2, u)
        _k_received(g, 1, u, lv[0], lv[1], lv[2], net, 0, xcd)
        _k_received(g, 0, w1, lp[0], lp[1], lp[2], net, 1, w3)
        _k_received(g, 2, w2, 0.0, 0.0, 0.0, net, 2, zdd)
        _k_md_thrust(X, lp, lv, ipar, sigma, mc, tau, xcd, z1d, z1dd, u, zdd, w3)
        return
    # ---------------- DSC-based schemes: desired trajectory first
    if ctrl == CTRL_DECENTRALIZED:  # tracking.polar_offset
        _k_polar_desired(lp, lv, la, beta, alpha, z1d, z1dd, zdd)
    elif ctrl == CTRL_CONSENSUS:  # consensus generator (3.2.6)
        _k_consensus_inputs(X, sigma, z1d, w1)
        _k_received(g, 0, w1, lp[0], lp[1], lp[2], net, 0, w2)  # w2 = e
        _k_consensus_rate(ipar, fpar, w2, z1dd)
        second = ipar[_I_SECOND]
        if second == SECOND_ANALYTIC:
            _k_received(g, 0, z1dd, lv[0], lv[1], lv[2], net, 1, w3)  # w3 = e_dot
            _k_consensus_accel(ipar, fpar, w2, w3, z1dd, zdd, xcd)
        elif second == SECOND_FILTER:  # controller states: z1d, then the filtered rate
            _k_consensus_filter(X, fpar, z1dd, zdd, xcd)
        else:
            _k_consensus_flat(z1dd, zdd, xcd)
    else:  # ctrl == CTRL_STATE_CONSENSUS, StateConsensusDSC
        _k_state_inputs(X, sigma, z1d, w1, w3)
        _k_received(g, 0, w1, lp[0], lp[1], lp[2], net, 0, z1dd)
        _k_received(g, 0, w3, lv[0], lv[1], lv[2], net, 1, zdd)
        _k_state_rates(fpar, z1dd, zdd, xcd)
    _k_dsc_law(X, fpar, lam1, lam2, mc, tau, z1d, z1dd, u, zdd)


def _k_md_inputs(X: Any, sigma: Any, w1: Any, w2: Any, u: Any) -> None:
    """ModelDependentTracking's inputs per agent of ``X``: w1 = eta - sigma, w2 = q_dot - vhat (the
    earth-frame velocity less the controller states vhat), u = vhat (scratch until the command)."""
    for i in range(X.shape[0]):
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        qd0, qd1, qd2 = fossen3.to_earth(c, s, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
        for d in range(DOF):
            w1[i, d] = X[i, COL_ETA + d] - sigma[i, d]
        w2[i, 0] = qd0 - X[i, COL_XC]
        w2[i, 1] = qd1 - X[i, COL_XC + 1]
        w2[i, 2] = qd2 - X[i, COL_XC + 2]
        for d in range(DOF):
            u[i, d] = X[i, COL_XC + d]


def _k_md_thrust(X: Any, lp: Any, lv: Any, ipar: Any, sigma: Any, mc: Any, tau: Any, xcd: Any, z1d: Any, z1dd: Any,
                 u: Any, zdd: Any, w3: Any) -> None:  # fmt: skip
    """ModelDependentTracking's outputs (tracking.ren_cao_thrust on the controller's model ``mc``) from the
    graph sums: ``xcd`` (the sum of vhat, negated into vhat_dot), ``w3`` = -tau1, ``zdd`` = -tau2; the
    thrust ``tau``, the command ``u``, the desired trajectory ``z1d`` = leader + sigma and ``z1dd``."""
    dcomp = 1.0 if ipar[_I_DAMPCOMP] != 0 else 0.0
    for i in range(X.shape[0]):
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        p = fossen3.from_tables(mc.M, mc.Minv, mc.D, mc.q, i)
        nu = (X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
        for d in range(DOF):
            xcd[i, d] = -xcd[i, d]
        t12 = (-w3[i, 0] + -zdd[i, 0], -w3[i, 1] + -zdd[i, 1], -w3[i, 2] + -zdd[i, 2])
        vhat = (X[i, COL_XC], X[i, COL_XC + 1], X[i, COL_XC + 2])
        ta = tracking.ren_cao_thrust(p, dcomp, c, s, nu, vhat, (xcd[i, 0], xcd[i, 1], xcd[i, 2]), t12)
        tau[i, 0], tau[i, 1], tau[i, 2] = ta
        u[i, 0], u[i, 1], u[i, 2] = tracking.commanded_acceleration(p, c, s, nu, ta)
        for d in range(DOF):
            z1d[i, d] = lp[d] + sigma[i, d]
            z1dd[i, d] = lv[d]


def _k_polar_desired(lp: Any, lv: Any, la: Any, beta: Any, alpha: Any, z1d: Any, z1dd: Any, zdd: Any) -> None:
    """The decentralized scheme's desired trajectory (tracking.polar_offset from the leader): z1d, its
    rate ``z1dd`` and its second derivative ``zdd`` of every agent (offsets ``beta``, angles ``alpha``)."""
    for i in range(beta.shape[0]):
        th = lp[2] + alpha[i]
        z = tracking.polar_offset(lp[0], lp[1], lp[2], lv[0], lv[1], lv[2], la[0], la[1], la[2],
                                  beta[i], np.cos(th), np.sin(th))  # fmt: skip
        z1d[i, 0], z1d[i, 1], z1d[i, 2] = z[0], z[1], z[2]
        z1dd[i, 0], z1dd[i, 1], z1dd[i, 2] = z[3], z[4], z[5]
        zdd[i, 0], zdd[i, 1], zdd[i, 2] = z[6], z[7], z[8]


def _k_consensus_inputs(X: Any, sigma: Any, z1d: Any, w1: Any) -> None:
    """The consensus generator's inputs: z1d = the controller states of ``X``, w1 = z1d - sigma."""
    for i in range(X.shape[0]):
        for d in range(DOF):
            z1d[i, d] = X[i, COL_XC + d]
            w1[i, d] = z1d[i, d] - sigma[i, d]


def _k_consensus_rate(ipar: Any, fpar: Any, e: Any, z1dd: Any) -> None:
    """The consensus rate z1dd = consensus.desired_rate of the formation disagreement ``e`` (vector norm
    or per component, by ``ipar[_I_NORM]``)."""
    xi1 = fpar[_F_XI1]
    xi2 = fpar[_F_XI2]
    sm = fpar[_F_SMOOTH]
    vec = ipar[_I_NORM] == NORM_VECTOR
    for i in range(e.shape[0]):
        if vec:
            gv, _ = consensus.vector_factors(e[i, 0], e[i, 1], e[i, 2], sm)
            for d in range(DOF):
                z1dd[i, d] = consensus.desired_rate(xi1, xi2, e[i, d], gv)
        else:
            for d in range(DOF):
                z1dd[i, d] = consensus.desired_rate(xi1, xi2, e[i, d], consensus.component_factor(e[i, d], sm))


def _k_consensus_accel(ipar: Any, fpar: Any, e: Any, ed: Any, z1dd: Any, zdd: Any, xcd: Any) -> None:
    """The consensus generator's analytic second derivative ``zdd`` from the disagreement ``e`` and its
    rate ``ed``; the controller states' rates ``xcd`` = z1dd."""
    xi1 = fpar[_F_XI1]
    xi2 = fpar[_F_XI2]
    sm = fpar[_F_SMOOTH]
    vec = ipar[_I_NORM] == NORM_VECTOR
    for i in range(e.shape[0]):
        if vec:
            ei = (e[i, 0], e[i, 1], e[i, 2])
            gv, hh = consensus.vector_factors(ei[0], ei[1], ei[2], sm)
            a = consensus.desired_accel_vector(xi1, xi2, ei, (ed[i, 0], ed[i, 1], ed[i, 2]), gv, hh)
            zdd[i, 0], zdd[i, 1], zdd[i, 2] = a
        else:
            for d in range(DOF):
                gc = consensus.component_factor(e[i, d], sm)
                zdd[i, d] = consensus.desired_accel_component(xi1, xi2, sm, ed[i, d], gc)
        for d in range(DOF):
            xcd[i, d] = z1dd[i, d]


def _k_consensus_filter(X: Any, fpar: Any, z1dd: Any, zdd: Any, xcd: Any) -> None:
    """The consensus generator's second derivative through its first-order filter (the controller states
    of ``X``: z1d, then the filtered rate): ``zdd`` and the states' rates ``xcd``."""
    gam = fpar[_F_GAMMA]
    for i in range(X.shape[0]):
        for d in range(DOF):
            zdd[i, d] = consensus.filter_rate(z1dd[i, d], X[i, COL_XC + DOF + d], gam)
            xcd[i, d] = z1dd[i, d]
            xcd[i, DOF + d] = zdd[i, d]


def _k_consensus_flat(z1dd: Any, zdd: Any, xcd: Any) -> None:
    """The consensus generator without a second derivative: ``zdd`` = 0, the states' rates ``xcd`` = z1dd."""
    for i in range(z1dd.shape[0]):
        for d in range(DOF):
            zdd[i, d] = 0.0
            xcd[i, d] = z1dd[i, d]


def _k_state_inputs(X: Any, sigma: Any, z1d: Any, w1: Any, w3: Any) -> None:
    """StateConsensusDSC's inputs: the earth-frame velocities ``w3`` of ``X``, z1d = its controller states,
    w1 = eta - sigma."""
    for i in range(X.shape[0]):
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        w3[i, 0], w3[i, 1], w3[i, 2] = fossen3.to_earth(c, s, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
        for d in range(DOF):
            z1d[i, d] = X[i, COL_XC + d]
            w1[i, d] = X[i, COL_ETA + d] - sigma[i, d]


def _k_state_rates(fpar: Any, z1dd: Any, zdd: Any, xcd: Any) -> None:
    """StateConsensusDSC's rates (consensus.state_rates) of the graph sums in ``z1dd`` and ``zdd``, in
    place; the controller states' rates ``xcd`` = z1dd."""
    a1 = fpar[_F_ALPHA1]
    a2 = fpar[_F_ALPHA2]
    for i in range(z1dd.shape[0]):
        for d in range(DOF):
            z1dd[i, d] = consensus.state_rates(a1, z1dd[i, d])
            zdd[i, d] = consensus.state_rates(a2, zdd[i, d])
            xcd[i, d] = z1dd[i, d]


def _k_dsc_law(X: Any, fpar: Any, lam1: Any, lam2: Any, mc: Any, tau: Any, z1d: Any, z1dd: Any, u: Any,
               zdd: Any) -> None:  # fmt: skip
    """The DSC law (dsc.dsc_u, dsc.body_command, fossen3.inverse_dynamics on the controller's model ``mc``)
    on the desired trajectory ``z1d``, ``z1dd``, ``zdd``: the command ``u`` and the body thrust ``tau`` of
    every agent of the controller's view ``X``."""
    inv_2eps = 1.0 / (2.0 * fpar[_F_EPS])
    bscale = fpar[_F_BOUND_SCALE]
    for i in range(X.shape[0]):
        psi = X[i, COL_PSI]
        c = np.cos(psi)
        s = np.sin(psi)
        n0, n1, n2 = X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2]
        z2 = fossen3.to_earth(c, s, n0, n1, n2)
        rho = uncertainty.thesis_bound(bscale, psi)
        for d in range(DOF):
            u[i, d] = dsc.dsc_u(
                X[i, COL_ETA + d], z2[d], z1d[i, d], z1dd[i, d], zdd[i, d], lam1[i, d], lam2[i, d], rho[d], inv_2eps
            )
        ab0, ab1, ab2 = dsc.body_command(c, s, n0, n1, n2, u[i, 0], u[i, 1], u[i, 2])
        tau[i, 0], tau[i, 1], tau[i, 2] = fossen3.inverse_dynamics(
            fossen3.from_tables(mc.M, mc.Minv, mc.D, mc.q, i), n0, n1, n2, ab0, ab1, ab2
        )


def _k_sumsq_block(A: Any, start: Any, m: Any) -> Any:
    """sum of A.ravel()[start:start+m] ** 2 for m <= 128, in numpy's pairwise order (see _k_sumsq)."""
    if m < 8:
        res = 0.0
        for j in range(start, start + m):
            v = A[j // DOF, j % DOF]
            res += v * v
        return res
    if m <= 128:
        r0 = r1 = r2 = r3 = r4 = r5 = r6 = r7 = 0.0
        stop = start + m - (m % 8)
        for j in range(start, stop, 8):
            v0 = A[j // DOF, j % DOF]
            v1 = A[(j + 1) // DOF, (j + 1) % DOF]
            v2 = A[(j + 2) // DOF, (j + 2) % DOF]
            v3 = A[(j + 3) // DOF, (j + 3) % DOF]
            v4 = A[(j + 4) // DOF, (j + 4) % DOF]
            v5 = A[(j + 5) // DOF, (j + 5) % DOF]
            v6 = A[(j + 6) // DOF, (j + 6) % DOF]
            v7 = A[(j + 7) // DOF, (j + 7) % DOF]
            if j == start:
                r0, r1, r2, r3 = v0 * v0, v1 * v1, v2 * v2, v3 * v3
                r4, r5, r6, r7 = v4 * v4, v5 * v5, v6 * v6, v7 * v7
            else:
                r0 += v0 * v0
                r1 += v1 * v1
                r2 += v2 * v2
                r3 += v3 * v3
                r4 += v4 * v4
                r5 += v5 * v5
                r6 += v6 * v6
                r7 += v7 * v7
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        for j in range(stop, start + m):
            v = A[j // DOF, j % DOF]
            res += v * v
        return res


def _k_sumsq(A: Any, start: Any, m: Any) -> Any:
    """sum of A.ravel()[start:start+m] ** 2 for a C-contiguous (N, 3) ``A``, in numpy's pairwise order.

    ``np.sum(A * A)`` over the whole array is ``_k_sumsq(A, 0, A.size)``: numpy
    sums blocks of fewer than 8 elements left to right, blocks of up to 128
    with 8 interleaved accumulators, and halves (at multiples of 8) above.
    """
    if m <= 128:
        return _k_sumsq_block(A, start, m)
    # above 128: numpy halves (at multiples of 8) recursively; an explicit stack of
    # (start, length, partial) frames, since numba cannot cache recursive functions
    f_start = np.empty(64, dtype=np.int64)
    f_len = np.empty(64, dtype=np.int64)
    f_part = np.empty(64)
    f_stage = np.zeros(64, dtype=np.int64)
    top = 0
    f_start[0], f_len[0], f_stage[0] = start, m, 0
    result = 0.0
    while top >= 0:
        ln = f_len[top]
        if ln <= 128 or f_stage[top] == 2:
            val = _k_sumsq_block(A, f_start[top], ln) if ln <= 128 else f_part[top]
            top -= 1
            if top < 0:
                result = val
            elif f_stage[top] == 1:  # the first half is done: keep it, descend into the second
                f_part[top] = val
            else:  # the second half is done
                f_part[top] = f_part[top] + val
                f_stage[top] = 2
            continue
        n2 = ln // 2
        n2 -= n2 % 8
        if f_stage[top] == 0:
            f_stage[top] = 1
            nxt_start, nxt_len = f_start[top], n2
        else:
            f_stage[top] = 3
            nxt_start, nxt_len = f_start[top] + n2, ln - n2
        top += 1
        f_start[top], f_len[top], f_stage[top] = nxt_start, nxt_len, 0
    return result


def _k_reported(t: Any, det_at: Any) -> Any:
    """True if the FDI has reported a fault of some agent by time t (the compensation is on)."""
    for i in range(det_at.shape[0]):
        if t >= det_at[i]:
            return True
    return False


def _k_ftc(X: Any, t: Any, ipar: Any, fpar: Any, lam1: Any, fdi: Any, z1d: Any, z1dd: Any, tau: Any, s2: Any) -> None:
    """Add the fault-tolerant compensation tau_C at time t to the body thrust ``tau`` (FaultTolerantDSC).

    ``z1d``, ``z1dd`` are the desired trajectory and its rate the DSC law used (of the
    :class:`Outputs`); S2 is recomputed from them into the scratch ``s2``.  ``ipar``, ``fpar``,
    ``lam1``: those of the :class:`Laws`; ``fdi``: :class:`Reports`.  Only the arrays it reads:
    every array of an argument costs its reference count at each call.
    """
    det_at, vsig = fdi
    mode = ipar[_I_FTC]
    if mode == FTC_NONE:
        return
    n = X.shape[0]
    active = False
    for i in range(n):
        if t >= det_at[i]:
            active = True
    if not active:
        return
    d1 = fpar[_F_DELTA1]
    d2 = fpar[_F_DELTA2]
    for i in range(n):
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        z2 = fossen3.to_earth(c, s, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2])
        for d in range(DOF):
            s2[i, d] = dsc.surface(X[i, COL_ETA + d], z2[d], z1d[i, d], z1dd[i, d], lam1[i, d])
    if mode == FTC_STACKED:  # stacked (centralized) law on the whole fleet
        s_norm = np.sqrt(_k_sumsq(s2, 0, DOF * n))
        t_norm = np.sqrt(_k_sumsq(tau, 0, DOF * n))
        vs = 1.0
        for i in range(n):
            v = vsig[i] if t >= det_at[i] else 1.0
            if i == 0 or v < vs:
                vs = v
        gain = faults.compensation_gain(t_norm, s_norm, vs, d1, d2)
        for i in range(n):
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            e0, e1, e2 = fossen3.to_body(c, s, -s2[i, 0] * gain, -s2[i, 1] * gain, -s2[i, 2] * gain)
            tau[i, 0] = tau[i, 0] + e0
            tau[i, 1] = tau[i, 1] + e1
            tau[i, 2] = tau[i, 2] + e2
        return
    for i in range(n):  # per agent, only where a fault is reported
        if not (t >= det_at[i]):
            continue
        sn = faults.norm3(s2[i, 0], s2[i, 1], s2[i, 2])
        tn = faults.norm3(tau[i, 0], tau[i, 1], tau[i, 2])
        gain = faults.compensation_gain(tn, sn, vsig[i], d1, d2)
        c = np.cos(X[i, COL_PSI])
        s = np.sin(X[i, COL_PSI])
        e0, e1, e2 = fossen3.to_body(c, s, -s2[i, 0] * gain, -s2[i, 1] * gain, -s2[i, 2] * gain)
        tau[i, 0] = tau[i, 0] + e0
        tau[i, 1] = tau[i, 1] + e1
        tau[i, 2] = tau[i, 2] + e2


def _k_actuate(X: Any, t: Any, ipar: Any, act: Any, tau: Any, out: Any) -> None:
    """Delivered body thrust ``out`` for the commanded ``tau`` at time t (FaultyActuators.__call__).

    ``act``: :class:`Actuators`.
    """
    lim_lo, lim_hi, held, fint, ffl = act
    mode = ipar[_I_ACT]
    n = X.shape[0]
    if mode == ACT_NONE:
        for i in range(n):
            for d in range(DOF):
                out[i, d] = tau[i, d]
        return
    nf = fint.shape[0]
    limits = ipar[_I_LIMITS] != 0
    for i in range(n):
        k0 = 1.0
        k1 = 1.0
        k2 = 1.0
        for j in range(nf):
            if fint[j, _FI_AGENT] != i or fint[j, _FI_KIND] != FAULT_LOE or t < ffl[j, _FF_ONSET]:
                continue
            v = ffl[j, _FF_EFF]
            if fint[j, _FI_ACT] != 0:
                k0 *= v
            if fint[j, _FI_ACT + 1] != 0:
                k1 *= v
            if fint[j, _FI_ACT + 2] != 0:
                k2 *= v
        t0, t1, t2 = tau[i, 0], tau[i, 1], tau[i, 2]
        if mode == ACT_EARTH:  # earth frame: R^T K R tau (the rotation in yaw)
            c = np.cos(X[i, COL_PSI])
            s = np.sin(X[i, COL_PSI])
            b0 = k0 * (c * t0 - s * t1)
            b1 = k1 * (s * t0 + c * t1)
            b2 = k2 * t2
            o0 = c * b0 + s * b1
            o1 = -s * b0 + c * b1
            o2 = b2
        else:
            o0 = k0 * t0
            o1 = k1 * t1
            o2 = k2 * t2
        out[i, 0], out[i, 1], out[i, 2] = o0, o1, o2
        if limits:
            for d in range(DOF):
                v = out[i, d]
                if v < lim_lo[i, d]:
                    v = lim_lo[i, d]
                if v > lim_hi[i, d]:
                    v = lim_hi[i, d]
                out[i, d] = v
        for j in range(nf):
            kind = fint[j, _FI_KIND]
            if fint[j, _FI_AGENT] != i or kind == FAULT_LOE or t < ffl[j, _FF_ONSET]:
                continue
            for d in range(DOF):
                if fint[j, _FI_ACT + d] == 0:
                    continue
                if kind == FAULT_FLOAT:
                    out[i, d] = 0.0
                elif kind == FAULT_LOCK:
                    h = held[i, d]
                    out[i, d] = tau[i, d] if np.isnan(h) else h
                elif fint[j, _FI_MAX] != 0:
                    out[i, d] = lim_hi[i, d]
                else:
                    out[i, d] = lim_lo[i, d]


def _k_override(tau: Any, cmd: Any, has_cmd: Any) -> None:
    """A command from outside: ``has_cmd == 1`` replaces the controllers' (``tau`` (N, DOF) overwritten with ``cmd``),
    ``has_cmd == 2`` adds it to theirs (a residual)."""
    for i in range(tau.shape[0]):
        for d in range(DOF):
            if has_cmd == 2:
                tau[i, d] = tau[i, d] + cmd[i, d]
            else:
                tau[i, d] = cmd[i, d]


def _k_capture(t: Any, cmd: Any, act: Any) -> None:
    """Capture the commanded values of lock-in-place faults starting at t into ``act.held`` (FaultyActuators.at_event)."""
    fint, ffl, held = act.fint, act.ffl, act.held
    for j in range(fint.shape[0]):
        if fint[j, _FI_KIND] == FAULT_LOCK and abs(ffl[j, _FF_ONSET] - t) < 1e-9:
            i = fint[j, _FI_AGENT]
            for d in range(DOF):
                if fint[j, _FI_ACT + d] != 0:
                    held[i, d] = cmd[i, d]


def _k_plant(X: Any, tau: Any, xcd: Any, out: Any, ipar: Any, fpar: Any, mp: Any) -> None:
    """Plant derivative for the delivered thrust ``tau`` plus the controller states' ``xcd`` into ``out``
    (FleetPlant.derivatives: fossen3.to_earth, fossen3.body_acceleration, the uncertainty); ``mp``: the
    plant's :class:`Model`."""
    n = X.shape[0]
    nx = X.shape[1]
    earth = 1.0 if ipar[_I_FRAME] == FRAME_EARTH_ACCELERATION else 0.0
    uscale = fpar[_F_UNC_SCALE]
    for i in range(n):
        psi = X[i, COL_PSI]
        c = np.cos(psi)
        s = np.sin(psi)
        n0, n1, n2 = X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2]
        p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
        out[i, COL_ETA], out[i, COL_ETA + 1], out[i, COL_ETA + 2] = fossen3.to_earth(c, s, n0, n1, n2)
        a0, a1, a2 = fossen3.body_acceleration(p, n0, n1, n2, tau[i, 0], tau[i, 1], tau[i, 2])
        f0, f1, f2 = uncertainty.thesis_value(uscale, psi, np.sin(psi), np.cos(psi * psi))
        out[i, COL_NU], out[i, COL_NU + 1], out[i, COL_NU + 2] = uncertainty.with_uncertainty(
            p, earth, c, s, a0, a1, a2, f0, f1, f2
        )
        for d in range(COL_XC, nx):
            out[i, d] = xcd[i, d - COL_XC]


def _k_stage_input(X: Any, K: Any, a_tab: Any, h: Any, st: Any, Xi: Any) -> None:
    """The input of Runge-Kutta stage ``st``: Xi = X + sum_{j < st} (h a[st, j]) K[j] (the tableau's
    zero entries skipped), the terms added in the order of j."""
    n, nx = X.shape
    for i in range(n):
        for m in range(nx):
            acc = X[i, m]
            for j in range(st):
                aij = a_tab[st, j]
                if aij != 0.0:
                    acc = acc + (h * aij) * K[j, i, m]
            Xi[i, m] = acc


def _k_advance(X: Any, K: Any, b_tab: Any, h: Any, threshold: Any) -> Any:
    """The step's end: X <- X + sum_s (h b[s]) K[s] in place (the terms in the order of s); False if a
    component is not below ``threshold`` in magnitude (diverged, or NaN)."""
    n, nx = X.shape
    ns = b_tab.shape[0]
    ok = True
    for i in range(n):
        for m in range(nx):
            acc = X[i, m] + (h * b_tab[0]) * K[0, i, m]
            for st in range(1, ns):
                acc = acc + (h * b_tab[st]) * K[st, i, m]
            X[i, m] = acc
            if not (abs(acc) < threshold):
                ok = False
    return ok


def _k_store(t_rec: Any, eta: Any, nu: Any, leader: Any, row: Any, t: Any, X: Any, lead_p: Any) -> None:
    """Record ``row`` of :class:`Records` (``t``, ``eta``, ``nu``, ``leader`` its arrays): the time ``t``, the
    poses and velocities of ``X``, the leader's position ``lead_p`` (the evaluation writes the outputs)."""
    t_rec[row] = t
    for i in range(X.shape[0]):
        for d in range(DOF):
            eta[row, i, d] = X[i, COL_ETA + d]
            nu[row, i, d] = X[i, COL_NU + d]
    for d in range(DOF):
        leader[row, d] = lead_p[d]


def _k_workspace(n: Any, nx: Any, ns: Any) -> Any:
    """The work arrays of :func:`_k_run` for N = ``n`` agents, ``nx`` states and ``ns`` stages: the stage input
    Xi, the stage rates K, the delivered thrust ta, the :class:`Outputs` (tau, the controller states'
    rates xcd, z1d, z1d_dot, u) and the :class:`Scratch` of the evaluations."""
    out = Outputs(np.empty((n, DOF)), np.zeros((n, max(nx - COL_XC, 1))), np.empty((n, DOF)), np.empty((n, DOF)),
                  np.empty((n, DOF)))  # fmt: skip
    scr = Scratch(np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)), np.empty((n, DOF)))
    return np.empty((n, nx)), np.empty((ns, n, nx)), np.empty((n, DOF)), out, scr


def _k_run(X0: Any, stepper: Any, lead: Any, law: Any, mc: Any, mp: Any, fdi: Any, act: Any, rec: Any, net: Any, onb: Any) -> Any:
    """The whole fixed-step time loop. Returns (records written, diverged step index or -1).

    Written once for every controller: the controllers are evaluated through :func:`_k_control`, which
    the generated kernel of a compiled block replaces (:func:`time_loop_source`); the integrator is
    the tableau of ``stepper``.  ``X0`` (N, nx) the initial state; ``stepper``: :class:`Stepper`;
    ``lead``: :class:`LeaderSamples`; ``law``: :class:`Laws`; ``mc``, ``mp``: the controller's and
    the plant's :class:`Model`; ``fdi``: :class:`Reports`; ``act``: :class:`Actuators` (``act.held``,
    the lock-in-place values, updated in place at the event steps); ``rec``: :class:`Records`,
    filled.  ``net``, ``onb``: None (no network; no current, sensors or filter: numba compiles the
    loop without them) or the arrays of :mod:`~shoal.sim.engines.scalar_network` and
    :mod:`~shoal.sim.engines.scalar_onboard` (updated in place; the controllers then compute from
    ``Xc``, the on-board view).
    """
    times, h, a_tab, b_tab, c_sw, left, is_event, record_every, threshold, window = stepper
    k_first, k_last, cmd, has_cmd = window
    P, V, A, LP, LV, LA = lead
    ipar, fpar = law.ipar, law.fpar
    n, nx = X0.shape
    ns = b_tab.shape[0]
    has_act = ipar[_I_ACT] != ACT_NONE
    has_ftc = ipar[_I_FTC] != FTC_NONE  # _k_ftc is called only with it on (a call costs its arguments' reference counts)
    X = X0  # advanced in place: the caller's array (a copy of its own)
    Xi, K, ta, out, scr = _k_workspace(n, nx, ns)
    tau, xcd = out.tau, out.xcd
    row = 0
    for k in range(k_first, k_last):
        if k >= 0:
            if has_act and is_event[k] != 0:  # the stage switches at t_k: capture the lock-in-place values
                Xc = X if onb is None else scalar_onboard._o_view(X, onb)
                _k_control(Xc, X, times[k], times[k], True, P[k, 0], V[k, 0], A[k, 0], law, mc, out, scr, net)
                if has_ftc and _k_reported(times[k], fdi.det_at):
                    _k_ftc(Xc, times[k], ipar, fpar, law.lam1, fdi, out.z1d, out.z1d_dot, tau, scr.s2)
                if has_cmd != 0:
                    _k_override(tau, cmd, has_cmd)
                _k_capture(times[k], tau, act)
            for st in range(ns):
                _k_stage_input(X, K, a_tab, h, st, Xi)
                ts = times[k] + c_sw[st] * h
                Xc = Xi if onb is None else scalar_onboard._o_view(Xi, onb)
                _k_control(Xc, Xi, ts, ts, st == 0, P[k, st], V[k, st], A[k, st], law, mc, out, scr, net)
                if has_ftc and _k_reported(ts, fdi.det_at):
                    _k_ftc(Xc, ts, ipar, fpar, law.lam1, fdi, out.z1d, out.z1d_dot, tau, scr.s2)
                if has_cmd != 0:  # a command from outside
                    _k_override(tau, cmd, has_cmd)
                if onb is not None:  # the on-board part: the known current's feed-forward, the filter's input
                    scalar_onboard._o_command(ts, Xc, tau, st, has_cmd != 1, mp, onb)
                thrust = tau
                if has_act:
                    _k_actuate(Xi, ts, ipar, act, tau, ta)
                    thrust = ta
                in_current = False
                if onb is not None:
                    in_current = scalar_onboard._o_has_current(onb)
                    if in_current:  # the plant in the current
                        scalar_onboard._o_plant(Xi, ts, thrust, xcd, K[st], ipar, fpar, mp, onb)
                if not in_current:
                    _k_plant(Xi, thrust, xcd, K[st], ipar, fpar, mp)
            if not _k_advance(X, K, b_tab, h, threshold):
                return row, k
            if onb is not None:
                scalar_onboard._o_after_step(k + 1, X, b_tab, mp, fdi, onb)
            if (k + 1) % record_every != 0:
                continue
            t_sw = times[k] + h * left
        else:
            t_sw = times[0]  # the initial record
        Xc = X if onb is None else scalar_onboard._o_view(X, onb)  # a record: the network commits here if no stage has yet
        o = Outputs(rec.tau[row], xcd, rec.z1d[row], rec.z1d_dot[row], rec.u[row])
        _k_control(Xc, X, t_sw, times[k + 1], True, LP[k + 1], LV[k + 1], LA[k + 1], law, mc, o, scr, net)
        if has_ftc and _k_reported(t_sw, fdi.det_at):
            _k_ftc(Xc, t_sw, ipar, fpar, law.lam1, fdi, o.z1d, o.z1d_dot, o.tau, scr.s2)
        if has_cmd != 0:
            _k_override(o.tau, cmd, has_cmd)
        if onb is not None:
            scalar_onboard._o_command(t_sw, Xc, o.tau, -1, has_cmd != 1, mp, onb)
        _k_actuate(X, t_sw, ipar, act, o.tau, rec.tau_applied[row])
        _k_store(rec.t, rec.eta, rec.nu, rec.leader, row, times[k + 1], X, LP[k + 1])
        row += 1
    return row, -1


def _k_batch(
    X0: Any, stepper: Any, ref_idx: Any, lead: Any, law: Any, mc: Any, mp: Any, fdi: Any, act: Any, rec: Any,
    outcome: Any, n_chunks: Any,
) -> None:  # fmt: skip
    """B independent problems of one structure: ``_k_run`` on slice b of every stacked record, in parallel.

    No network (a network's state is per run: ``shoal.sim.batch`` runs those one by one).

    Every per-problem array of the records has a leading batch axis (``stepper.is_event`` too;
    the rest of ``stepper`` is shared); the reference samples ``lead`` have a leading axis over
    the distinct references, chosen by ``ref_idx``.  ``outcome[b]`` receives (records written,
    diverged step or -1) of problem b.  Compiled with ``parallel=True``: ``prange`` hands
    ``n_chunks`` contiguous chunks of problems to numba's threads, each running the sequential
    kernel problem after problem.  The records are taken apart before the parallel loop (numba's
    parallel loop passes arrays and numbers to its threads, not tuples of arrays) and each
    problem's are put together inside it.
    """
    times, h, a_tab, b_tab, c_sw, left, is_event, record_every, threshold, window = stepper
    k_first, k_last, cmd, has_cmd = window
    P, V, A, LP, LV, LA = lead
    ipar, fpar, lam1, lam2, sigma, beta, alpha, graphs = law
    lap, pin, rp, ci, cv = graphs
    Mc, Mci, Dc, qc = mc
    Mp, Mpi, Dp, qp = mp
    det_at, vsig = fdi
    lim_lo, lim_hi, held, fint, ffl = act
    r_eta, r_nu, r_tau, r_tau_app, r_z1d, r_z1dd, r_u, r_t, r_leader = rec
    B = X0.shape[0]
    n_chunks = min(B, max(1, n_chunks))
    for ch in prange(n_chunks):
        # Private copies of every array the sequential kernel touches: slices of a stacked
        # array share its reference count, and the atomic NRT_incref/decref on a shared
        # count from every thread would serialise the threads.
        tm, at, bt, cs = times.copy(), a_tab.copy(), b_tab.copy(), c_sw.copy()
        last = -1
        lead_r = LeaderSamples(P[0].copy(), V[0].copy(), A[0].copy(), LP[0].copy(), LV[0].copy(), LA[0].copy())
        one = Records(np.empty_like(r_eta[0]), np.empty_like(r_nu[0]), np.empty_like(r_tau[0]),
                      np.empty_like(r_tau_app[0]), np.empty_like(r_z1d[0]), np.empty_like(r_z1dd[0]),
                      np.empty_like(r_u[0]), np.empty_like(r_t[0]), np.empty_like(r_leader[0]))  # fmt: skip
        for b in range(ch * B // n_chunks, (ch + 1) * B // n_chunks):
            r = ref_idx[b]
            if r != last:
                lead_r = LeaderSamples(P[r].copy(), V[r].copy(), A[r].copy(), LP[r].copy(), LV[r].copy(), LA[r].copy())
                last = r
            step_b = Stepper(tm, h, at, bt, cs, left, is_event[b].copy(), record_every, threshold,
                             Window(k_first, k_last, cmd.copy(), has_cmd))  # fmt: skip
            graphs_b = Graphs(lap[b].copy(), pin[b].copy(), rp[b].copy(), ci[b].copy(), cv[b].copy())
            law_b = Laws(ipar[b].copy(), fpar[b].copy(), lam1[b].copy(), lam2[b].copy(), sigma[b].copy(),
                         beta[b].copy(), alpha[b].copy(), graphs_b)  # fmt: skip
            mc_b = Model(Mc[b].copy(), Mci[b].copy(), Dc[b].copy(), qc[b].copy())
            mp_b = Model(Mp[b].copy(), Mpi[b].copy(), Dp[b].copy(), qp[b].copy())
            fdi_b = Reports(det_at[b].copy(), vsig[b].copy())
            act_b = Actuators(lim_lo[b].copy(), lim_hi[b].copy(), held[b].copy(), fint[b].copy(), ffl[b].copy())
            k_rec, k_div = _k_run(X0[b].copy(), step_b, lead_r, law_b, mc_b, mp_b, fdi_b, act_b, one, None, None)
            r_eta[b] = one.eta
            r_nu[b] = one.nu
            r_tau[b] = one.tau
            r_tau_app[b] = one.tau_applied
            r_z1d[b] = one.z1d
            r_z1dd[b] = one.z1d_dot
            r_u[b] = one.u
            r_t[b] = one.t
            r_leader[b] = one.leader
            held[b] = act_b.held
            outcome[b, 0] = k_rec
            outcome[b, 1] = k_div


prange = range  # replaced by numba.prange when the batch kernel is built

_JITTED = (
    "_k_disagree",
    "_k_take",
    "_k_received",
    "_k_control",
    "_k_md_inputs",
    "_k_md_thrust",
    "_k_polar_desired",
    "_k_consensus_inputs",
    "_k_consensus_rate",
    "_k_consensus_accel",
    "_k_consensus_filter",
    "_k_consensus_flat",
    "_k_state_inputs",
    "_k_state_rates",
    "_k_dsc_law",
    "_k_sumsq_block",
    "_k_sumsq",
    "_k_reported",
    "_k_ftc",
    "_k_actuate",
    "_k_override",
    "_k_capture",
    "_k_plant",
    "_k_workspace",
    "_k_stage_input",
    "_k_advance",
    "_k_store",
    "_k_run",
)


#: The pieces of :func:`_k_control`, one loop over the agents each: compiled once each and inlined by LLVM
#: (numba's ``forceinline``).  Inlined at numba-IR level instead, they made the warm thesis/3.7.2 run 6-8 %
#: slower (docs/performance.md).
_FORCEINLINED: frozenset[str] = frozenset(
    {"_k_md_inputs", "_k_md_thrust", "_k_polar_desired", "_k_consensus_inputs", "_k_consensus_rate"}
    | {"_k_consensus_accel", "_k_consensus_filter", "_k_consensus_flat", "_k_state_inputs", "_k_state_rates"}
    | {"_k_dsc_law"}
)


#: inlined at numba-IR level into their callers: no call boundary, so no reference-count
#: traffic (atomic NRT_incref/decref) on their array arguments in the inner loops
_INLINED: frozenset[str] = frozenset(
    {"_k_plant", "_k_actuate", "_k_override", "_k_capture", "_k_take", "_k_received", "_k_reported"}
    | {"_k_workspace", "_k_stage_input", "_k_advance", "_k_store"}  # the pieces of _k_run
)


def _compile_kernel() -> Callable[..., Any]:
    """Compile (or load from numba's on-disk cache) the kernel; imports numba lazily (run once, by :data:`_KERNEL`)."""
    import numba

    register_models()
    drop_if_models_changed(_k_run)
    # nogil: the entry point _k_run releases the GIL (simulate_batch runs the problems it cannot stack on threads
    # at once); for the functions called only from compiled code the flag changes nothing
    jit = numba.njit(cache=True, error_model="numpy", fastmath=False, nogil=True)
    inline = numba.njit(cache=True, error_model="numpy", fastmath=False, inline="always")
    force = numba.njit(cache=True, error_model="numpy", fastmath=False, forceinline=True)
    scalar_network.compile_functions()  # the network's functions, compiled without NRT
    go = vars(scalar_onboard)
    for name in scalar_onboard.JITTED:
        if not isinstance(go[name], numba.core.dispatcher.Dispatcher):
            go[name] = (inline if name in scalar_onboard.INLINED else jit)(go[name])
    g = globals()
    for name in _JITTED:
        g[name] = (inline if name in _INLINED else force if name in _FORCEINLINED else jit)(g[name])
    return g["_k_run"]


def _compile_batch_kernel() -> Callable[..., Any]:
    """The parallel batch kernel ``_k_batch`` (run once, by :data:`_BATCH_KERNEL`)."""
    _build_kernel()
    import numba

    g = globals()
    g["prange"] = numba.prange
    return numba.njit(cache=True, error_model="numpy", fastmath=False, parallel=True)(g["_k_batch"])


#: The scalar kernel and the parallel batch kernel, each built once on first use (thread-safe).
_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_compile_kernel)
_BATCH_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_compile_batch_kernel)


def _build_kernel() -> Callable[..., Any]:
    """The scalar kernel ``_k_run``, compiled or loaded from numba's disk cache on first use (from any thread)."""
    return _KERNEL.get()


def _build_batch_kernel() -> Callable[..., Any]:
    """The parallel batch kernel ``_k_batch``, compiled or loaded from cache on first use (from any thread)."""
    return _BATCH_KERNEL.get()


def _global_names(code: CodeType) -> set[str]:
    """The names a code object (and the code objects nested in it) looks up."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, CodeType):
            names |= _global_names(const)
    return names


def time_loop_source() -> tuple[str, tuple[str, ...]]:
    """The source of :func:`_k_run` and the names of this module it uses, but :func:`_k_control`.

    The generated kernel of a compiled block (:mod:`shoal.sim.engines.codegen`) is this source
    unchanged, with those names imported from here and its own ``_k_control``: the time loop is
    written once, here.
    """
    fn = getattr(_k_run, "py_func", _k_run)  # the plain function, also once numba has replaced the name
    names = (_global_names(fn.__code__) & set(globals())) - {"_k_control", "_k_run"}
    return inspect.getsource(fn), tuple(sorted(names))
