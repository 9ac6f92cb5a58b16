"""The 6-DOF navigation filter of :mod:`shoal.sensing.ekf6` written componentwise, for the compiled engine.

The same filter as :func:`shoal.sensing.ekf6.ekf6_predict` and :func:`~shoal.sensing.ekf6.ekf6_update` (its
16 states, its forward-Euler prediction of the kinematics with the model's body acceleration as an input and its
derivative in ``F``, its six sensors in the order of :data:`shoal.sensing.ekf6.SENSORS6` with their gates, the
Joseph-form update), on plain arrays and loops that numba compiles: ``x`` (16,), ``P`` (16, 16), updated in place.
The numpy filter is the reference, written with matrix products; the two agree to rounding
(``tests/test_navigation6_compiled.py``).  Differences of evaluation, none of value:

* ``S^-1`` (at most 3 x 3) is computed once per update by Gauss-Jordan elimination with partial pivoting (numpy
  solves ``S`` twice with LAPACK), and ``K = P H^T S^-1``;
* the Joseph form ``(I - K H) P (I - K H)^T + K R K^T`` is evaluated as ``C = P - K (H P)``, then
  ``C - (C H^T) K^T + K R K^T`` (``R`` is diagonal for every sensor): ``16 * 16 * d`` products, not ``2 * 16^3``;
* the NEES solves ``P e`` by Gaussian elimination with partial pivoting (numpy: LAPACK's LU).

A singular innovation covariance (or ``P`` in the NEES) returns :data:`SINGULAR`, where numpy raises
``LinAlgError``; the caller reports the divergence either way.

The filter's numbers travel as one float row (:data:`N_FILTER`, the ``F_*`` offsets) and the measurement vector's
layout as one int row (the ``L_*`` offsets: where each value and arrival flag is in
:mod:`shoal.sensing.sensors6`'s measurement vector), so that this module needs nothing from the sensing layer.
"""

from __future__ import annotations

import math
from typing import Any

from shoal.models.navigation import wrap

__all__ = [
    "NX6",
    "N_FILTER",
    "N_LAYOUT",
    "N_SENSORS6",
    "OK",
    "SINGULAR",
    "filter_update",
    "nees_std",
    "predict",
]

#: The filter's states and sensors (:data:`shoal.sensing.ekf6.NX6`, :data:`~shoal.sensing.ekf6.SENSORS6`).
NX6 = 16
N_SENSORS6 = 6
#: Status of :func:`predict`'s callers, :func:`filter_update` and :func:`nees_std`: done, or a singular matrix.
OK, SINGULAR = 0, 1

#: Offsets in the filter's float row: the measurement standard deviations, whether there is a range beacon (1.0 or
#: 0.0) and its NED position, the chi-square gates of the position fix (2 dof) and the range (1 dof).
(F_POSITION_SIGMA, F_RANGE_SIGMA, F_DEPTH_SIGMA, F_ROLL_PITCH_SIGMA, F_HEADING_SIGMA, F_DVL_SIGMA, F_RATE_SIGMA,
 F_BEACON, F_BEACON_X, F_BEACON_Y, F_BEACON_Z, F_GATE2, F_GATE1) = range(13)  # fmt: skip
N_FILTER = 13

#: Offsets in the layout row: the slots of the fix (x, y), range, depth, roll, pitch, yaw, DVL (u; v and w follow),
#: gyro (p; q and r follow) in the measurement vector, then the arrival flag of each sensor in the filter's order.
(L_X, L_Y, L_RANGE, L_Z, L_ROLL, L_PITCH, L_YAW, L_U, L_P,
 L_FIX_OK, L_RANGE_OK, L_Z_OK, L_ATT_OK, L_VEL_OK, L_RATE_OK) = range(15)  # fmt: skip
N_LAYOUT = 15


def _set3(o: Any, a00: Any, a01: Any, a02: Any, a10: Any, a11: Any, a12: Any, a20: Any, a21: Any, a22: Any) -> None:
    o[0, 0], o[0, 1], o[0, 2] = a00, a01, a02
    o[1, 0], o[1, 1], o[1, 2] = a10, a11, a12
    o[2, 0], o[2, 1], o[2, 2] = a20, a21, a22


def _mul3(a: Any, b: Any, o: Any) -> None:
    """``o = a @ b`` (3 x 3)."""
    for i in range(3):
        for j in range(3):
            o[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


def _times3(a: Any, v0: Any, v1: Any, v2: Any, i: Any) -> Any:
    """Row ``i`` of ``a @ (v0, v1, v2)``."""
    return a[i, 0] * v0 + a[i, 1] * v1 + a[i, 2] * v2


def matmul(a: Any, b: Any, n: Any, m: Any, p: Any, o: Any, bt: Any = False) -> None:
    """``o[:n, :m] = a[:n, :p] @ b[:p, :m]``, or ``a[:n, :p] @ b[:m, :p]^T`` with ``bt``."""
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(p):
                s += a[i, k] * (b[j, k] if bt else b[k, j])
            o[i, j] = s


def rotations(phi: Any, theta: Any, psi: Any, rot: Any, d_phi: Any, d_theta: Any, d_psi: Any, w: Any) -> None:
    """``R(phi, theta, psi)`` (zyx, body -> NED) and its derivatives by each angle, into the 3 x 3 arrays; ``w``
    (7, 3, 3) scratch."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    rx, ry, rz, drx, dry, drz, rzy = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    _set3(rx, 1.0, 0.0, 0.0, 0.0, cf, -sf, 0.0, sf, cf)
    _set3(ry, ct, 0.0, st, 0.0, 1.0, 0.0, -st, 0.0, ct)
    _set3(rz, cp, -sp, 0.0, sp, cp, 0.0, 0.0, 0.0, 1.0)
    _set3(drx, 0.0, 0.0, 0.0, 0.0, -sf, -cf, 0.0, cf, -sf)
    _set3(dry, -st, 0.0, ct, 0.0, 0.0, 0.0, -ct, 0.0, -st)
    _set3(drz, -sp, -cp, 0.0, cp, -sp, 0.0, 0.0, 0.0, 0.0)
    _mul3(rz, ry, rzy)
    _mul3(rzy, rx, rot)
    _mul3(rzy, drx, d_phi)
    _mul3(rz, dry, rzy)  # rzy is free now
    _mul3(rzy, rx, d_theta)
    _mul3(drz, ry, rzy)
    _mul3(rzy, rx, d_psi)


def euler_rate_matrices(phi: Any, theta: Any, t: Any, d_phi: Any, d_theta: Any) -> None:
    """``T(Theta)`` (eq. 2.41) and its derivatives by ``phi`` and ``theta``, into the 3 x 3 arrays."""
    cf, sf, ct, tt = math.cos(phi), math.sin(phi), math.cos(theta), math.tan(theta)
    sec = 1.0 / ct
    _set3(t, 1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf * sec, cf * sec)
    _set3(d_phi, 0.0, cf * tt, -sf * tt, 0.0, -sf, -cf, 0.0, cf * sec, -sf * sec)
    _set3(d_theta, 0.0, sf * sec * sec, cf * sec * sec, 0.0, 0.0, 0.0, 0.0, sf * tt * sec, cf * tt * sec)


def predict(x: Any, P: Any, dt: Any, q: Any, accel: Any, jac: Any, aided: Any, F: Any, C: Any, w: Any) -> None:
    """One prediction step of ``dt`` in place (:func:`shoal.sensing.ekf6.ekf6_predict`): the process-noise densities
    ``q`` (16); with ``aided`` the body acceleration ``accel`` (6) and its derivative ``jac`` (6, 16).  ``F``, ``C``
    (16, 16) and ``w`` (12, 3, 3) scratch."""
    rot, dr_phi, dr_th, dr_psi, tm, dt_phi, dt_th = w[7], w[8], w[9], w[10], w[11], w[0], w[1]
    rotations(x[3], x[4], x[5], rot, dr_phi, dr_th, dr_psi, w)
    euler_rate_matrices(x[3], x[4], tm, dt_phi, dt_th)  # after rotations: w[0], w[1] were its scratch
    u, v, ww, p, qq, r = x[6], x[7], x[8], x[9], x[10], x[11]
    for i in range(NX6):
        for j in range(NX6):
            F[i, j] = 0.0
        F[i, i] = 1.0
    for i in range(3):
        F[i, 3] += dt * _times3(dr_phi, u, v, ww, i)
        F[i, 4] += dt * _times3(dr_th, u, v, ww, i)
        F[i, 5] += dt * _times3(dr_psi, u, v, ww, i)
        F[3 + i, 3] += dt * _times3(dt_phi, p, qq, r, i)
        F[3 + i, 4] += dt * _times3(dt_th, p, qq, r, i)
        for j in range(3):
            F[i, 6 + j] = dt * rot[i, j]
            F[3 + i, 9 + j] = dt * tm[i, j]
    for i in range(3):
        x[i] += dt * _times3(rot, u, v, ww, i)
        x[3 + i] += dt * _times3(tm, p, qq, r, i)
    if aided:
        for i in range(6):
            x[6 + i] += dt * accel[i]
            for j in range(NX6):
                F[6 + i, j] += dt * jac[i, j]
    x[5] = wrap(x[5])
    matmul(F, P, NX6, NX6, NX6, C)  # P = F P F^T + diag(q) dt
    matmul(C, F, NX6, NX6, NX6, P, True)
    for i in range(NX6):
        P[i, i] += q[i] * dt


def measurement(s: Any, x: Any, m: Any, lay: Any, fp: Any, H: Any, y: Any, r: Any) -> Any:
    """Sensor ``s``'s (in the filter's order) ``H`` (3, 16; its first ``d`` rows), innovation ``y`` and the diagonal
    ``r`` of its ``R`` at the estimate ``x`` for the measurement vector ``m``; returns ``d``
    (:func:`shoal.sensing.ekf6.measurement_model`)."""
    for a in range(3):
        y[a] = 0.0
        for j in range(NX6):
            H[a, j] = 0.0
    if s == 0:  # the position fix
        H[0, 0] = H[1, 1] = 1.0
        y[0], y[1] = m[lay[L_X]] - x[0], m[lay[L_Y]] - x[1]
        r[0] = r[1] = fp[F_POSITION_SIGMA] ** 2
        return 2
    if s == 1:  # the range to the beacon
        d0, d1, d2 = x[0] - fp[F_BEACON_X], x[1] - fp[F_BEACON_Y], x[2] - fp[F_BEACON_Z]
        rng = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-6)
        H[0, 0], H[0, 1], H[0, 2] = d0 / rng, d1 / rng, d2 / rng
        y[0] = m[lay[L_RANGE]] - rng
        r[0] = fp[F_RANGE_SIGMA] ** 2
        return 1
    if s == 2:  # the depth
        H[0, 2] = 1.0
        y[0] = m[lay[L_Z]] - x[2]
        r[0] = fp[F_DEPTH_SIGMA] ** 2
        return 1
    if s == 3:  # the AHRS: roll, pitch, biased heading
        H[0, 3] = H[1, 4] = H[2, 5] = H[2, 15] = 1.0
        y[0], y[1] = m[lay[L_ROLL]] - x[3], m[lay[L_PITCH]] - x[4]
        y[2] = wrap(m[lay[L_YAW]] - x[5] - x[15])
        r[0] = r[1] = fp[F_ROLL_PITCH_SIGMA] ** 2
        r[2] = fp[F_HEADING_SIGMA] ** 2
        return 3
    if s == 4:  # the DVL
        for i in range(3):
            H[i, 6 + i] = 1.0
            y[i] = m[lay[L_U] + i] - x[6 + i]
            r[i] = fp[F_DVL_SIGMA] ** 2
        return 3
    for i in range(3):  # the biased gyros
        H[i, 9 + i] = H[i, 12 + i] = 1.0
        y[i] = m[lay[L_P] + i] - x[9 + i] - x[12 + i]
        r[i] = fp[F_RATE_SIGMA] ** 2
    return 3


def _pivot(A: Any, c: Any, n: Any) -> Any:
    """The row (from ``c`` on, of the first ``n``) of the largest ``|A[i, c]|``: partial pivoting's choice; -1 where
    that is zero or not finite (a singular matrix)."""
    piv, best = c, abs(A[c, c])
    for i in range(c + 1, n):
        if abs(A[i, c]) > best:
            piv, best = i, abs(A[i, c])
    return -1 if best == 0.0 or not math.isfinite(best) else piv


def invert(A: Any, n: Any, inv: Any, work: Any) -> Any:
    """``inv = A^-1`` of the leading ``n x n`` block by Gauss-Jordan elimination with partial pivoting (``work``
    (n, n) scratch, ``A`` unchanged); :data:`SINGULAR` at a zero pivot, else :data:`OK`."""
    for i in range(n):
        for j in range(n):
            work[i, j] = A[i, j]
            inv[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        piv = _pivot(work, c, n)
        if piv < 0:
            return SINGULAR
        if piv != c:
            for j in range(n):
                work[c, j], work[piv, j] = work[piv, j], work[c, j]
                inv[c, j], inv[piv, j] = inv[piv, j], inv[c, j]
        d = work[c, c]
        for j in range(n):
            work[c, j] /= d
            inv[c, j] /= d
        for i in range(n):
            if i != c:
                f = work[i, c]
                if f != 0.0:
                    for j in range(n):
                        work[i, j] -= f * work[c, j]
                        inv[i, j] -= f * inv[c, j]
    return OK


def joseph(x: Any, P: Any, H: Any, y: Any, r: Any, d: Any, PHt: Any, Sinv: Any, K: Any, C: Any) -> None:
    """The Joseph-form update of ``x``, ``P`` in place with the gain ``K = P H^T S^-1`` (``PHt`` (16, 3) and ``Sinv``
    (3, 3) as :func:`filter_update` computed them; ``K`` (16, 3), ``C`` (16, 16) scratch)."""
    matmul(PHt, Sinv, NX6, d, d, K)
    for i in range(NX6):
        s = 0.0
        for a in range(d):
            s += K[i, a] * y[a]
        x[i] += s
    x[5] = wrap(x[5])
    # C = (I - K H) P = P - K (H P); the rows of H P are the columns of P H^T only for a symmetric P: take H P
    for j in range(NX6):
        for a in range(d):
            s = 0.0
            for k in range(NX6):
                s += H[a, k] * P[k, j]
            PHt[j, a] = s  # now (H P)^T: P H^T is not needed any more
    for i in range(NX6):
        for j in range(NX6):
            s = P[i, j]
            for a in range(d):
                s -= K[i, a] * PHt[j, a]
            C[i, j] = s
    # P = C (I - K H)^T + K R K^T = C - (C H^T) K^T + K R K^T
    matmul(C, H, NX6, d, NX6, PHt, True)  # now C H^T
    for i in range(NX6):
        for j in range(NX6):
            s = C[i, j]
            for a in range(d):
                s += K[i, a] * r[a] * K[j, a] - PHt[i, a] * K[j, a]
            P[i, j] = s


def filter_update(
    x: Any, P: Any, m: Any, lay: Any, fp: Any, excluded: Any, inno: Any, nis: Any, used: Any, arrived: Any, wk: Any
) -> Any:
    """Every arrived measurement of ``m`` in the filter's order, in place (:func:`shoal.sensing.ekf6.ekf6_update`),
    except the ``excluded`` sensors (6 booleans).

    Per sensor: ``arrived``, its innovation ``inno`` (6, 3; zero-padded, against the prior of its update; NaN where it
    did not arrive), its normalised innovation squared ``nis`` (6; NaN where it did not arrive), whether it was
    ``used`` (not excluded and inside its gate).  ``wk`` (8, 16, 16) scratch.  :data:`SINGULAR` where an innovation
    covariance is singular (the filter left as it was after the sensors before), else :data:`OK`.
    """
    H, C, PHt, K = wk[0, 0:3, :], wk[1], wk[2, :, :], wk[3, :, :]
    y, r, S, Sinv, work = wk[4, 0, :], wk[4, 1, :], wk[5, 0:3, :], wk[6, 0:3, :], wk[7, 0:3, :]
    for s in range(N_SENSORS6):
        arrived[s], used[s], nis[s] = False, False, math.nan
        for a in range(3):
            inno[s, a] = math.nan
        if m[lay[L_FIX_OK + s]] == 0.0 or (s == 1 and fp[F_BEACON] == 0.0):
            continue
        d = measurement(s, x, m, lay, fp, H, y, r)
        matmul(P, H, NX6, d, NX6, PHt, True)
        matmul(H, PHt, d, d, NX6, S)
        for a in range(d):
            S[a, a] += r[a]
        if invert(S, d, Sinv, work) == SINGULAR:
            return SINGULAR
        e = 0.0
        for a in range(d):
            for b in range(d):
                e += y[a] * Sinv[a, b] * y[b]
        arrived[s], nis[s] = True, e
        for a in range(3):
            inno[s, a] = y[a]
        gate = fp[F_GATE2] if s == 0 else fp[F_GATE1] if s == 1 else math.inf
        used[s] = (not excluded[s]) and e <= gate
        if used[s]:
            joseph(x, P, H, y, r, d, PHt, Sinv, K, C)
    return OK


def nees_std(x: Any, P: Any, truth: Any, std: Any, A: Any, e: Any) -> Any:
    """The normalised estimation error squared of ``x`` against ``truth`` (the yaw error wrapped:
    :func:`shoal.sensing.ekf6.nees16`) and the standard deviations ``std`` (16; NaN for a negative variance);
    ``A`` (16, 16) and ``e`` (16,) scratch.  NaN for a singular ``P``."""
    n = NX6
    for i in range(n):
        std[i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
        e[i] = x[i] - truth[i]
        for j in range(n):
            A[i, j] = P[i, j]
    e[5] = wrap(e[5])
    b = e.copy()
    for c in range(n):  # solve A z = e by elimination with partial pivoting (A and e overwritten)
        piv = _pivot(A, c, n)
        if piv < 0:
            return math.nan
        if piv != c:
            for j in range(n):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
            e[c], e[piv] = e[piv], e[c]
        for i in range(c + 1, n):
            f = A[i, c] / A[c, c]
            if f != 0.0:
                for j in range(c, n):
                    A[i, j] -= f * A[c, j]
                e[i] -= f * e[c]
    for i in range(n - 1, -1, -1):
        t = e[i]
        for j in range(i + 1, n):
            t -= A[i, j] * e[j]
        e[i] = t / A[i, i]
    out = 0.0
    for i in range(n):
        out += b[i] * e[i]
    return out
