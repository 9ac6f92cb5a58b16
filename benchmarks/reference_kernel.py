"""An independent numba kernel of a closed loop comparable to shoal's, as a yardstick for its SIMD kernel.

Written apart from :mod:`shoal.sim.engines.simd` (none of its code, layout or helpers): a
straightforward struct-of-arrays loop, ``X[field, agent, problem]``, over problems x agents,
classical rk4, the inner loop over problems (contiguous, so LLVM vectorises it).  Per agent
and rk4 stage:

* **consensus generator on a ring** (each agent hears agents i-1 and i+1, and the leader with
  a pinning gain): ``e = sum_j ((z_i - s_i) - (z_j - s_j)) + p_i ((z_i - s_i) - z_0)``,
  ``z_dot = v_0 - k1 e - k2 e / (|e| + eps)`` (vector norm);
* **DSC with its first-order filter** (Swaroop et al.): ``S1 = eta - z``,
  ``alpha = z_dot - lam1 S1``, filter ``gamma w_dot + w = alpha``, ``S2 = R(psi) nu - w``,
  ``u = w_dot - S1 - lam2 S2 - kr S2`` (earth frame), body command
  ``a = R^T u - r (-nu1, nu0, 0)``, thrust ``tau = M a + C(nu) nu + D(nu) nu`` on the
  controller's (nominal) model;
* **heterogeneous 3-DOF Fossen plant** on its own (true) parameters, different per agent and
  problem: ``nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu + R^T f)`` with ``D`` linear (full 3x3)
  plus quadratic, a constant earth-frame current force ``f``, ``eta_dot = R(psi) nu``;
* a circular leader per problem (its own radius and rate: one sin/cos per problem and stage).

State per agent: eta (3), nu (3), consensus state z (3), filter state w (3).  The sin/cos is
a short Cody-Waite reduction plus Taylor polynomials (own code, ~1e-15 on [-pi/4, pi/4]).

The kernel is compiled for one shape (:func:`build`).  :func:`flops_per_agent_step` counts
the floating-point operations of one agent-step by running the same per-agent arithmetic
(:func:`agent_rates`, :func:`consensus_rate`) on counting numbers (add, mul, div, sqrt 1 each;
an ``a * b + c`` counts 2, as an FMA's two operations do).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

NX = 12  # eta 0-2, nu 3-5, z 6-8, w 9-11
# parameter rows (per agent and problem)
_CM = 0  # controller model: m00 m11 m12 m22, d (9), quadratic (9): 22
_PM = 22  # plant model, same 22
_PMI = 44  # plant M^-1: i00 i11 i12 i22
_GAIN = 48  # lam1, lam2, kr, 1/gamma, k1, k2, eps, pin
_SIG = 56  # formation offset (3)
_CUR = 59  # current force (2, earth frame)
NPAR = 61

_PIO2A = 1.5707963267341256  # pi/2 in two parts
_PIO2B = 6.077100506506192e-11
_INV_PIO2 = 0.6366197723675814


def sincos(x: Any) -> tuple[Any, Any]:
    """(sin x, cos x): x = k pi/2 + r, |r| <= pi/4, Taylor polynomials in r (degrees 15 and 16)."""
    k = math.floor(x * _INV_PIO2 + 0.5)
    r = (x - k * _PIO2A) - k * _PIO2B
    z = r * r
    s = r * (1.0 + z * (-1.0 / 6 + z * (1.0 / 120 + z * (-1.0 / 5040 + z * (1.0 / 362880 + z * (
        -1.0 / 39916800 + z * (1.0 / 6227020800 - z / 1307674368000.0)))))))  # fmt: skip
    c = 1.0 + z * (-0.5 + z * (1.0 / 24 + z * (-1.0 / 720 + z * (1.0 / 40320 + z * (
        -1.0 / 3628800 + z * (1.0 / 479001600 - z / 87178291200.0))))))  # fmt: skip
    q = int(k)
    odd, sneg, cneg = (q & 1) != 0, (q & 2) != 0, ((q + 1) & 2) != 0  # quadrant: swap, then signs
    sn = c if odd else s
    cs = s if odd else c
    return (-sn if sneg else sn), (-cs if cneg else cs)


def _fossen_cd(m: Any, n0: Any, n1: Any, n2: Any) -> tuple[Any, Any, Any]:
    """C(nu) nu + D(nu) nu of the 22-parameter model tuple ``m``."""
    a = m[1] * n1 + m[2] * n2
    b = m[0] * n0
    c0, c1, c2 = -a * n2, b * n2, a * n0 - b * n1
    au, av, ar = abs(n0), abs(n1), abs(n2)
    d0 = m[4] * n0 + m[5] * n1 + m[6] * n2 - m[13] * au * n0
    d1 = m[7] * n0 + m[8] * n1 + m[9] * n2 - ((m[14] * av + m[15] * ar) * n1 + (m[16] * av + m[17] * ar) * n2)
    d2 = m[10] * n0 + m[11] * n1 + m[12] * n2 - ((m[18] * av + m[19] * ar) * n1 + (m[20] * av + m[21] * ar) * n2)
    return c0 + d0, c1 + d1, c2 + d2


def agent_rates(x: Any, zd: Any, par: Any) -> tuple[Any, ...]:
    """Rates of eta, nu, w (9) of one agent from its state ``x`` (12), its consensus rate ``zd`` (3), parameters."""
    sn, cs = sincos(x[2])
    n0, n1, n2 = x[3], x[4], x[5]
    ed0, ed1, ed2 = cs * n0 - sn * n1, sn * n0 + cs * n1, n2  # eta_dot = R nu
    lam1, lam2, kr, igam = par[_GAIN], par[_GAIN + 1], par[_GAIN + 2], par[_GAIN + 3]
    out = []
    u = []
    for k, ed in ((0, ed0), (1, ed1), (2, ed2)):
        s1 = x[k] - x[6 + k]
        alpha = zd[k] - lam1 * s1
        wdot = (alpha - x[9 + k]) * igam
        s2 = ed - x[9 + k]
        u.append(wdot - s1 - (lam2 + kr) * s2)
        out.append(wdot)
    a0 = cs * u[0] + sn * u[1] + n2 * n1
    a1 = -sn * u[0] + cs * u[1] - n2 * n0
    a2 = u[2]
    mc = [par[_CM + j] for j in range(22)]
    k0, k1, k2 = _fossen_cd(mc, n0, n1, n2)
    t0 = mc[0] * a0 + k0
    t1 = mc[1] * a1 + mc[2] * a2 + k1
    t2 = mc[2] * a1 + mc[3] * a2 + k2
    mp = [par[_PM + j] for j in range(22)]
    q0, q1, q2 = _fossen_cd(mp, n0, n1, n2)
    f0, f1 = par[_CUR], par[_CUR + 1]
    g0 = t0 - q0 + (cs * f0 + sn * f1)
    g1 = t1 - q1 + (-sn * f0 + cs * f1)
    g2 = t2 - q2
    i00, i11, i12, i22 = par[_PMI], par[_PMI + 1], par[_PMI + 2], par[_PMI + 3]
    return ed0, ed1, ed2, i00 * g0, i11 * g1 + i12 * g2, i12 * g1 + i22 * g2, out[0], out[1], out[2]


def consensus_rate(zi: Any, zl: Any, zr: Any, ld: Any, vl: Any, par: Any, sl: Any, sr: Any) -> tuple[Any, Any, Any]:
    """z_dot of one agent: ring neighbours ``zl``, ``zr`` (offsets ``sl``, ``sr``), leader position ``ld``, velocity ``vl``."""
    k1, k2, eps, pin = par[_GAIN + 4], par[_GAIN + 5], par[_GAIN + 6], par[_GAIN + 7]
    e = []
    for k in range(3):
        own = zi[k] - par[_SIG + k]
        e.append((own - (zl[k] - sl[k])) + (own - (zr[k] - sr[k])) + pin * (own - ld[k]))
    g = 1.0 / (np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) + eps)
    return tuple(vl[k] - k1 * e[k] - k2 * (e[k] * g) for k in range(3))  # type: ignore[return-value]


def _k_leader(LD: Any, rad: Any, om: Any, t: Any) -> None:
    """Leader position (3) and velocity (3) of every problem at time t (``LD[k B + p]``): a circle of radius rad, rate om."""
    n = rad.shape[0]
    for p in range(n):
        ph = om[p] * t
        s, c = sincos(ph)
        LD[p] = rad[p] * c
        LD[n + p] = rad[p] * s
        LD[2 * n + p] = ph + 1.5707963267948966
        LD[3 * n + p] = -rad[p] * om[p] * s
        LD[4 * n + p] = rad[p] * om[p] * c
        LD[5 * n + p] = om[p]


def steps_for(N: int, B: int) -> Any:
    """The time loop for N agents x B problems, the shape as constants: with them LLVM proves that the
    fields of one array (``X[ix(f, i, p)]``, offset ``(f N + i) B``) never overlap within a loop over p, and
    vectorises that loop without runtime alias checks (it gives up on them at this many fields)."""

    def _k_steps(X: Any, Xs: Any, Xn: Any, ZD: Any, LD: Any, PAR: Any, rad: Any, om: Any, h: Any, n_steps: Any) -> None:
        """The time loop of :func:`_k_run`: stage input ``Xs``, rk4 accumulator ``Xn``, consensus rates ``ZD``, leader ``LD``.

        The problem index runs unsigned (``Bu``): numba then emits no negative-index wraparound and
        LLVM sees the contiguous addresses it vectorises.
        """
        nf = X.shape[0] // (N * B)
        Bu = np.uint64(B)

        def ix(f: Any, i: Any, p: Any) -> Any:
            return np.uint64((f * N + i) * B) + p

        for k in range(n_steps):
            for st in range(4):
                t = (k + (0.0 if st == 0 else (1.0 if st == 3 else 0.5))) * h
                wb = h / 6.0 if (st == 0 or st == 3) else h / 3.0
                wa = h if st == 2 else (0.5 * h if st < 3 else 0.0)
                _k_leader(LD, rad, om, t)
                for i in range(N):
                    il, ir = (i + N - 1) % N, (i + 1) % N
                    for p in range(Bu):
                        k1, k2, eps, pin = (
                            PAR[ix(_GAIN + 4, i, p)],
                            PAR[ix(_GAIN + 5, i, p)],
                            PAR[ix(_GAIN + 6, i, p)],
                            PAR[ix(_GAIN + 7, i, p)],
                        )
                        own0 = Xs[ix(6, i, p)] - PAR[ix(_SIG, i, p)]
                        own1 = Xs[ix(7, i, p)] - PAR[ix(_SIG + 1, i, p)]
                        own2 = Xs[ix(8, i, p)] - PAR[ix(_SIG + 2, i, p)]
                        e0 = (
                            (own0 - (Xs[ix(6, il, p)] - PAR[ix(_SIG, il, p)]))
                            + (own0 - (Xs[ix(6, ir, p)] - PAR[ix(_SIG, ir, p)]))
                            + pin * (own0 - LD[np.uint64(0 * B) + p])
                        )
                        e1 = (
                            (own1 - (Xs[ix(7, il, p)] - PAR[ix(_SIG + 1, il, p)]))
                            + (own1 - (Xs[ix(7, ir, p)] - PAR[ix(_SIG + 1, ir, p)]))
                            + pin * (own1 - LD[np.uint64(1 * B) + p])
                        )
                        e2 = (
                            (own2 - (Xs[ix(8, il, p)] - PAR[ix(_SIG + 2, il, p)]))
                            + (own2 - (Xs[ix(8, ir, p)] - PAR[ix(_SIG + 2, ir, p)]))
                            + pin * (own2 - LD[np.uint64(2 * B) + p])
                        )
                        g = 1.0 / (np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + eps)
                        ZD[ix(0, i, p)] = LD[np.uint64(3 * B) + p] - k1 * e0 - k2 * (e0 * g)
                        ZD[ix(1, i, p)] = LD[np.uint64(4 * B) + p] - k1 * e1 - k2 * (e1 * g)
                        ZD[ix(2, i, p)] = LD[np.uint64(5 * B) + p] - k1 * e2 - k2 * (e2 * g)
                for i in range(N):
                    for p in range(Bu):
                        psi = Xs[ix(2, i, p)]
                        sn, cs = sincos(psi)
                        n0, n1, n2 = Xs[ix(3, i, p)], Xs[ix(4, i, p)], Xs[ix(5, i, p)]
                        ed0, ed1, ed2 = cs * n0 - sn * n1, sn * n0 + cs * n1, n2
                        lam1, lam2kr, igam = (
                            PAR[ix(_GAIN, i, p)],
                            PAR[ix(_GAIN + 1, i, p)] + PAR[ix(_GAIN + 2, i, p)],
                            PAR[ix(_GAIN + 3, i, p)],
                        )
                        s10, s11, s12 = (
                            Xs[ix(0, i, p)] - Xs[ix(6, i, p)],
                            Xs[ix(1, i, p)] - Xs[ix(7, i, p)],
                            psi - Xs[ix(8, i, p)],
                        )
                        wd0 = (ZD[ix(0, i, p)] - lam1 * s10 - Xs[ix(9, i, p)]) * igam
                        wd1 = (ZD[ix(1, i, p)] - lam1 * s11 - Xs[ix(10, i, p)]) * igam
                        wd2 = (ZD[ix(2, i, p)] - lam1 * s12 - Xs[ix(11, i, p)]) * igam
                        u0 = wd0 - s10 - lam2kr * (ed0 - Xs[ix(9, i, p)])
                        u1 = wd1 - s11 - lam2kr * (ed1 - Xs[ix(10, i, p)])
                        u2 = wd2 - s12 - lam2kr * (ed2 - Xs[ix(11, i, p)])
                        a0 = cs * u0 + sn * u1 + n2 * n1
                        a1 = -sn * u0 + cs * u1 - n2 * n0
                        au, av, ar = abs(n0), abs(n1), abs(n2)
                        # controller model: tau = M a + C nu + D nu
                        m00, m11, m12, m22 = (
                            PAR[ix(_CM, i, p)],
                            PAR[ix(_CM + 1, i, p)],
                            PAR[ix(_CM + 2, i, p)],
                            PAR[ix(_CM + 3, i, p)],
                        )
                        ca, cb = m11 * n1 + m12 * n2, m00 * n0
                        t0 = (
                            m00 * a0
                            - ca * n2
                            + (
                                PAR[ix(_CM + 4, i, p)] * n0
                                + PAR[ix(_CM + 5, i, p)] * n1
                                + PAR[ix(_CM + 6, i, p)] * n2
                                - PAR[ix(_CM + 13, i, p)] * au * n0
                            )
                        )
                        t1 = (
                            m11 * a1
                            + m12 * u2
                            + cb * n2
                            + (
                                PAR[ix(_CM + 7, i, p)] * n0
                                + PAR[ix(_CM + 8, i, p)] * n1
                                + PAR[ix(_CM + 9, i, p)] * n2
                                - (
                                    (PAR[ix(_CM + 14, i, p)] * av + PAR[ix(_CM + 15, i, p)] * ar) * n1
                                    + (PAR[ix(_CM + 16, i, p)] * av + PAR[ix(_CM + 17, i, p)] * ar) * n2
                                )
                            )
                        )
                        t2 = (
                            m12 * a1
                            + m22 * u2
                            + (ca * n0 - cb * n1)
                            + (
                                PAR[ix(_CM + 10, i, p)] * n0
                                + PAR[ix(_CM + 11, i, p)] * n1
                                + PAR[ix(_CM + 12, i, p)] * n2
                                - (
                                    (PAR[ix(_CM + 18, i, p)] * av + PAR[ix(_CM + 19, i, p)] * ar) * n1
                                    + (PAR[ix(_CM + 20, i, p)] * av + PAR[ix(_CM + 21, i, p)] * ar) * n2
                                )
                            )
                        )
                        # plant: nu_dot = M^-1 (tau - C nu - D nu + R^T f) on the true model
                        pa, pb = PAR[ix(_PM + 1, i, p)] * n1 + PAR[ix(_PM + 2, i, p)] * n2, PAR[ix(_PM, i, p)] * n0
                        f0, f1 = PAR[ix(_CUR, i, p)], PAR[ix(_CUR + 1, i, p)]
                        g0 = (
                            t0
                            + pa * n2
                            - (
                                PAR[ix(_PM + 4, i, p)] * n0
                                + PAR[ix(_PM + 5, i, p)] * n1
                                + PAR[ix(_PM + 6, i, p)] * n2
                                - PAR[ix(_PM + 13, i, p)] * au * n0
                            )
                            + (cs * f0 + sn * f1)
                        )
                        g1 = (
                            t1
                            - pb * n2
                            - (
                                PAR[ix(_PM + 7, i, p)] * n0
                                + PAR[ix(_PM + 8, i, p)] * n1
                                + PAR[ix(_PM + 9, i, p)] * n2
                                - (
                                    (PAR[ix(_PM + 14, i, p)] * av + PAR[ix(_PM + 15, i, p)] * ar) * n1
                                    + (PAR[ix(_PM + 16, i, p)] * av + PAR[ix(_PM + 17, i, p)] * ar) * n2
                                )
                            )
                            + (cs * f1 - sn * f0)
                        )
                        g2 = (
                            t2
                            - (pa * n0 - pb * n1)
                            - (
                                PAR[ix(_PM + 10, i, p)] * n0
                                + PAR[ix(_PM + 11, i, p)] * n1
                                + PAR[ix(_PM + 12, i, p)] * n2
                                - (
                                    (PAR[ix(_PM + 18, i, p)] * av + PAR[ix(_PM + 19, i, p)] * ar) * n1
                                    + (PAR[ix(_PM + 20, i, p)] * av + PAR[ix(_PM + 21, i, p)] * ar) * n2
                                )
                            )
                        )
                        i00, i11, i12, i22 = (
                            PAR[ix(_PMI, i, p)],
                            PAR[ix(_PMI + 1, i, p)],
                            PAR[ix(_PMI + 2, i, p)],
                            PAR[ix(_PMI + 3, i, p)],
                        )
                        r0, r1, r2 = ed0, ed1, ed2
                        r3, r4, r5 = i00 * g0, i11 * g1 + i12 * g2, i12 * g1 + i22 * g2
                        # rk4 bookkeeping: accumulator and the next stage's input
                        Xn[ix(0, i, p)] += wb * r0
                        Xn[ix(1, i, p)] += wb * r1
                        Xn[ix(2, i, p)] += wb * r2
                        Xn[ix(3, i, p)] += wb * r3
                        Xn[ix(4, i, p)] += wb * r4
                        Xn[ix(5, i, p)] += wb * r5
                        Xn[ix(6, i, p)] += wb * ZD[ix(0, i, p)]
                        Xn[ix(7, i, p)] += wb * ZD[ix(1, i, p)]
                        Xn[ix(8, i, p)] += wb * ZD[ix(2, i, p)]
                        Xn[ix(9, i, p)] += wb * wd0
                        Xn[ix(10, i, p)] += wb * wd1
                        Xn[ix(11, i, p)] += wb * wd2
                        Xs[ix(0, i, p)] = X[ix(0, i, p)] + wa * r0
                        Xs[ix(1, i, p)] = X[ix(1, i, p)] + wa * r1
                        Xs[ix(2, i, p)] = X[ix(2, i, p)] + wa * r2
                        Xs[ix(3, i, p)] = X[ix(3, i, p)] + wa * r3
                        Xs[ix(4, i, p)] = X[ix(4, i, p)] + wa * r4
                        Xs[ix(5, i, p)] = X[ix(5, i, p)] + wa * r5
                        Xs[ix(9, i, p)] = X[ix(9, i, p)] + wa * wd0
                        Xs[ix(10, i, p)] = X[ix(10, i, p)] + wa * wd1
                        Xs[ix(11, i, p)] = X[ix(11, i, p)] + wa * wd2
                for i in range(N):  # the consensus states' stage input, after every agent read its neighbours'
                    for p in range(Bu):
                        Xs[ix(6, i, p)] = X[ix(6, i, p)] + wa * ZD[ix(0, i, p)]
                        Xs[ix(7, i, p)] = X[ix(7, i, p)] + wa * ZD[ix(1, i, p)]
                        Xs[ix(8, i, p)] = X[ix(8, i, p)] + wa * ZD[ix(2, i, p)]
            for f in range(nf):  # end of the step
                for i in range(N):
                    for p in range(Bu):
                        v = Xn[ix(f, i, p)]
                        X[ix(f, i, p)] = v
                        Xs[ix(f, i, p)] = v

    return _k_steps


def build(N: int, B: int) -> Any:
    """The compiled kernel ``run(X, PAR, rad, om, h, n_steps)`` for N agents x B problems (X[field, agent, problem],
    PAR[row, agent, problem], integrated in place); numba, fastmath contract/afn/arcp/nsz as shoal's kernel.  It
    releases the GIL, so threads can run it on their own arrays at once (every core)."""
    import numba

    flags = {"contract", "arcp", "nsz", "afn"}
    g = globals()
    g["sincos"] = numba.njit(inline="always", fastmath=flags, error_model="numpy")(sincos)
    g["_k_leader"] = numba.njit(fastmath=flags, error_model="numpy")(_k_leader)
    steps = numba.njit(fastmath=flags, error_model="numpy", boundscheck=False, nogil=True)(steps_for(N, B))
    # numba's noalias flag (no public option: set through the dispatcher's flag hook) marks the array
    # arguments noalias; run passes distinct arrays, so the promise holds
    base = steps._compiler._customize_flags

    def customize(fl: Any) -> Any:
        fl = base(fl)
        fl.noalias = True
        return fl

    steps._compiler._customize_flags = customize

    def run(X: Any, PAR: Any, rad: Any, om: Any, h: Any, n_steps: Any) -> None:
        x = X.ravel()  # flat views: offsets (f N + i) B + p with the constants N, B
        steps(x, x.copy(), x.copy(), np.zeros(3 * N * B), np.zeros(6 * B), PAR.ravel(), rad, om, h, n_steps)

    return numba.njit(fastmath=flags, error_model="numpy", nogil=True)(run)


def problems(N: int, B: int, seed: int = 0) -> tuple[Any, Any, Any, Any]:
    """(X, PAR, rad, om): B problems of N heterogeneous vehicles.

    The true parameters are spread +-30 % around an AUV's, the controller's model +-10 % off them.
    """
    rng = np.random.default_rng(seed)
    nom = np.zeros(22)
    nom[:4] = 185.0, 290.0, 10.0, 95.0  # m00 m11 m12 m22 (kg, kg m, kg m^2)
    nom[4:13] = 70.0, 0.0, 0.0, 0.0, 100.0, 5.0, 0.0, 5.0, 50.0  # linear damping (3x3)
    nom[13:22] = -1.6, -130.0, -2.0, -2.0, -10.0, -3.0, -4.0, -4.0, -30.0  # quadratic
    PAR = np.zeros((NPAR, N, B))
    PAR[_PM : _PM + 22] = nom[:, None, None] * rng.uniform(0.7, 1.3, size=(22, N, B))  # heterogeneous vehicles
    PAR[_CM : _CM + 22] = PAR[_PM : _PM + 22] * rng.uniform(0.9, 1.1, size=(22, N, B))  # the controller's model, +-10 %
    m00, m11, m12, m22 = PAR[_PM], PAR[_PM + 1], PAR[_PM + 2], PAR[_PM + 3]
    det = m11 * m22 - m12 * m12
    PAR[_PMI], PAR[_PMI + 1], PAR[_PMI + 2], PAR[_PMI + 3] = 1.0 / m00, m22 / det, -m12 / det, m11 / det
    PAR[_GAIN : _GAIN + 8] = np.array([1.8, 2.9, 0.5, 10.0, 2.0, 4.0, 0.1, 1.0])[:, None, None]
    ang = 2 * np.pi * np.arange(N) / N
    PAR[_SIG], PAR[_SIG + 1] = (3.0 * np.cos(ang))[:, None], (3.0 * np.sin(ang))[:, None]
    PAR[_CUR : _CUR + 2] = rng.normal(scale=5.0, size=(2, N, B))
    X = np.zeros((NX, N, B))
    X[0:3] = rng.normal(scale=2.0, size=(3, N, B))
    X[6:9] = X[0:3]
    rad, om = rng.uniform(10.0, 20.0, size=B), rng.uniform(0.02, 0.05, size=B)
    return X, PAR, rad, om


class _Count:
    """A number that counts the floating-point operations done on it (shared counter ``n``)."""

    n = 0

    def __init__(self, v: float) -> None:
        self.v = float(v)

    @staticmethod
    def _v(o: Any) -> float:
        return o.v if isinstance(o, _Count) else float(o)

    def _op(self, v: float) -> _Count:
        _Count.n += 1
        return _Count(v)

    def __add__(self, o: Any) -> _Count:
        return self._op(self.v + self._v(o))

    __radd__ = __add__

    def __sub__(self, o: Any) -> _Count:
        return self._op(self.v - self._v(o))

    def __rsub__(self, o: Any) -> _Count:
        return self._op(self._v(o) - self.v)

    def __mul__(self, o: Any) -> _Count:
        return self._op(self.v * self._v(o))

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> _Count:
        return self._op(self.v / self._v(o))

    def __rtruediv__(self, o: Any) -> _Count:
        return self._op(self._v(o) / self.v)

    def __neg__(self) -> _Count:
        return _Count(-self.v)  # a sign flip folds into an FMA or a subtraction

    def __abs__(self) -> _Count:
        return _Count(abs(self.v))  # a bit mask

    def __float__(self) -> float:
        return self.v

    def __lt__(self, o: Any) -> bool:
        return self.v < self._v(o)

    def sqrt(self) -> _Count:
        return self._op(math.sqrt(self.v))


def flops_per_agent_step(n_agents: int = 6) -> int:
    """Floating-point operations of one agent-step of the kernel (rk4: 4 stages), counted on :class:`_Count`.

    Per stage: :func:`consensus_rate`, :func:`agent_rates`, the rk4 sums (2 per state for the
    accumulator, 2 for the stage input), the leader's share (its sin/cos and 4 products per
    problem, over ``n_agents``).  Operations on constants (``h / 6``) are not counted.
    """
    import types

    np_like = types.SimpleNamespace(sqrt=lambda v: v.sqrt())
    glb = consensus_rate.__globals__
    saved = glb["np"], glb["sincos"]
    glb["np"] = np_like
    glb["sincos"] = getattr(saved[1], "py_func", saved[1])  # the Python function, also after build()
    try:
        _Count.n = 0
        x = [_Count(0.1 * (j + 1)) for j in range(NX)]
        par = [_Count(1.0 + 0.01 * j) for j in range(NPAR)]
        zd = consensus_rate(x[6:9], x[6:9], x[6:9], x[0:3], x[0:3], par, par[_SIG:], par[_SIG:])
        agent_rates(x, zd, par)
        per_agent = _Count.n
        _Count.n = 0
        sincos(_Count(0.3))
        leader = (_Count.n + 5) / n_agents  # its sin/cos, the phase and four products
    finally:
        glb["np"], glb["sincos"] = saved
    rk = 4 * NX  # x_stage = x + a k (2), acc += b k (2), per state
    return round(4 * (per_agent + rk + leader))
