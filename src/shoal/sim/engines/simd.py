"""The compiled part of the SIMD engine (:mod:`shoal.sim.engines.simd_driver` is its driver).

Arrays are packed in rows of :data:`LW` lanes: the state ``S[row, field, lane]``
(fields ``_X`` .. ``_TRIG``), the parameters ``PAR[row, field, lane]`` (``_LAM1``
.. ``_LDIAG``), the graph sums ``G[row, field, lane]``, the leader
``LD[row, field, lane]``; each row's recorded fields go to ``TMP[field, lane]`` at a
recording instant and from there to the records ``REC``, laid out per problem
``(signal, record, agent, dof)`` (``rbase`` holds each lane's offset, ``rsig`` the
signals recorded) so that the driver hands out each signal without a copy; a
recording instant inside the run is recorded in the first stage of the next
step, whose input is that state (the first and the last instant take a pass of
their own).  They
are flat arrays indexed through the unsigned helpers ``_s``, ``_p``, ``_g``,
``_l`` and ``_rc``: every field of a row is a constant offset from one base
pointer, and numba emits no negative-index wraparound, so LLVM sees affine
addresses and vectorises every lane loop.  The lane-loop trip count ``W``
(= LW) is passed in at run time; with the constant, LLVM unrolls the short loops
into scalar code before its vectoriser sees them.

:func:`build` compiles the kernel lazily (or loads it from numba's disk cache):
``_k_many`` runs a range of chunks without the GIL (the driver calls it from one thread per
core), ``_k_chunk`` a window of steps of the time loop of one chunk (the whole run for
``_k_many``; the Runge-Kutta tableau as data, rk4's from ``_k_many``); the ``_k_*`` helpers are
inlined into it (:data:`_IR_INLINED` by numba, :data:`_LLVM_INLINED` by LLVM).
:func:`build_window` compiles ``_k_window``, the entry of stepped runs
(:mod:`shoal.sim.engines.simd_steps`): the same ``_k_chunk`` on a state kept between calls,
with a command from outside (``RES``) added to the law's or in place of it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from shoal.models import consensus, dsc, faults, fossen3, tracking, uncertainty
from shoal.models import current as current_model
from shoal.models.compiled import register_models
from shoal.models.fossen3 import DOF, Fossen3
from shoal.sim.engines import simd_network
from shoal.sim.engines.kernel_cache import drop_if_models_changed
from shoal.sim.engines.kernel_tables import CTRL_DECENTRALIZED, SECOND_ANALYTIC
from shoal.sim.engines.layout import COL_ETA, COL_NU, COL_PSI, COL_XC

#: Lanes per row of the packed kernel arrays, a compile-time constant: every field of a row sits at
#: a constant offset from one base pointer, so the lane loops need one address register per array.
LW = 8

_FLAGS = frozenset({"contract", "arcp", "nsz", "afn"})
#: The pieces of :func:`_k_chunk`, each called from one place in it: inlined at numba-IR level, so that the
#: kernel is the one function LLVM optimises (its ``noalias`` arguments, no call boundary), as when it was
#: written as one.
_CHUNK_PARTS = (
    "_k_count_alive",
    "_k_commit",
    "_k_retire",
    "_k_desired_decentralized",
    "_k_consensus_rate",
    "_k_consensus_accel",
    "_k_trig",
    "_k_rows_stage",
)
#: Helpers inlined into their callers at numba-IR level (``inline="always"``): the index helpers,
#: and the model record (a 28-field tuple: passed across an LLVM call boundary it is not scalarised,
#: and the fused stage loop runs at half speed).
_IR_INLINED = (
    "_ix",
    "_s",
    "_g",
    "_p",
    "_f",
    "_rc",
    "_rs",
    "_l",
    "_k_model",
    "_k_rk4_weights",
    "_k_rate_row",
    "_k_accel_row",
    "_k_net_chunk",
    *_CHUNK_PARTS,
)
#: Helpers compiled once each (typed, lowered) and inlined by LLVM wherever they are called (numba's
#: ``forceinline``: LLVM ``alwaysinline``), the same machine code as IR inlining for them.  numba's IR
#: inlining types and lowers a function again at every call site: ``_k_law`` has three, ``_k_dsc``
#: and ``_k_stage`` two, ``_k_sincos`` three; the cold compile of the kernel was ~60 % numba's work on
#: the inlined copies.
_LLVM_INLINED = ("_k_sincos", "_k_leader", "_k_laplacian", "_k_law", "_k_dsc", "_k_stage", "_k_stage_in", "_k_record",
                 "_k_record_rows", "_k_fault_sums", "_k_compensated", "_k_commanded", "_k_outside", "_k_actuate",
                 "_k_override", "_k_capture", "_k_sample", "_k_command", "_k_current", "_k_feed_forward",
                 "_k_stage_current")  # fmt: skip
#: The faulty path's stage and record passes and the networked consensus generator: compiled once each
#: (with ``noalias``) and *called* from :func:`_k_chunk`, once per stage: inlined, they would make the
#: healthy kernel one large function again, whose healthy loops LLVM may then optimise less well (a
#: first, loaded sweep: 1.3x the time).
_CALLED = ("_k_fault_rows", "_k_record_faulty", "_k_net_consensus", "_k_current_rows")
_KERNEL: Callable[..., Any] | None = None
_WINDOW: Callable[..., Any] | None = None
_BUILD_LOCK = threading.Lock()  # two threads (the sweep's pipelined chunks) may ask for the kernel at once


# The field offsets below are stated once, from DOF and the state layout of shoal.sim.engines.layout
# (eta at COL_ETA = 0, nu at COL_NU = DOF, the consensus states z1 at COL_XC = 2 DOF, psi at COL_PSI).
# What stays written out component by component is the 3-DOF Fossen model's: the model functions take
# and return (x, y, psi) / (u, v, r) as three scalars (the laws, the plant, the leader's offsets), its
# record is M's 5 non-zero entries, D and the quadratic damping (9 each), and the graph sums and the
# leader copies are unrolled over the three components by hand (each a straight line of code, no loop).
#: Plant state fields of a state block: eta (0 .. DOF - 1), nu (DOF .. 2 DOF - 1).
_NXP = COL_XC
#: Fields of a state block: the plant state and the consensus states z1 (2 DOF .. 3 DOF - 1).
_NXS = COL_XC + DOF

# Fields of a row of the state array S (each LW lanes wide).
_X = 0  # state eta, nu (0 .. _NXP - 1) and consensus states (_NXP .. _NXS - 1)
_XI = _X + _NXS  # input of the current stage; its consensus fields are z1 (the state, or the decentralized law's)
_XN = _XI + _NXS  # Runge-Kutta accumulator of the next state
_ZD = _XN + _NXS  # z1 dot
_ZDD = _ZD + DOF  # z1 ddot
_ND = _ZDD + DOF  # 1 / (|e| + smoothing), 1 / (|e| (|e| + smoothing)^2)
_W = _ND + 2  # w = z1 - sigma, what the neighbours see
_TRIG = _W + DOF  # sin psi, cos psi, cos psi^2 of the stage input (a loop of their own: fewer live registers)
NS = _TRIG + 3
# Fields of a row of the graph-sum array G (apart from S, so that the sums over neighbours,
# which read S, do not alias what they write).
_GE = 0  # formation disagreement e
_GED = _GE + DOF  # its derivative e dot
NG = _GED + DOF
# Fields of a row of the parameter array PAR.
_LAM1 = 0
_LAM2 = _LAM1 + DOF
_SIG = _LAM2 + DOF
_BETA = _SIG + DOF
_ALPHA = _BETA + 1
_PIN = _ALPHA + 1
#: Fields of a model block: M (5: M00 M11 M12 M21 M22), D (9), quadratic damping (9) of the 3-DOF model.
_NMODEL = 5 + 9 + 9
_MC = _PIN + 1  # controller model
_MP = _MC + _NMODEL  # true model, same pattern
_MPI = _MP + _NMODEL  # true M^-1 (5)
_IE2 = _MPI + 5
_XI1, _XI2, _SM, _BSC, _USC, _FE, _LDIAG = range(_IE2 + 1, _IE2 + 8)
#: The earth-frame current of a field (constant or sheared: uniform in time, per agent), V_x and V_y; a
#: Gauss-Markov process adds its sample of the stage (``CUS``); 0 without a current.
_CUX, _CUY = _LDIAG + 1, _LDIAG + 2
NPAR = _CUY + 1
#: Recorded fields per row: eta, nu, tau, z1d, z1d_dot, u, tau_applied (DOF each, in the order of the
#: driver's SIGNALS; tau_applied only by the faulty path, the healthy one delivers tau).
_R_ETA, _R_NU, _R_TAU, _R_Z1D, _R_Z1DD, _R_U, _R_TAUA = (k * DOF for k in range(7))
NREC = 7 * DOF
#: Per-lane sums of ``TMP`` past the recorded fields (the stacked compensation's): sum of S2^2, of tau^2, the
#: smallest reported severity factor, whether any agent is reported.
_T_SS, _T_TT, _T_VS, _T_ANY = NREC, NREC + 1, NREC + 2, NREC + 3
NTMP = NREC + 4
# Fields of a row of the fault array F (faulty groups only: the actuator stage and the compensation as data).
_FDET = 0  # the FDI's detection time of the agent (inf: never reported)
_FVS = 1  # the reported severity factor varsigma = 1 - max f_hat
_FPA = 2  # 1: per-agent compensation (FaultTolerantDSC), else 0
_FST = 3  # 1: stacked (centralized) compensation, else 0
_FD1, _FD2 = 4, 5  # delta1, delta2 of eq. (4.1.14)
_FAE = 6  # 1: earth-frame actuator faults, 0: body frame
_FLON = 7  # LOE onset per DOF (inf: none)
_FLK = _FLON + DOF  # LOE effectiveness per DOF (the product of the LOE faults of that onset)
_FOON = _FLK + DOF  # onset of the DOF's float / lock / hard-over fault (inf: none)
_FOK = _FOON + DOF  # its kind: 1 float, 2 lock-in-place, 3 hard-over (0 none)
_FHO = _FOK + DOF  # the hard-over value (the upper or lower limit)
_FLO = _FHO + DOF  # actuator limits (-inf, inf: none)
_FHI = _FLO + DOF
_FH0 = _FHI + DOF  # the values lock-in-place faults hold (NaN: none captured): the stage's discrete state, captured here
NF = _FH0 + DOF
#: The fault kinds of ``_FOK``.
KIND_FLOAT, KIND_LOCK, KIND_HARD_OVER = 1.0, 2.0, 3.0
#: A group's current (``has_cur``): none, unknown to the controllers, known (they add its feed-forward).
CUR_NONE, CUR_UNKNOWN, CUR_KNOWN = 0, 1, 2
#: Switching signals are evaluated from the left of a stage end (scalar_prepare._tableau, numpy_stepper.LEFT).
_LEFT = 1.0 - 1e-9
#: Fields of a leader row of LD: position, velocity, acceleration (DOF each).
_LP, _LV, _LA = 0, DOF, 2 * DOF
_NLD = 3 * DOF

_PIO2_1 = 1.57079625129699707031e00  # pi/2 in three parts (cephes DP1..DP3 doubled); k * _PIO2_1 exact
_PIO2_2 = 7.54978941586159635335e-08
_PIO2_3 = 5.39030285815811905290e-15
_TWO_OVER_PI = 0.63661977236758134308


def _k_sincos(x: Any) -> Any:
    """(sin x, cos x): reduction to [-pi/4, pi/4] by multiples of pi/2, cephes polynomials (~1 ulp)."""
    kf = np.floor(x * _TWO_OVER_PI + 0.5)  # a float (math.floor: an int64, converted back lane by lane)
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
    # the quadrant kf mod 4 in floating point (exact): AVX2 has no packed double -> int64 conversion,
    # and one scalar conversion per lane cost more than the rest of the reduction
    q = kf - 4.0 * np.floor(kf * 0.25)
    odd = (q == 1.0) | (q == 3.0)
    s = cp if odd else sp
    c = sp if odd else cp
    s = -s if q >= 2.0 else s
    c = -c if (q == 1.0) | (q == 2.0) else c
    return s, c


def _ix(i: Any) -> Any:
    """A flat index as unsigned: numba then emits no negative-index wraparound, so LLVM sees
    affine addresses (row base + constant + lane) and vectorises the lane loops."""
    return np.uint64(i)


def _s(r: Any, f: Any, b: Any) -> Any:
    """Flat index of field f, lane b of row r in the state array S."""
    return np.uint64(r * (NS * LW) + f * LW + b)


def _g(r: Any, f: Any, b: Any) -> Any:
    """Flat index of field f, lane b of row r in the graph-sum array G."""
    return np.uint64(r * (NG * LW) + f * LW + b)


def _p(r: Any, f: Any, b: Any) -> Any:
    """Flat index of field f, lane b of row r in the parameter array PAR."""
    return np.uint64(r * (NPAR * LW) + f * LW + b)


def _rc(rec: Any, R: Any, r: Any, f: Any, b: Any) -> Any:
    """Flat index of field f, lane b of row r (of R) in record ``rec`` of the record array REC."""
    return np.uint64((rec * R + r) * (NREC * LW) + f * LW + b)


def _f(r: Any, f: Any, b: Any) -> Any:
    """Flat index of field f, lane b of row r in the fault array F."""
    return np.uint64(r * (NF * LW) + f * LW + b)


def _rs(r: Any, m: Any, b: Any) -> Any:
    """Flat index of component m (of DOF), lane b of row r in the residual array RES (body-frame thrust)."""
    return np.uint64((r * DOF + m) * LW + b)


def _l(r: Any, f: Any, b: Any) -> Any:
    """Flat index of field f, lane b of leader row r in LD (position _LP, velocity _LV, acceleration _LA)."""
    return np.uint64(r * (_NLD * LW) + f * LW + b)


def _k_model(A: Any, r: Any, o: Any, b: Any) -> Any:
    """The :class:`~shoal.models.fossen3.Fossen3` record of the model block at field ``o`` of row r, lane b
    (M^-1 from the plant block: the controller's laws never use it)."""
    return Fossen3(
        A[_p(r, o, b)], A[_p(r, o + 1, b)], A[_p(r, o + 2, b)], A[_p(r, o + 3, b)], A[_p(r, o + 4, b)],
        A[_p(r, _MPI, b)], A[_p(r, _MPI + 1, b)], A[_p(r, _MPI + 2, b)], A[_p(r, _MPI + 3, b)], A[_p(r, _MPI + 4, b)],
        A[_p(r, o + 5, b)], A[_p(r, o + 6, b)], A[_p(r, o + 7, b)], A[_p(r, o + 8, b)], A[_p(r, o + 9, b)],
        A[_p(r, o + 10, b)], A[_p(r, o + 11, b)], A[_p(r, o + 12, b)], A[_p(r, o + 13, b)],
        A[_p(r, o + 14, b)], A[_p(r, o + 15, b)], A[_p(r, o + 16, b)], A[_p(r, o + 17, b)], A[_p(r, o + 18, b)],
        A[_p(r, o + 19, b)], A[_p(r, o + 20, b)], A[_p(r, o + 21, b)], A[_p(r, o + 22, b)],
    )  # fmt: skip


def _k_law(S: Any, PAR: Any, r: Any, b: Any) -> Any:
    """DSC law (dsc.dsc_u, dsc.body_command) of row r, lane b up to the model: u (earth frame) and the
    body acceleration command ``a`` that tau = M a + C(nu) nu + D(nu) nu realises."""
    psi = S[_s(r, _XI + COL_PSI, b)]
    sn, cs = S[_s(r, _TRIG, b)], S[_s(r, _TRIG + 1, b)]
    n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
    z2 = fossen3.to_earth(cs, sn, n0, n1, n2)
    rho = uncertainty.thesis_bound(PAR[_p(r, _BSC, b)], psi)
    ie2 = PAR[_p(r, _IE2, b)]
    u0 = dsc.dsc_u(S[_s(r, _XI + COL_ETA, b)], z2[0], S[_s(r, _XI + COL_XC, b)], S[_s(r, _ZD, b)], S[_s(r, _ZDD, b)],
                   PAR[_p(r, _LAM1, b)], PAR[_p(r, _LAM2, b)], rho[0], ie2)  # fmt: skip
    u1 = dsc.dsc_u(S[_s(r, _XI + COL_ETA + 1, b)], z2[1], S[_s(r, _XI + COL_XC + 1, b)], S[_s(r, _ZD + 1, b)],
                   S[_s(r, _ZDD + 1, b)], PAR[_p(r, _LAM1 + 1, b)], PAR[_p(r, _LAM2 + 1, b)], rho[1], ie2)  # fmt: skip
    u2 = dsc.dsc_u(psi, z2[2], S[_s(r, _XI + COL_XC + 2, b)], S[_s(r, _ZD + 2, b)], S[_s(r, _ZDD + 2, b)],
                   PAR[_p(r, _LAM1 + 2, b)], PAR[_p(r, _LAM2 + 2, b)], rho[2], ie2)  # fmt: skip
    ab0, ab1, ab2 = dsc.body_command(cs, sn, n0, n1, n2, u0, u1, u2)
    return u0, u1, u2, ab0, ab1, ab2


def _k_dsc(S: Any, PAR: Any, r: Any, b: Any) -> Any:
    """DSC law of row r, lane b: tau (fossen3.inverse_dynamics on the controller's model) and u."""
    u0, u1, u2, ab0, ab1, ab2 = _k_law(S, PAR, r, b)
    n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
    t0, t1, t2 = fossen3.inverse_dynamics(_k_model(PAR, r, _MC, b), n0, n1, n2, ab0, ab1, ab2)
    return t0, t1, t2, u0, u1, u2


def _k_stage(S: Any, PAR: Any, r: Any, b: Any, a0: Any, a1: Any, a2: Any, hb: Any, ha: Any) -> None:
    """Plant and Runge-Kutta stage sums of row r, lane b, given the model acceleration ``a`` = M^-1 (tau - C nu - D nu):
    kinematics, uncertainty, Xn += hb * Xdot, next stage input Xi = X + ha * Xdot, what the neighbours see.

    The uncertainty's frame is the 0/1 weight ``_FE`` of :func:`shoal.models.uncertainty.with_uncertainty`."""
    _k_stage_in(S, PAR, r, b, a0, a1, a2, 0.0, 0.0, hb, ha)  # + 0.0: folded (fastmath nsz)


def _k_stage_in(S: Any, PAR: Any, r: Any, b: Any, a0: Any, a1: Any, a2: Any, w0: Any, w1: Any, hb: Any, ha: Any) -> None:
    """:func:`_k_stage` with ``(w0, w1)`` added to the surge and sway rates after the uncertainty: the body-frame
    current turning with the vehicle, ``(r nu_c,v, -r nu_c,u)`` (:func:`shoal.models.current.acceleration_in_current`)."""
    psi = S[_s(r, _XI + COL_PSI, b)]
    sn, cs, cq = S[_s(r, _TRIG, b)], S[_s(r, _TRIG + 1, b)], S[_s(r, _TRIG + 2, b)]
    n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
    d0, d1, d2 = uncertainty.thesis_value(PAR[_p(r, _USC, b)], psi, sn, cq)
    fb = PAR[_p(r, _FE, b)]
    x0, x1, x2 = fossen3.to_earth(cs, sn, n0, n1, n2)
    x3, x4, x5 = uncertainty.with_uncertainty(_k_model(PAR, r, _MP, b), fb, cs, sn, a0, a1, a2, d0, d1, d2)
    x3, x4 = x3 + w0, x4 + w1
    S[_s(r, _XN + COL_ETA, b)] += hb * x0
    S[_s(r, _XN + COL_ETA + 1, b)] += hb * x1
    S[_s(r, _XN + COL_PSI, b)] += hb * x2
    S[_s(r, _XN + COL_NU, b)] += hb * x3
    S[_s(r, _XN + COL_NU + 1, b)] += hb * x4
    S[_s(r, _XN + COL_NU + 2, b)] += hb * x5
    S[_s(r, _XI + COL_ETA, b)] = S[_s(r, _X + COL_ETA, b)] + ha * x0
    S[_s(r, _XI + COL_ETA + 1, b)] = S[_s(r, _X + COL_ETA + 1, b)] + ha * x1
    S[_s(r, _XI + COL_PSI, b)] = S[_s(r, _X + COL_PSI, b)] + ha * x2
    S[_s(r, _XI + COL_NU, b)] = S[_s(r, _X + COL_NU, b)] + ha * x3
    S[_s(r, _XI + COL_NU + 1, b)] = S[_s(r, _X + COL_NU + 1, b)] + ha * x4
    S[_s(r, _XI + COL_NU + 2, b)] = S[_s(r, _X + COL_NU + 2, b)] + ha * x5
    # consensus states (decentralized: unused fields, finite, overwritten before use)
    v0, v1, v2 = S[_s(r, _ZD, b)], S[_s(r, _ZD + 1, b)], S[_s(r, _ZD + 2, b)]
    S[_s(r, _XN + COL_XC, b)] += hb * v0
    S[_s(r, _XN + COL_XC + 1, b)] += hb * v1
    S[_s(r, _XN + COL_XC + 2, b)] += hb * v2
    y0 = S[_s(r, _X + COL_XC, b)] + ha * v0
    y1 = S[_s(r, _X + COL_XC + 1, b)] + ha * v1
    y2 = S[_s(r, _X + COL_XC + 2, b)] + ha * v2
    S[_s(r, _XI + COL_XC, b)], S[_s(r, _XI + COL_XC + 1, b)], S[_s(r, _XI + COL_XC + 2, b)] = y0, y1, y2
    S[_s(r, _W, b)] = y0 - PAR[_p(r, _SIG, b)]
    S[_s(r, _W + 1, b)] = y1 - PAR[_p(r, _SIG + 1, b)]
    S[_s(r, _W + 2, b)] = y2 - PAR[_p(r, _SIG + 2, b)]


def _k_laplacian(G: Any, acc: Any, S: Any, src: Any, r: Any, ptr: Any, nbr: Any, lapv: Any, eptr: Any, erow: Any,
                 elane: Any, ewt: Any, W: Any) -> None:  # fmt: skip
    """G[r, acc:acc+3] += sum over the off-diagonal entries of row r of L of L_rj S[j, src:src+3].

    Lanes layout: between rows (CSR ``ptr``/``nbr``, weights ``lapv[edge, lane]``).  Slots
    layout: by gathers, row r's ELL slots ``q = eptr[r] .. eptr[r + 1] - 1``, slot q of lane b
    naming lane ``elane[q, b]`` of row ``erow[q, b]`` with weight ``ewt[q, b]`` (flat arrays,
    LW lanes per slot).
    """
    for q in range(ptr[r], ptr[r + 1]):
        j = nbr[q]
        for b in range(W):
            lw = lapv[_ix(q * LW + b)]
            G[_g(r, acc, b)] += lw * S[_s(j, src, b)]
            G[_g(r, acc + 1, b)] += lw * S[_s(j, src + 1, b)]
            G[_g(r, acc + 2, b)] += lw * S[_s(j, src + 2, b)]
    for q in range(eptr[r], eptr[r + 1]):
        for b in range(W):
            j, c, lw = erow[_ix(q * LW + b)], elane[_ix(q * LW + b)], ewt[_ix(q * LW + b)]
            G[_g(r, acc, b)] += lw * S[_s(j, src, c)]
            G[_g(r, acc + 1, b)] += lw * S[_s(j, src + 1, c)]
            G[_g(r, acc + 2, b)] += lw * S[_s(j, src + 2, c)]


def _k_leader(LD: Any, rix: Any, P: Any, V: Any, A: Any, nl: Any, W: Any) -> None:
    """LD[_l(row, 0:_NLD, lane)] = position, velocity, acceleration of the lane's reference (``P[x]`` etc.)."""
    for lr in range(nl):
        for b in range(W):
            x = rix[_ix(lr * LW + b)]
            LD[_l(lr, _LP, b)], LD[_l(lr, _LP + 1, b)], LD[_l(lr, _LP + 2, b)] = P[x, 0], P[x, 1], P[x, 2]
            LD[_l(lr, _LV, b)], LD[_l(lr, _LV + 1, b)], LD[_l(lr, _LV + 2, b)] = V[x, 0], V[x, 1], V[x, 2]
            LD[_l(lr, _LA, b)], LD[_l(lr, _LA + 1, b)], LD[_l(lr, _LA + 2, b)] = A[x, 0], A[x, 1], A[x, 2]


def _k_record(S: Any, G: Any, PAR: Any, F: Any, fault: Any, t: Any, REC: Any, TMP: Any, rbase: Any, rsig: Any,
              rs_sig: Any, rs_rec: Any, rec: Any, R: Any, W: Any, RES: Any, has_res: Any, CUS: Any, kc: Any,
              has_cur: Any) -> None:  # fmt: skip
    """Record ``rec`` of every row: the signals of the stage input (its law evaluated once more for tau and u,
    with the command from outside ``RES`` and a known current's feed-forward (sample ``kc`` of ``CUS``) as
    :func:`_k_rows_stage` applies them) into ``TMP[field, lane]``, then those of ``rsig`` to their places in
    ``REC`` (``rbase``).  ``fault``: the faulty path (:func:`_k_record_faulty`, its switching signals at time ``t``)."""
    if fault != 0:
        _k_record_faulty(S, G, PAR, F, REC, TMP, rbase, rsig, rs_sig, rs_rec, rec, t, R, W, RES, has_res, CUS, kc,
                         has_cur)  # fmt: skip
        return
    ff = (has_cur == CUR_KNOWN) & (has_res != 2)
    for r in range(R):
        for b in range(W):
            t0, t1, t2, u0, u1, u2 = _k_command(S, PAR, RES, has_res, CUS, kc, ff, r, b)
            for m in range(_NXP):  # eta, nu
                TMP[_rc(0, 1, 0, _R_ETA + m, b)] = S[_s(r, _XI + m, b)]
            TMP[_rc(0, 1, 0, _R_TAU, b)], TMP[_rc(0, 1, 0, _R_TAU + 1, b)], TMP[_rc(0, 1, 0, _R_TAU + 2, b)] = t0, t1, t2
            for m in range(DOF):
                TMP[_rc(0, 1, 0, _R_Z1D + m, b)] = S[_s(r, _XI + COL_XC + m, b)]
                TMP[_rc(0, 1, 0, _R_Z1DD + m, b)] = S[_s(r, _ZD + m, b)]
            TMP[_rc(0, 1, 0, _R_U, b)], TMP[_rc(0, 1, 0, _R_U + 1, b)], TMP[_rc(0, 1, 0, _R_U + 2, b)] = u0, u1, u2
        _k_record_rows(REC, TMP, rbase, rsig, rs_sig, rs_rec, rec, r, W)


def _k_record_rows(REC: Any, TMP: Any, rbase: Any, rsig: Any, rs_sig: Any, rs_rec: Any, rec: Any, r: Any, W: Any) -> None:
    """The signals ``rsig`` of row r held in ``TMP[field, lane]`` to their places of record ``rec`` in ``REC``."""
    nsig = rsig.shape[0]
    for b in range(W):
        q = rbase[_ix(r * LW + b)] + rec * rs_rec
        for sg in range(nsig):
            f = rsig[sg] * DOF
            o = q + sg * rs_sig
            REC[_ix(o)] = TMP[_rc(0, 1, 0, f, b)]
            REC[_ix(o + 1)] = TMP[_rc(0, 1, 0, f + 1, b)]
            REC[_ix(o + 2)] = TMP[_rc(0, 1, 0, f + 2, b)]


def _k_record_faulty(S: Any, G: Any, PAR: Any, F: Any, REC: Any, TMP: Any, rbase: Any, rsig: Any, rs_sig: Any,
                     rs_rec: Any, rec: Any, t: Any, R: Any, W: Any, RES: Any, has_res: Any, CUS: Any, kc: Any,
                     has_cur: Any) -> None:  # fmt: skip
    """:func:`_k_record` of a faulty group: tau with the compensation (:func:`_k_compensated`), the command
    from outside and a known current's feed-forward, the delivered thrust ``tau_applied`` (:func:`_k_actuate`),
    switching signals at time ``t``."""
    _k_fault_sums(S, G, PAR, F, TMP, t, R, W)
    ff = (has_cur == CUR_KNOWN) & (has_res != 2)
    for r in range(R):
        for b in range(W):
            t0, t1, t2 = _k_commanded(G, S, F, TMP, RES, has_res, r, b, t)
            if ff:
                t0, t1, t2 = _k_feed_forward(S, PAR, CUS, r, b, kc, t0, t1, t2)
            o0, o1, o2 = _k_actuate(S, F, r, b, t, t0, t1, t2)
            u0, u1, u2, _, _, _ = _k_law(S, PAR, r, b)
            for m in range(_NXP):  # eta, nu
                TMP[_rc(0, 1, 0, _R_ETA + m, b)] = S[_s(r, _XI + m, b)]
            TMP[_rc(0, 1, 0, _R_TAU, b)], TMP[_rc(0, 1, 0, _R_TAU + 1, b)], TMP[_rc(0, 1, 0, _R_TAU + 2, b)] = t0, t1, t2
            for m in range(DOF):
                TMP[_rc(0, 1, 0, _R_Z1D + m, b)] = S[_s(r, _XI + COL_XC + m, b)]
                TMP[_rc(0, 1, 0, _R_Z1DD + m, b)] = S[_s(r, _ZD + m, b)]
            TMP[_rc(0, 1, 0, _R_U, b)], TMP[_rc(0, 1, 0, _R_U + 1, b)], TMP[_rc(0, 1, 0, _R_U + 2, b)] = u0, u1, u2
            TMP[_rc(0, 1, 0, _R_TAUA, b)], TMP[_rc(0, 1, 0, _R_TAUA + 1, b)] = o0, o1
            TMP[_rc(0, 1, 0, _R_TAUA + 2, b)] = o2
        _k_record_rows(REC, TMP, rbase, rsig, rs_sig, rs_rec, rec, r, W)


def _k_fault_sums(S: Any, G: Any, PAR: Any, F: Any, TMP: Any, t: Any, R: Any, W: Any) -> None:
    """The law's tau (into ``G[_GE]``) and S2 (dsc.surface, into ``G[_GED]``: the graph sums are spent by
    then) of every row's stage input, and per lane the stacked compensation's sums over the fleet into
    ``TMP``: sum S2^2 (``_T_SS``), sum tau^2 (``_T_TT``), the smallest severity factor with a report by
    time ``t`` (1 without, ``_T_VS``), and whether there is one (``_T_ANY``)."""
    for b in range(W):
        TMP[_ix(_T_SS * LW + b)] = 0.0
        TMP[_ix(_T_TT * LW + b)] = 0.0
        TMP[_ix(_T_VS * LW + b)] = np.inf
        TMP[_ix(_T_ANY * LW + b)] = 0.0
    for r in range(R):
        for b in range(W):
            t0, t1, t2, _, _, _ = _k_dsc(S, PAR, r, b)
            sn, cs = S[_s(r, _TRIG, b)], S[_s(r, _TRIG + 1, b)]
            n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
            z0, z1, z2 = fossen3.to_earth(cs, sn, n0, n1, n2)
            q0 = dsc.surface(S[_s(r, _XI + COL_ETA, b)], z0, S[_s(r, _XI + COL_XC, b)], S[_s(r, _ZD, b)],
                             PAR[_p(r, _LAM1, b)])  # fmt: skip
            q1 = dsc.surface(S[_s(r, _XI + COL_ETA + 1, b)], z1, S[_s(r, _XI + COL_XC + 1, b)], S[_s(r, _ZD + 1, b)],
                             PAR[_p(r, _LAM1 + 1, b)])  # fmt: skip
            q2 = dsc.surface(S[_s(r, _XI + COL_PSI, b)], z2, S[_s(r, _XI + COL_XC + 2, b)], S[_s(r, _ZD + 2, b)],
                             PAR[_p(r, _LAM1 + 2, b)])  # fmt: skip
            G[_g(r, _GE, b)], G[_g(r, _GE + 1, b)], G[_g(r, _GE + 2, b)] = t0, t1, t2
            G[_g(r, _GED, b)], G[_g(r, _GED + 1, b)], G[_g(r, _GED + 2, b)] = q0, q1, q2
            rep = t >= F[_f(r, _FDET, b)]
            TMP[_ix(_T_SS * LW + b)] += (q0 * q0 + q1 * q1) + q2 * q2
            TMP[_ix(_T_TT * LW + b)] += (t0 * t0 + t1 * t1) + t2 * t2
            v = F[_f(r, _FVS, b)] if rep else 1.0
            vs = TMP[_ix(_T_VS * LW + b)]
            TMP[_ix(_T_VS * LW + b)] = v if v < vs else vs
            TMP[_ix(_T_ANY * LW + b)] = 1.0 if rep else TMP[_ix(_T_ANY * LW + b)]


def _k_compensated(G: Any, S: Any, F: Any, TMP: Any, r: Any, b: Any, t: Any) -> Any:
    """tau_H + tau_C of row r, lane b at switching time t (FaultTolerantDSC, eq. 4.1.14) from the tau and S2
    of :func:`_k_fault_sums`: per agent where it is reported (``_FPA``), on every agent of the fleet once
    one is (stacked, ``_FST``, with the fleet's norms and smallest severity factor); as masks (selects)."""
    t0, t1, t2 = G[_g(r, _GE, b)], G[_g(r, _GE + 1, b)], G[_g(r, _GE + 2, b)]
    q0, q1, q2 = G[_g(r, _GED, b)], G[_g(r, _GED + 1, b)], G[_g(r, _GED + 2, b)]
    d1, d2 = F[_f(r, _FD1, b)], F[_f(r, _FD2, b)]
    own = (F[_f(r, _FPA, b)] != 0.0) & (t >= F[_f(r, _FDET, b)])
    fleet = (F[_f(r, _FST, b)] != 0.0) & (TMP[_ix(_T_ANY * LW + b)] != 0.0)
    g_own = faults.compensation_gain(faults.norm3(t0, t1, t2), faults.norm3(q0, q1, q2), F[_f(r, _FVS, b)], d1, d2)
    g_fleet = faults.compensation_gain(np.sqrt(TMP[_ix(_T_TT * LW + b)]), np.sqrt(TMP[_ix(_T_SS * LW + b)]),
                                       TMP[_ix(_T_VS * LW + b)], d1, d2)  # fmt: skip
    gain = g_own if own else g_fleet
    sn, cs = S[_s(r, _TRIG, b)], S[_s(r, _TRIG + 1, b)]
    e0, e1, e2 = fossen3.to_body(cs, sn, -q0 * gain, -q1 * gain, -q2 * gain)
    on = own | fleet
    return (t0 + e0 if on else t0), (t1 + e1 if on else t1), (t2 + e2 if on else t2)


def _k_commanded(G: Any, S: Any, F: Any, TMP: Any, RES: Any, has_res: Any, r: Any, b: Any, t: Any) -> Any:
    """The command of row r, lane b of a faulty group at time t: the compensated tau (:func:`_k_compensated`)
    with the command from outside (``has_res`` 1: a residual added, 2: the command itself, 0: none)."""
    t0, t1, t2 = _k_compensated(G, S, F, TMP, r, b, t)
    return _k_outside(RES, has_res, r, b, t0, t1, t2)


def _k_outside(RES: Any, has_res: Any, r: Any, b: Any, t0: Any, t1: Any, t2: Any) -> Any:
    """The command (t0, t1, t2) of row r, lane b with the command from outside ``RES`` (``has_res`` 1: a residual
    added, 2: the command itself, 0: none)."""
    if has_res == 1:
        return t0 + RES[_rs(r, 0, b)], t1 + RES[_rs(r, 1, b)], t2 + RES[_rs(r, 2, b)]
    if has_res == 2:
        return RES[_rs(r, 0, b)], RES[_rs(r, 1, b)], RES[_rs(r, 2, b)]
    return t0, t1, t2


def _k_sample(cix: Any, has_cur: Any, k: Any, st: Any) -> Any:
    """The current's sample of stage ``st`` of step ``k``, ``cix[k, st]`` (``st = ns``: the recording instant at
    ``t_k``), the scalar kernel's sample of that stage (:func:`shoal.sim.engines.simd_current.sample_index`); 0
    without a current, whose ``cix`` is a placeholder."""
    return cix[k, st] if has_cur != CUR_NONE else 0


def _k_current(PAR: Any, CUS: Any, r: Any, b: Any, kc: Any) -> Any:
    """The earth-frame current (V_x, V_y) at row r, lane b: the field's (``_CUX``, ``_CUY``) plus sample ``kc`` of
    the lane's Gauss-Markov series ``CUS[sample, component, lane]`` (zeros where there is none)."""
    return PAR[_p(r, _CUX, b)] + CUS[_ix(2 * kc * LW + b)], PAR[_p(r, _CUY, b)] + CUS[_ix((2 * kc + 1) * LW + b)]


def _k_feed_forward(S: Any, PAR: Any, CUS: Any, r: Any, b: Any, kc: Any, t0: Any, t1: Any, t2: Any) -> Any:
    """The command (t0, t1, t2) of row r, lane b plus the known current's feed-forward on the plant's model
    (:func:`shoal.models.current.known_current_command`, as the scalar kernel and ``OnboardRun.command`` add it)."""
    vx, vy = _k_current(PAR, CUS, r, b, kc)
    cu, cv = current_model.body_current(S[_s(r, _TRIG + 1, b)], S[_s(r, _TRIG, b)], vx, vy)
    n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
    return current_model.known_current_command(_k_model(PAR, r, _MP, b), cu, cv, n0, n1, n2, t0, t1, t2)


def _k_stage_current(S: Any, PAR: Any, CUS: Any, r: Any, b: Any, kc: Any, o0: Any, o1: Any, o2: Any, hb: Any,
                     ha: Any) -> None:  # fmt: skip
    """:func:`_k_stage` of row r, lane b in the current (sample ``kc``) for the delivered thrust (o0, o1, o2): the
    kinetics on the relative velocity, the ground velocity's rate with the current turning with the vehicle
    (:func:`shoal.models.current.acceleration_in_current`, its arithmetic split at the uncertainty)."""
    vx, vy = _k_current(PAR, CUS, r, b, kc)
    cu, cv = current_model.body_current(S[_s(r, _TRIG + 1, b)], S[_s(r, _TRIG, b)], vx, vy)
    n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
    a0, a1, a2 = fossen3.body_acceleration(_k_model(PAR, r, _MP, b), n0 - cu, n1 - cv, n2, o0, o1, o2)
    _k_stage_in(S, PAR, r, b, a0, a1, a2, n2 * cv, -n2 * cu, hb, ha)


def _k_current_rows(S: Any, PAR: Any, CUS: Any, kc: Any, has_cur: Any, hb: Any, ha: Any, R: Any, W: Any, RES: Any,
                    has_res: Any) -> None:  # fmt: skip
    """:func:`_k_rows_stage` of a healthy group in a current: the law's tau (the controller's model), the command
    from outside, a known current's feed-forward (not where the command from outside replaces the law's), the
    plant in the current (:func:`_k_stage_current`).  No exact model cancellation: the current changes the plant."""
    ff = (has_cur == CUR_KNOWN) & (has_res != 2)
    for r in range(R):
        for b in range(W):
            t0, t1, t2, _, _, _ = _k_command(S, PAR, RES, has_res, CUS, kc, ff, r, b)
            _k_stage_current(S, PAR, CUS, r, b, kc, t0, t1, t2, hb, ha)


def _k_command(S: Any, PAR: Any, RES: Any, has_res: Any, CUS: Any, kc: Any, ff: Any, r: Any, b: Any) -> Any:
    """The healthy command of row r, lane b and the law's u: the DSC law's tau (:func:`_k_dsc`), the command from
    outside (:func:`_k_outside`), with ``ff`` the known current's feed-forward (:func:`_k_feed_forward`)."""
    t0, t1, t2, u0, u1, u2 = _k_dsc(S, PAR, r, b)
    t0, t1, t2 = _k_outside(RES, has_res, r, b, t0, t1, t2)
    if ff:
        t0, t1, t2 = _k_feed_forward(S, PAR, CUS, r, b, kc, t0, t1, t2)
    return t0, t1, t2, u0, u1, u2


def _k_actuate(S: Any, F: Any, r: Any, b: Any, t: Any, t0: Any, t1: Any, t2: Any) -> Any:
    """The thrust the actuators of row r, lane b deliver at time t for the command (t0, t1, t2)
    (FaultyActuators.__call__): the LOE effectiveness from its onset (in the body or the earth frame),
    the limits, then the DOF's float / lock-in-place / hard-over fault from its onset (:func:`_k_override`)."""
    k0 = F[_f(r, _FLK, b)] if t >= F[_f(r, _FLON, b)] else 1.0
    k1 = F[_f(r, _FLK + 1, b)] if t >= F[_f(r, _FLON + 1, b)] else 1.0
    k2 = F[_f(r, _FLK + 2, b)] if t >= F[_f(r, _FLON + 2, b)] else 1.0
    sn, cs = S[_s(r, _TRIG, b)], S[_s(r, _TRIG + 1, b)]
    b0 = k0 * (cs * t0 - sn * t1)  # earth frame: R^T K R tau (the rotation in yaw)
    b1 = k1 * (sn * t0 + cs * t1)
    earth = F[_f(r, _FAE, b)] != 0.0
    o0 = (cs * b0 + sn * b1) if earth else k0 * t0
    o1 = (-sn * b0 + cs * b1) if earth else k1 * t1
    o2 = k2 * t2
    return _k_override(S, F, r, b, t, 0, o0, t0), _k_override(S, F, r, b, t, 1, o1, t1), _k_override(S, F, r, b, t, 2, o2, t2)


def _k_override(S: Any, F: Any, r: Any, b: Any, t: Any, d: Any, o: Any, cmd: Any) -> Any:
    """DOF d of row r, lane b: the thrust ``o`` within the limits, or from the onset of the DOF's fault the
    value it forces: 0 (float), the held value (lock-in-place; the command ``cmd`` if none was captured),
    the hard-over limit."""
    lo, hi = F[_f(r, _FLO + d, b)], F[_f(r, _FHI + d, b)]
    v = lo if o < lo else o
    v = hi if v > hi else v
    kind = F[_f(r, _FOK + d, b)]
    held = F[_f(r, _FH0 + d, b)]
    lock = cmd if np.isnan(held) else held
    forced = 0.0 if kind == KIND_FLOAT else (lock if kind == KIND_LOCK else F[_f(r, _FHO + d, b)])
    return v if t < F[_f(r, _FOON + d, b)] else forced


def _k_capture(S: Any, F: Any, r: Any, b: Any, t: Any, t0: Any, t1: Any, t2: Any) -> None:
    """The commanded (t0, t1, t2) of row r, lane b into the held values of the DOFs whose lock-in-place fault
    starts at the step time t (FaultyActuators.at_event: within 1e-9)."""
    for d, v in ((0, t0), (1, t1), (2, t2)):
        hit = (F[_f(r, _FOK + d, b)] == KIND_LOCK) & (abs(F[_f(r, _FOON + d, b)] - t) < 1e-9)
        F[_f(r, _FH0 + d, b)] = v if hit else F[_f(r, _FH0 + d, b)]


def _k_fault_rows(S: Any, G: Any, PAR: Any, F: Any, TMP: Any, hb: Any, ha: Any, t: Any, cap: Any, R: Any, W: Any,
                  RES: Any, has_res: Any, CUS: Any, kc: Any, has_cur: Any) -> None:  # fmt: skip
    """:func:`_k_rows_stage` of a faulty group at stage time t: the law's tau and S2 (:func:`_k_fault_sums`),
    then per row the compensated command (:func:`_k_compensated`), the command from outside, at the first
    stage of a step (``cap``) the lock-in-place capture (before a known current's feed-forward, as the other
    engines capture), the feed-forward, the delivered thrust (:func:`_k_actuate`), the plant (in the current
    where ``has_cur``: sample ``kc`` of ``CUS``) and the stage sums.  tau is always evaluated (no exact model
    cancellation: the actuators change it)."""
    _k_fault_sums(S, G, PAR, F, TMP, t, R, W)
    ff = (has_cur == CUR_KNOWN) & (has_res != 2)
    for r in range(R):
        for b in range(W):
            t0, t1, t2 = _k_commanded(G, S, F, TMP, RES, has_res, r, b, t)
            if cap != 0:
                _k_capture(S, F, r, b, t, t0, t1, t2)
            if ff:
                t0, t1, t2 = _k_feed_forward(S, PAR, CUS, r, b, kc, t0, t1, t2)
            o0, o1, o2 = _k_actuate(S, F, r, b, t, t0, t1, t2)
            if has_cur != CUR_NONE:
                _k_stage_current(S, PAR, CUS, r, b, kc, o0, o1, o2, hb, ha)
                continue
            n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
            a0, a1, a2 = fossen3.body_acceleration(_k_model(PAR, r, _MP, b), n0, n1, n2, o0, o1, o2)
            _k_stage(S, PAR, r, b, a0, a1, a2, hb, ha)


def _k_commit(S: Any, PAR: Any, bad: Any, nx: Any, thr: Any, R: Any, W: Any) -> None:
    """The end of a step for every row: X <- Xn (and the next stage input Xi), what the neighbours see
    (``w = z1 - sigma``, with consensus states), and ``bad`` of a lane |= 1 where a state component is
    not below ``thr`` in magnitude (diverged, or NaN)."""
    for r in range(R):
        for b in range(W):
            flag = 0
            for m in range(_NXP):
                v = S[_s(r, _XN + m, b)]
                S[_s(r, _X + m, b)] = v
                S[_s(r, _XI + m, b)] = v
                flag |= 0 if abs(v) < thr else 1
            bad[_ix(r * LW + b)] |= flag
        if nx > _NXP:
            for b in range(W):
                flag = 0
                for m in range(_NXP, _NXS):
                    v = S[_s(r, _XN + m, b)]
                    S[_s(r, _X + m, b)] = v
                    S[_s(r, _XI + m, b)] = v
                    S[_s(r, _W + m - _NXP, b)] = v - PAR[_p(r, _SIG + m - _NXP, b)]
                    flag |= 0 if abs(v) < thr else 1
                bad[_ix(r * LW + b)] |= flag


def _k_retire(S: Any, PAR: Any, bad: Any, badp: Any, alive: Any, pid: Any, nx: Any, ctrl: Any, k: Any, rec: Any,
              out_rec: Any, out_div: Any, n_alive: Any, R: Any, W: Any) -> Any:  # fmt: skip
    """After :func:`_k_commit` of step ``k``: the lanes of a problem with a diverged lane (problem ``pid`` of
    a lane; the slot layout spreads a problem over lanes) stop together.  A lane that stops now gets its
    diverged step ``out_div`` and records written ``out_rec`` (``rec``) and continues on zeros (finite,
    cheap); ``bad`` is cleared.  Returns the number of lanes still alive (``n_alive`` before)."""
    for r in range(R):  # the lanes of one problem (slot layout) diverge together
        for b in range(W):
            badp[r * LW + b] = 0
    for r in range(R):
        for b in range(W):
            badp[pid[_ix(r * LW + b)]] |= bad[_ix(r * LW + b)]
    for r in range(R):
        for b in range(W):
            bad[_ix(r * LW + b)] = badp[pid[_ix(r * LW + b)]]
    for r in range(R):
        for b in range(W):
            if bad[_ix(r * LW + b)] != 0:
                bad[_ix(r * LW + b)] = 0
                if alive[_ix(r * LW + b)] != 0:
                    alive[_ix(r * LW + b)] = 0
                    n_alive -= 1
                    out_div[_ix(r * LW + b)] = k
                    out_rec[_ix(r * LW + b)] = rec
                for m in range(nx):  # a dead lane continues on zeros (finite, cheap)
                    S[_s(r, _X + m, b)] = 0.0
                    S[_s(r, _XI + m, b)] = 0.0
                    S[_s(r, _XN + m, b)] = 0.0
                if ctrl != CTRL_DECENTRALIZED:
                    for m in range(DOF):
                        S[_s(r, _W + m, b)] = -PAR[_p(r, _SIG + m, b)]
    return n_alive


def _k_desired_decentralized(S: Any, PAR: Any, LD: Any, lrow: Any, R: Any, W: Any) -> None:
    """The decentralized scheme's desired trajectory of every row: polar offsets from the leader
    (eq. 3.2.3, tracking.polar_offset) into z1 (the consensus fields of Xi), zd and zdd."""
    for r in range(R):
        lr = lrow[r]
        for b in range(W):
            lp2 = LD[_l(lr, _LP + 2, b)]  # the leader's psi
            sn, cs = _k_sincos(lp2 + PAR[_p(r, _ALPHA, b)])
            z = tracking.polar_offset(
                LD[_l(lr, _LP, b)], LD[_l(lr, _LP + 1, b)], lp2,
                LD[_l(lr, _LV, b)], LD[_l(lr, _LV + 1, b)], LD[_l(lr, _LV + 2, b)],
                LD[_l(lr, _LA, b)], LD[_l(lr, _LA + 1, b)], LD[_l(lr, _LA + 2, b)], PAR[_p(r, _BETA, b)], cs, sn,
            )  # fmt: skip
            S[_s(r, _XI + COL_XC, b)], S[_s(r, _XI + COL_XC + 1, b)], S[_s(r, _XI + COL_XC + 2, b)] = z[0], z[1], z[2]
            S[_s(r, _ZD, b)], S[_s(r, _ZD + 1, b)], S[_s(r, _ZD + 2, b)] = z[3], z[4], z[5]
            S[_s(r, _ZDD, b)], S[_s(r, _ZDD + 1, b)], S[_s(r, _ZDD + 2, b)] = z[6], z[7], z[8]


def _k_consensus_rate(S: Any, G: Any, PAR: Any, LD: Any, lrow: Any, ptr: Any, nbr: Any, lapv: Any, eptr: Any,
                      erow: Any, elane: Any, ewt: Any, vec: Any, R: Any, W: Any) -> None:  # fmt: skip
    """The consensus generator (3.2.6) of every row: the disagreement e_i = p_i (w_i - leader) + L_ii w_i +
    sum_{j != i} L_ij w_j (into G), then the rate (:func:`_k_rate_row`)."""
    for r in range(R):
        lr = lrow[r]
        for b in range(W):
            pi, ld = PAR[_p(r, _PIN, b)], PAR[_p(r, _LDIAG, b)]
            for m in range(DOF):
                w_ = S[_s(r, _W + m, b)]
                G[_g(r, _GE + m, b)] = pi * (w_ - LD[_l(lr, _LP + m, b)]) + ld * w_
        _k_laplacian(G, _GE, S, _W, r, ptr, nbr, lapv, eptr, erow, elane, ewt, W)
        _k_rate_row(S, G, PAR, LD, lr, r, vec, W)


def _k_rate_row(S: Any, G: Any, PAR: Any, LD: Any, lr: Any, r: Any, vec: Any, W: Any) -> None:
    """Row r's consensus rate from its disagreement e (``G[_GE]``): zd = -xi1 e - xi2 e / (|e| + smoothing)
    (vector norm with ``vec``, its factors kept in ``_ND`` for :func:`_k_accel_row`, else per component), and
    the own-row part of e_dot = p_i (zd_i - leader velocity) + L_ii zd_i (the neighbours' part follows)."""
    if vec:
        for b in range(W):
            e0, e1, e2 = G[_g(r, _GE, b)], G[_g(r, _GE + 1, b)], G[_g(r, _GE + 2, b)]
            iden, hh = consensus.vector_factors(e0, e1, e2, PAR[_p(r, _SM, b)])
            S[_s(r, _ND, b)] = iden
            S[_s(r, _ND + 1, b)] = hh
            x1, x2 = PAR[_p(r, _XI1, b)], PAR[_p(r, _XI2, b)]
            pi, ld = PAR[_p(r, _PIN, b)], PAR[_p(r, _LDIAG, b)]
            for m, e_ in ((0, e0), (1, e1), (2, e2)):
                z = consensus.desired_rate(x1, x2, e_, iden)
                S[_s(r, _ZD + m, b)] = z
                G[_g(r, _GED + m, b)] = pi * (z - LD[_l(lr, _LV + m, b)]) + ld * z
    else:
        for b in range(W):
            x1, x2, sm = PAR[_p(r, _XI1, b)], PAR[_p(r, _XI2, b)], PAR[_p(r, _SM, b)]
            pi, ld = PAR[_p(r, _PIN, b)], PAR[_p(r, _LDIAG, b)]
            for m in range(DOF):
                e_ = G[_g(r, _GE + m, b)]
                z = consensus.desired_rate(x1, x2, e_, consensus.component_factor(e_, sm))
                S[_s(r, _ZD + m, b)] = z
                G[_g(r, _GED + m, b)] = pi * (z - LD[_l(lr, _LV + m, b)]) + ld * z


def _k_consensus_accel(S: Any, G: Any, PAR: Any, ptr: Any, nbr: Any, lapv: Any, eptr: Any, erow: Any, elane: Any,
                       ewt: Any, second: Any, vec: Any, R: Any, W: Any) -> None:  # fmt: skip
    """The consensus generator's z1d_ddot (``_ZDD``) of every row: zero unless ``second`` is
    SECOND_ANALYTIC, else analytic from e and e_dot (the disagreement of zd with the leader velocity:
    the neighbours' part added to what :func:`_k_consensus_rate` started; :func:`_k_accel_row`)."""
    for r in range(R):
        if second != SECOND_ANALYTIC:  # zero
            for b in range(W):
                for m in range(DOF):
                    S[_s(r, _ZDD + m, b)] = 0.0
            continue
        _k_laplacian(G, _GED, S, _ZD, r, ptr, nbr, lapv, eptr, erow, elane, ewt, W)
        _k_accel_row(S, G, PAR, r, vec, W)


def _k_accel_row(S: Any, G: Any, PAR: Any, r: Any, vec: Any, W: Any) -> None:
    """Row r's z1d_ddot (``_ZDD``), analytic from e (``G[_GE]``) and e_dot (``G[_GED]``)."""
    if vec:
        for b in range(W):
            e0, e1, e2 = G[_g(r, _GE, b)], G[_g(r, _GE + 1, b)], G[_g(r, _GE + 2, b)]
            d0, d1, d2 = G[_g(r, _GED, b)], G[_g(r, _GED + 1, b)], G[_g(r, _GED + 2, b)]
            x1, x2 = PAR[_p(r, _XI1, b)], PAR[_p(r, _XI2, b)]
            a = consensus.desired_accel_vector(x1, x2, (e0, e1, e2), (d0, d1, d2), S[_s(r, _ND, b)], S[_s(r, _ND + 1, b)])
            S[_s(r, _ZDD, b)], S[_s(r, _ZDD + 1, b)], S[_s(r, _ZDD + 2, b)] = a
    else:
        for b in range(W):
            sm = PAR[_p(r, _SM, b)]
            x1, x2 = PAR[_p(r, _XI1, b)], PAR[_p(r, _XI2, b)]
            for m in range(DOF):
                g_ = consensus.component_factor(G[_g(r, _GE + m, b)], sm)
                S[_s(r, _ZDD + m, b)] = consensus.desired_accel_component(x1, x2, sm, G[_g(r, _GED + m, b)], g_)


def _k_net_consensus(S: Any, G: Any, PAR: Any, LD: Any, net: Any, tn: Any, at_step: Any, second: Any, vec: Any,
                     R: Any, W: Any) -> None:  # fmt: skip
    """The consensus generator of every row through the packet network (lanes layout: row r = agent r,
    leader row 0; :mod:`shoal.sim.engines.simd_network`) at the network's time ``tn`` (``at_step``: the
    first evaluation at a step time, where the network commits): channel 0 carries w = z1 - sigma (the
    leader's position), its disagreement gives e and the rate; channel 1 the rate (the leader's
    velocity), its disagreement e_dot, from which z1d_ddot (zero unless ``second`` is SECOND_ANALYTIC)."""
    pay, ex = net[simd_network._Q_PAY], net[simd_network._Q_EX]
    fresh = tn > net[simd_network._Q_CS][0, simd_network._CS_COMMIT]  # a new step time: the links' ranges at the sends
    if at_step and fresh and net[simd_network._Q_QI][simd_network._QI_DIST] != 0:
        for b in range(W):
            for r in range(R):
                simd_network._q_positions(net, S[_s(r, _XI + COL_ETA, b)], S[_s(r, _XI + COL_ETA + 1, b)], r, b)
            simd_network._q_positions(net, LD[_l(0, _LP, b)], LD[_l(0, _LP + 1, b)], R, b)
    for r in range(R):
        for m in range(DOF):
            for b in range(W):
                pay[0, r, m, _ix(b)] = S[_s(r, _W + m, b)]
    for m in range(DOF):
        for b in range(W):
            pay[0, R, m, _ix(b)] = LD[_l(0, _LP + m, b)]
    # channel 0, then channel 1 below, written out: one helper for both (IR- or LLVM-inlined) made a
    # networked lane run 1.4x slower (512 acoustic draws, one command, the same host)
    simd_network._q_disagree(net, 0, tn, at_step, W)
    for r in range(R):
        for m in range(DOF):
            for b in range(W):
                G[_g(r, _GE + m, b)] = ex[0, r, m, _ix(b)]
        _k_rate_row(S, G, PAR, LD, 0, r, vec, W)
    if second != SECOND_ANALYTIC:
        for r in range(R):
            for m in range(DOF):
                for b in range(W):
                    S[_s(r, _ZDD + m, b)] = 0.0
        return
    for r in range(R):
        for m in range(DOF):
            for b in range(W):
                pay[1, r, m, _ix(b)] = S[_s(r, _ZD + m, b)]
    for m in range(DOF):
        for b in range(W):
            pay[1, R, m, _ix(b)] = LD[_l(0, _LV + m, b)]
    simd_network._q_disagree(net, 1, tn, at_step, W)
    for r in range(R):
        for m in range(DOF):
            for b in range(W):
                G[_g(r, _GED + m, b)] = ex[1, r, m, _ix(b)]
        _k_accel_row(S, G, PAR, r, vec, W)


def _k_trig(S: Any, R: Any, W: Any) -> None:
    """sin psi, cos psi and cos psi^2 of every row's stage input into ``_TRIG`` (a loop of their own:
    fewer live registers in the fused stage loop)."""
    for r in range(R):
        for b in range(W):
            psi = S[_s(r, _XI + COL_PSI, b)]
            sn, cs = _k_sincos(psi)
            _, cq = _k_sincos(psi * psi)
            S[_s(r, _TRIG, b)], S[_s(r, _TRIG + 1, b)], S[_s(r, _TRIG + 2, b)] = sn, cs, cq


def _k_rows_stage(S: Any, G: Any, PAR: Any, F: Any, TMP: Any, fault: Any, t: Any, cap: Any, same: Any, hb: Any,
                  ha: Any, R: Any, W: Any, RES: Any, has_res: Any, CUS: Any, kc: Any, has_cur: Any) -> None:  # fmt: skip
    """One fused loop per row: the DSC law, the plant and the stage sums (:func:`_k_stage`: Xn += hb Xdot,
    Xi = X + ha Xdot); a faulty group (``fault``) runs :func:`_k_fault_rows` at stage time t instead.
    With ``same`` (the controller's model is the plant's) M^-1 (tau - C nu - D nu) is
    the law's body command [ab0, ab1, ab2] exactly, so tau itself is only evaluated where it is recorded.

    A command from outside ``RES`` (body thrust), as the scalar kernel applies it (``_k_override``):
    ``has_res == 1`` adds it to the law's command (a residual; on the ``same`` path as the acceleration
    M^-1 RES of the plant), ``has_res == 2`` replaces the law's command (the law's states still evolve).

    In a current (``has_cur``, sample ``kc`` of the lanes' series ``CUS``) a healthy group runs
    :func:`_k_current_rows`, a faulty one :func:`_k_fault_rows` with it."""
    if fault != 0:
        _k_fault_rows(S, G, PAR, F, TMP, hb, ha, t, cap, R, W, RES, has_res, CUS, kc, has_cur)
        return
    if has_cur != CUR_NONE:
        _k_current_rows(S, PAR, CUS, kc, has_cur, hb, ha, R, W, RES, has_res)
        return
    for r in range(R):
        if has_res == 2:
            for b in range(W):
                n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
                a0, a1, a2 = fossen3.body_acceleration(_k_model(PAR, r, _MP, b), n0, n1, n2, RES[_rs(r, 0, b)],
                                                       RES[_rs(r, 1, b)], RES[_rs(r, 2, b)])  # fmt: skip
                _k_stage(S, PAR, r, b, a0, a1, a2, hb, ha)
        elif same != 0:
            if has_res != 0:
                for b in range(W):
                    _, _, _, ab0, ab1, ab2 = _k_law(S, PAR, r, b)
                    q0, q1, q2 = fossen3.mass_inv_times(_k_model(PAR, r, _MP, b), RES[_rs(r, 0, b)], RES[_rs(r, 1, b)],
                                                        RES[_rs(r, 2, b)])  # fmt: skip
                    _k_stage(S, PAR, r, b, ab0 + q0, ab1 + q1, ab2 + q2, hb, ha)
            else:
                for b in range(W):
                    _, _, _, ab0, ab1, ab2 = _k_law(S, PAR, r, b)
                    _k_stage(S, PAR, r, b, ab0, ab1, ab2, hb, ha)
        elif has_res != 0:
            for b in range(W):
                t0, t1, t2, _, _, _ = _k_dsc(S, PAR, r, b)
                n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
                a0, a1, a2 = fossen3.body_acceleration(_k_model(PAR, r, _MP, b), n0, n1, n2, t0 + RES[_rs(r, 0, b)],
                                                       t1 + RES[_rs(r, 1, b)], t2 + RES[_rs(r, 2, b)])  # fmt: skip
                _k_stage(S, PAR, r, b, a0, a1, a2, hb, ha)
        else:
            for b in range(W):
                t0, t1, t2, _, _, _ = _k_dsc(S, PAR, r, b)
                n0, n1, n2 = S[_s(r, _XI + COL_NU, b)], S[_s(r, _XI + COL_NU + 1, b)], S[_s(r, _XI + COL_NU + 2, b)]
                a0, a1, a2 = fossen3.body_acceleration(_k_model(PAR, r, _MP, b), n0, n1, n2, t0, t1, t2)
                _k_stage(S, PAR, r, b, a0, a1, a2, hb, ha)


def _k_chunk(
    S: Any, G: Any, PAR: Any, LD: Any, nx: Any, bad: Any, badp: Any, alive: Any, pid: Any, lrow: Any, rix: Any,
    ptr: Any, nbr: Any, lapv: Any, eptr: Any, erow: Any, elane: Any, ewt: Any, W: Any, cmap: Any, P: Any, V: Any,
    A: Any, LP: Any, LV: Any, LA: Any, times: Any, h: Any, rec_every: Any, thr: Any, ctrl: Any, second: Any, vec: Any, same: Any,
    REC: Any, RT: Any, rbase: Any, rsig: Any, rs_sig: Any, rs_rec: Any, TMP: Any, out_rec: Any, out_div: Any,
    hbt: Any, hat: Any, csw: Any, k_first: Any, k_last: Any, RES: Any, has_res: Any, F: Any, fault: Any, net: Any,
    has_net: Any, CUS: Any, cix: Any, has_cur: Any,
) -> None:  # fmt: skip
    """Steps ``k_first .. k_last - 1`` of the time loop of one chunk: ``S[_s(row, field, lane)]``, ``PAR[_p(...)]``.

    A whole run: ``k_first = -1`` (the initial record first), ``k_last`` its steps; a window of a stepped
    run starts from the ``S`` and ``alive`` the last left and records each step (the whole run's numbers,
    to the bit).  ``has_res``: the thrust ``RES`` is added to the law's command (1) or replaces it (2);
    ``has_cur``: a current, read at the stage's sample ``kc`` (:func:`_k_sample`) of the lanes' series ``CUS``.
    The integrator is data: an explicit Runge-Kutta tableau whose stage ``st + 1`` reads stage ``st`` only
    (rk4, heun, euler), in two-register form: ``hbt[st]`` = h b[st] (Xn += hbt[st] K_st), ``hat[st]`` =
    h a[st + 1, st] (the next stage's input X + hat[st] K_st; the last stage's unused), and ``cmap[st]``
    the node of the leader samples of stage ``st`` (``cmap[len(hbt)]``: the recording pass).

    Rows are :data:`LW` lanes wide; every lane loop runs ``W`` (= LW, passed in at run time so that LLVM
    vectorises the loops instead of unrolling them).  Per row and stage: the desired trajectory
    (:func:`_k_desired_decentralized`, or the consensus generator's :func:`_k_consensus_rate` and
    :func:`_k_consensus_accel`; with ``has_net`` through the packet network ``net``, :func:`_k_net_consensus`,
    at the stage's time, or a recording pass's step time), sin/cos (:func:`_k_trig`), one fused loop for the DSC
    law, the plant, the stage sums and what the neighbours see next (:func:`_k_rows_stage`); a step ends in
    :func:`_k_commit`, :func:`_k_retire`.
    """
    R = S.shape[0] // (NS * LW)
    nl = LD.shape[0] // (_NLD * LW)
    ns = hbt.shape[0]
    n_alive = _k_count_alive(alive, R, W)
    rec = 0
    for k in range(k_first, k_last):
        for st in range(ns + 1):
            if st < ns:
                if k < 0:
                    continue
                cs_ = cmap[st]
                _k_leader(LD, rix, P[:, k, cs_], V[:, k, cs_], A[:, k, cs_], nl, W)
                hb, ha, ts, kc = hbt[st], hat[st], times[k] + csw[st] * h, _k_sample(cix, has_cur, k, st)  # ts: switching
            else:
                if k >= 0:  # end of the step: X <- Xn, divergence check, what the neighbours see
                    _k_commit(S, PAR, bad, nx, thr, R, W)
                    n_alive = _k_retire(S, PAR, bad, badp, alive, pid, nx, ctrl, k, rec, out_rec, out_div, n_alive, R, W)
                    if n_alive == 0:
                        return
                    if (k + 1) % rec_every != 0 or k + 1 < k_last:
                        break  # no recording instant, or one recorded in the first stage of step k + 1
                _k_leader(LD, rix, LP[:, k + 1], LV[:, k + 1], LA[:, k + 1], nl, W)
                hb, ha, ts, kc = 0.0, 0.0, (times[k] + h * _LEFT if k >= 0 else times[0]), _k_sample(cix, has_cur, k + 1, ns)
            # desired trajectory z1 (into the consensus fields of Xi), zd, zdd for every row
            if ctrl == CTRL_DECENTRALIZED:
                _k_desired_decentralized(S, PAR, LD, lrow, R, W)
            elif has_net != 0:  # at the stage's time, or a recording pass's step time; st == 0 or ns: a step time's first
                _k_net_consensus(S, G, PAR, LD, net, ts if st < ns else times[k + 1], (st == 0) | (st == ns), second, vec, R, W)
            else:
                _k_consensus_rate(S, G, PAR, LD, lrow, ptr, nbr, lapv, eptr, erow, elane, ewt, vec, R, W)
                _k_consensus_accel(S, G, PAR, ptr, nbr, lapv, eptr, erow, elane, ewt, second, vec, R, W)
            # sin/cos of the stage input, then the DSC law, plant and stage sums
            _k_trig(S, R, W)
            if st == ns:  # record (dead lanes too: their records past out_rec are never read)
                _k_record(S, G, PAR, F, fault, ts, REC, TMP, rbase, rsig, rs_sig, rs_rec, rec, R, W, RES, has_res, CUS, kc,
                          has_cur)  # fmt: skip
                RT[rec] = times[k + 1]
                rec += 1
                continue
            if st == 0 and k > 0 and k > k_first and k % rec_every == 0:
                # the state of step k, recorded here instead of in a pass of its own at the end of step k - 1: the stage input
                # is that state, the stage's leader sample P[:, k, c = 0] is LP[:, k] (scalar._reference_nodes' copy)
                _k_record(S, G, PAR, F, fault, times[k - 1] + h * _LEFT, REC, TMP, rbase, rsig, rs_sig, rs_rec, rec, R,
                          W, RES, has_res, CUS, _k_sample(cix, has_cur, k, ns), has_cur)  # fmt: skip
                RT[rec] = times[k]
                rec += 1
            _k_rows_stage(S, G, PAR, F, TMP, fault, ts, st == 0, same, hb, ha, R, W, RES, has_res, CUS, kc, has_cur)
    for r in range(R):
        for b in range(W):
            if alive[_ix(r * LW + b)] != 0:
                out_rec[_ix(r * LW + b)] = rec


def _k_net_chunk(qs: Any, qc: Any, c: Any) -> Any:
    """The network tuple of chunk c (:mod:`shoal.sim.engines.simd_network`): the shared arrays ``qs``, then
    chunk c of each per-chunk array of ``qc`` (their leading axis)."""
    return (qs[0], qs[1], qs[2], qs[3], qs[4], qc[0][c], qc[1][c], qc[2][c], qc[3][c], qc[4][c], qc[5][c], qc[6][c],
            qc[7][c], qc[8][c], qc[9][c], qc[10][c], qc[11][c], qc[12][c], qc[13][c], qc[14][c], qc[15][c], qc[16][c],
            qc[17][c], qc[18][c], qc[19][c], qc[20][c])  # fmt: skip


def _k_count_alive(alive: Any, R: Any, W: Any) -> Any:
    """The number of lanes of ``R`` rows still alive."""
    n_alive = 0
    for r in range(R):
        for b in range(W):
            n_alive += alive[_ix(r * LW + b)]
    return n_alive


def _k_rk4_weights(h: Any) -> Any:
    """The classical rk4 tableau in :func:`_k_chunk`'s two-register form: (h b, h a[st + 1, st]) of each
    stage (b = 1/6, 1/3, 1/3, 1/6 as h / 6 and h / 3; the last stage's a unused, h / 2), and the nodes of the
    switching signals c (1 - 1e-9) (0 for c = 0), as the scalar and numpy engines take them."""
    hbt = np.empty(4)
    hat = np.empty(4)
    csw = np.empty(4)
    hbt[0], hbt[1], hbt[2], hbt[3] = h / 6.0, h / 3.0, h / 3.0, h / 6.0
    hat[0], hat[1], hat[2], hat[3] = 0.5 * h, 0.5 * h, h, 0.5 * h
    csw[0], csw[1], csw[2], csw[3] = 0.0, 0.5 * _LEFT, 0.5 * _LEFT, _LEFT
    return hbt, hat, csw


def _k_many(
    c0: Any, c1: Any, X0: Any, nrows: Any, pid: Any, lrow: Any, rix: Any, n_lr: Any, ptr: Any, nbr: Any, lapv: Any,
    eptr: Any, erow: Any, elane: Any, ewt: Any, cmap: Any, P: Any, V: Any, A: Any, LP: Any, LV: Any, LA: Any, times: Any, h: Any,
    rec_every: Any, thr: Any, ctrl: Any, second: Any, vec: Any, same: Any, PAR: Any, nx: Any, REC: Any, RT: Any,
    rbase: Any, rsig: Any, rs_sig: Any, rs_rec: Any, out_rec: Any, out_div: Any, W: Any, F: Any, fault: Any,
    qs: Any, qc: Any, has_net: Any, CUS: Any, cix: Any, has_cur: Any,
) -> None:  # fmt: skip
    """Chunks ``c0 .. c1 - 1`` (leading axis of the flat per-chunk arrays) one after the other: one
    ``_k_chunk`` call each (``F``, ``fault``: the fault array of a faulty group, copied per chunk: the
    lock-in-place captures write its held values; ``qs``, ``qc``, ``has_net``: the network's shared arrays
    and its per-chunk ones, :func:`_k_net_chunk`; ``CUS``, ``cix``, ``has_cur``: a current's per-chunk series
    and the sample of every stage).  The driver runs one such call per thread (the kernel releases the GIL),
    each on its own range of chunks; numba's ``parallel=True`` (a ``prange`` here) would compile a
    gufunc wrapper and optimise the linked chunk kernel twice more, ~8 s of a cold start.

    ``W`` is :data:`LW`, passed in at run time: the lane loops then keep an unknown trip count
    (LLVM vectorises them with a 4-wide body instead of unrolling them into scalar code).

    The work arrays are allocated here and every array is passed as its own copy or slice,
    so that ``_k_chunk`` (compiled with ``noalias`` arguments) needs no runtime alias checks.
    """
    hbt, hat, csw = _k_rk4_weights(h)
    for c in range(c0, c1):
        R = nrows[c]
        nl = n_lr[c]
        ne = eptr[c, R]  # ELL slots of the chunk (slots layout)
        S = np.zeros(R * NS * LW)
        par = PAR[c, : R * NPAR * LW].copy()
        fc = F[c, : R * NF * LW].copy()
        net = _k_net_chunk(qs, qc, c if has_net != 0 else 0)
        cus = CUS[c if has_cur != 0 else 0]
        x0 = X0[c]
        for r in range(R):
            for m in range(nx):
                for b in range(LW):
                    v = x0[(r * nx + m) * LW + b]
                    S[_s(r, _X + m, b)] = v
                    S[_s(r, _XI + m, b)] = v
                    S[_s(r, _XN + m, b)] = v
            if ctrl != CTRL_DECENTRALIZED:
                for m in range(DOF):
                    for b in range(LW):
                        S[_s(r, _W + m, b)] = S[_s(r, _XI + COL_XC + m, b)] - par[_p(r, _SIG + m, b)]
        _k_chunk(
            S, np.zeros(R * NG * LW), par, np.zeros(nl * _NLD * LW), nx, np.zeros(R * LW, dtype=np.int64),
            np.zeros(R * LW, dtype=np.int64), np.ones(R * LW, dtype=np.int64), pid[c, : R * LW].copy(), lrow[c, :R].copy(),
            rix[c, : nl * LW].copy(), ptr, nbr, lapv[c].copy(), eptr[c, : R + 1].copy(), erow[c, : ne * LW].copy(),
            elane[c, : ne * LW].copy(), ewt[c, : ne * LW].copy(), W, cmap, P, V, A, LP, LV, LA, times, h,
            rec_every, thr, ctrl, second, vec, same, REC, RT[c], rbase[c, : R * LW].copy(), rsig, rs_sig, rs_rec,
            np.zeros(NTMP * LW), out_rec[c, : R * LW], out_div[c, : R * LW], hbt, hat, csw, -1, P.shape[1], np.zeros(1), 0,
            fc, fault, net, has_net, cus, cix, has_cur,
        )  # fmt: skip


def _k_window(
    c0: Any, c1: Any, S: Any, alive: Any, k_first: Any, k_last: Any, RES: Any, has_res: Any, nrows: Any, pid: Any,
    lrow: Any, rix: Any, n_lr: Any, ptr: Any, nbr: Any, lapv: Any, eptr: Any, erow: Any, elane: Any, ewt: Any,
    cmap: Any, P: Any, V: Any, A: Any, LP: Any, LV: Any, LA: Any, times: Any, h: Any, thr: Any, ctrl: Any, second: Any,
    vec: Any, same: Any, PAR: Any, nx: Any, REC: Any, RT: Any, rbase: Any, rsig: Any, rs_sig: Any, rs_rec: Any,
    out_rec: Any, out_div: Any, W: Any, F: Any, fault: Any, qs: Any, qc: Any, has_net: Any, CUS: Any, cix: Any,
    has_cur: Any,
) -> None:  # fmt: skip
    """Steps ``k_first .. k_last - 1`` of chunks ``c0 .. c1 - 1`` of a stepped run (:func:`_k_chunk`, one
    call each, recording every step): the state ``S[chunk]`` and ``alive[chunk]`` are the run's, kept
    between calls (:func:`shoal.sim.engines.simd_driver.prepare_steps` lays them out, as :func:`_k_many`
    starts its own), ``RES[chunk]`` the residual thrust of the window (with ``has_res``), ``F`` and
    ``fault`` the fault array of a faulty group (its held values part of the run's state, kept between calls),
    ``qs``, ``qc`` and ``has_net`` a networked group's packet network (its per-chunk arrays the run's state too),
    ``CUS``, ``cix`` and ``has_cur`` a current's series and samples (:func:`_k_many`)."""
    hbt, hat, csw = _k_rk4_weights(h)
    for c in range(c0, c1):
        R = nrows[c]
        nl = n_lr[c]
        ne = eptr[c, R]
        net = _k_net_chunk(qs, qc, c if has_net != 0 else 0)
        cus = CUS[c if has_cur != 0 else 0]
        _k_chunk(
            S[c, : R * NS * LW], np.zeros(R * NG * LW), PAR[c, : R * NPAR * LW], np.zeros(nl * _NLD * LW), nx,
            np.zeros(R * LW, dtype=np.int64), np.zeros(R * LW, dtype=np.int64), alive[c, : R * LW],
            pid[c, : R * LW], lrow[c, :R], rix[c, : nl * LW], ptr, nbr, lapv[c], eptr[c, : R + 1], erow[c, : ne * LW],
            elane[c, : ne * LW], ewt[c, : ne * LW], W, cmap, P, V, A, LP, LV, LA, times, h, 1, thr, ctrl, second, vec,
            same, REC, RT[c], rbase[c, : R * LW], rsig, rs_sig, rs_rec, np.zeros(NTMP * LW), out_rec[c, : R * LW],
            out_div[c, : R * LW], hbt, hat, csw, k_first, k_last, RES[c, : R * DOF * LW], has_res, F[c, : R * NF * LW],
            fault, net, has_net, cus, cix, has_cur,
        )  # fmt: skip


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


def build() -> Callable[..., Any]:
    """Compile (or load from numba's disk cache) the parallel kernel; imports numba lazily."""
    if _KERNEL is not None:
        return _KERNEL
    with _BUILD_LOCK:
        return _build_locked()


def _build_locked() -> Callable[..., Any]:
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    import numba

    flags = set(_FLAGS)
    g = globals()
    register_models()
    drop_if_models_changed(_k_many)
    # the network's functions: no fastmath (its events compare times, draws and grids); the called functions
    # without NRT (_nrt=False: they allocate nothing, and every array they take out of a tuple was otherwise
    # an atomic reference-count increment and decrement per call: a quarter of a networked run's time)
    no_nrt: Any = numba.njit  # _nrt is a numba option its type stubs do not list
    gq = vars(simd_network)
    for name in simd_network.JITTED:
        if not isinstance(gq[name], numba.core.dispatcher.Dispatcher):
            gq[name] = no_nrt(cache=True, error_model="numpy", fastmath=False, _nrt=False)(gq[name])
            if name in simd_network.NOALIAS:
                _compile_noalias(gq[name])
    for name in _IR_INLINED:
        g[name] = numba.njit(cache=True, error_model="numpy", fastmath=flags, inline="always")(g[name])
    for name in _LLVM_INLINED:
        g[name] = numba.njit(cache=True, error_model="numpy", fastmath=flags, forceinline=True)(g[name])
    for name in _CALLED:
        called = no_nrt(cache=True, error_model="numpy", fastmath=flags, _nrt=False)(g[name])
        _compile_noalias(called)
        g[name] = called
    chunk = numba.njit(cache=True, error_model="numpy", fastmath=flags)(g["_k_chunk"])
    _compile_noalias(chunk)
    g["_k_chunk"] = chunk
    # nogil: the driver's threads run chunk ranges at once, and a caller may run Python (the previous
    # chunk's metrics) in another thread meanwhile
    _KERNEL = numba.njit(cache=True, error_model="numpy", fastmath=flags, nogil=True)(g["_k_many"])
    return _KERNEL


def build_window() -> Callable[..., Any]:
    """Compile (or load) :func:`_k_window`, the stepped runs' entry to the same chunk kernel as :func:`build`'s."""
    global _WINDOW
    build()
    with _BUILD_LOCK:
        if _WINDOW is None:
            import numba

            _WINDOW = numba.njit(cache=True, error_model="numpy", fastmath=set(_FLAGS), nogil=True)(globals()["_k_window"])
        return _WINDOW
