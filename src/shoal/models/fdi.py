"""The computed FDI's table arithmetic: the threshold's bounds and the decisions' summary, on plain arrays.

The formulas of :mod:`shoal.diagnosis.thresholds` (derived there and in docs/fdi.md) and of
:func:`shoal.diagnosis.observer.summarize`, written once on the model's matrices: ``M``,
``M_inv``, ``D`` (N, 3, 3) and the quadratic-damping coefficients ``q`` (N, 9) of
:mod:`shoal.models.fossen3`, the FDI's tuning as numbers.  The domain functions call these
with a :class:`~shoal.vehicles.model.FleetModel`'s arrays; the compiled engines with the
values of the blocks' kernel records (``"vehicle.fossen3"``, ``"fdi.observer"``).  Numpy
functions on whole tables (run once per run, before the loop), not the elementwise model
functions the kernels inline.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# (coefficient index, row, factor a in |a|, factor b) of the quadratic damping q |a| b; 0 u, 1 v, 2 r.
QUADRATIC_TERMS = ((0, 0, 0, 0), (1, 1, 1, 1), (2, 1, 2, 1), (3, 1, 1, 2), (4, 1, 2, 2),
                   (5, 2, 1, 1), (6, 2, 2, 1), (7, 2, 1, 2), (8, 2, 2, 2))  # fmt: skip


def uncertainty_bound_body(M: FloatArray, rho: FloatArray, frame: str = "earth_acceleration") -> FloatArray:
    """Body-force bound (N, 3) of the uncertainty with bound ``rho`` (N, 3); ``M`` (N, 3, 3) the mass matrices.

    ``frame="body_force"`` returns ``rho`` itself; ``"earth_acceleration"`` (thesis 3.7)
    gives ``sum_j |M_ij| rho'_j`` with ``rho' = [hypot(rho_x, rho_y)] * 2 + [rho_psi]``.
    """
    rho = np.asarray(rho, dtype=float)
    if frame == "body_force":
        return rho.copy()
    h = np.hypot(rho[..., 0], rho[..., 1])
    rp = np.stack([h, h, rho[..., 2]], axis=-1)
    return np.einsum("nij,...nj->...ni", np.abs(M), rp)


def current_bound_body(
    M: FloatArray, D: FloatArray, q: FloatArray, current_max: float, speed_max: float, yaw_rate_max: float
) -> FloatArray:
    """Bound (N, 3) on the force discrepancy an unknown current of speed <= ``current_max`` makes."""
    vc, U, rm = float(current_max), float(speed_max), float(yaw_rate_max)
    out = vc * (np.abs(D[:, :, 0]) + np.abs(D[:, :, 1]))
    m11, m22, m23 = M[:, 0, 0], M[:, 1, 1], M[:, 1, 2]
    out[:, 0] += m22 * vc * rm
    out[:, 1] += m11 * vc * rm
    out[:, 2] += np.abs(m22 - m11) * (2 * U * vc + vc * vc) + np.abs(m23) * rm * vc
    out += rm * vc * (np.abs(M[:, :, 0]) + np.abs(M[:, :, 1]))
    size = (U + vc, U + vc, rm)
    delta = (vc, vc, 0.0)
    for idx, row, fa, fb in QUADRATIC_TERMS:
        out[:, row] += np.abs(q[:, idx]) * (delta[fa] * size[fb] + size[fa] * delta[fb])
    return out


def jacobian_bound(M: FloatArray, D: FloatArray, q: FloatArray, speed_max: float, yaw_rate_max: float) -> FloatArray:
    """Entry-wise bound (N, 3, 3) on ``d(C(nu) nu + D(nu) nu)/d nu`` for ``|u|, |v| <= U``, ``|r| <= r_max``."""
    U, rm = float(speed_max), float(yaw_rate_max)
    m11, m22, m23 = M[:, 0, 0], M[:, 1, 1], np.abs(M[:, 1, 2])
    dm = np.abs(m22 - m11)
    J = np.abs(D).copy()
    J[:, 0, 1] += m22 * rm
    J[:, 0, 2] += m22 * U + 2 * m23 * rm
    J[:, 1, 0] += m11 * rm
    J[:, 1, 2] += m11 * U
    J[:, 2, 0] += dm * U + m23 * rm
    J[:, 2, 1] += dm * U
    J[:, 2, 2] += m23 * U
    size = (U, U, rm)
    qa = np.abs(q)
    for idx, row, fa, fb in QUADRATIC_TERMS:
        J[:, row, fa] += qa[:, idx] * size[fb]
        J[:, row, fb] += qa[:, idx] * size[fa]
    return J


def hessian_bound(M: FloatArray, q: FloatArray) -> FloatArray:
    """Per-row bound (N, 3) on the second derivatives of ``C(nu) nu + D(nu) nu`` (sum of |entries|)."""
    m11, m22, m23 = M[:, 0, 0], M[:, 1, 1], np.abs(M[:, 1, 2])
    h = np.stack([2 * m22 + 2 * m23, 2 * m11, 2 * np.abs(m22 - m11) + 2 * m23], axis=-1)
    qa = np.abs(q)
    for idx, row, _fa, _fb in QUADRATIC_TERMS:
        h[:, row] += 2 * qa[:, idx]
    return h


def impulse_responses(
    a: FloatArray, bgain: FloatArray, beta: float, dt: float, M: FloatArray, jacobian: FloatArray, n_steps: int
) -> FloatArray:
    """h[k, n, i, j]: response of r_s component i of agent n to a unit noise sample on nu_j at step 0.

    ``a``, ``bgain``: the observer's Tustin coefficients (3,); ``beta``: the smoothing coefficient.
    """
    N = M.shape[0]
    h = np.zeros((n_steps, N, 3, 3))
    r = np.zeros((N, 3, 3))
    rs = np.zeros((N, 3, 3))
    D = jacobian
    for k in range(n_steps):
        # noise n_0 = e_j enters the steps 0 -> 1 (as n_{k+1}) and 1 -> 2 (as n_k)
        if k == 0:
            drive = (M + 0.5 * dt * D) / dt
        elif k == 1:
            drive = (-M + 0.5 * dt * D) / dt
        else:
            drive = np.zeros_like(M)
        r = a[None, :, None] * r + bgain[None, :, None] * drive
        rs = rs + beta * (r - rs)
        h[k] = rs
    return h


def noise_sigma(
    a: FloatArray, bgain: FloatArray, beta: float, dt: float, min_gain: float, smoothing_time: float,
    M: FloatArray, jacobian: FloatArray, sigma_nu: Any,
) -> FloatArray:  # fmt: skip
    """Stationary standard deviation (N, 3) of the smoothed residual for white noise ``sigma_nu`` (3,) or (N, 3).

    ``jacobian``: :func:`jacobian_bound` at the design speeds; ``min_gain``: the smallest observer bandwidth.
    """
    horizon = int(np.ceil(20.0 * (1.0 / min_gain + smoothing_time) / dt)) + 2
    h = impulse_responses(a, bgain, beta, dt, M, jacobian, horizon)
    s2 = np.broadcast_to(np.asarray(sigma_nu, dtype=float) ** 2, (M.shape[0], 3))
    return np.sqrt(np.einsum("knij,nj->ni", h * h, s2))


def first_detection(detected_at: FloatArray) -> FloatArray:
    """Per agent (N,): the first alarm time over its actuators' ``detected_at`` (N, 3), NaN without one."""
    isolated = ~np.isnan(detected_at)
    any_alarm = isolated.any(axis=1)
    out: FloatArray = np.where(any_alarm, np.nanmin(np.where(isolated, detected_at, np.inf), axis=1), np.nan)
    return out


def estimator_metadata(
    detected_at: FloatArray, k_hat: FloatArray, seconds: float, fdi_dt: float, max_ratio: FloatArray
) -> dict[str, object]:
    """The computed FDI's entries of ``Result.metadata``: its decisions, as plain lists.

    ``detected_at``, ``k_hat`` (N, 3): the FDI's final alarm times (NaN: none) and RLS estimates;
    ``seconds``: the time it ran (for the false-alarm rate); ``fdi_dt``: its period;
    ``max_ratio``: the largest residual-to-threshold ratio per actuator.
    """
    first = first_detection(detected_at)
    out: dict[str, object] = {"fdi_source": "estimator"}
    detected = np.asarray(first, dtype=float)
    if np.any(np.isfinite(detected)):
        # the recovery time counts from the estimator's own flags (per agent), not the FDI model's t_c
        out["t_detect"] = float(np.nanmin(detected))
        out["t_detect_agents"] = _plain(detected)
    out["fdi_detected_at"] = _plain(first)
    out["fdi_isolated_at"] = _plain(np.array(detected_at, dtype=float))
    out["fdi_severity"] = _plain(np.clip(1.0 - k_hat, -1.0, 2.0))
    out["fdi_hours"] = float(seconds / 3600.0)
    out["fdi_dt"] = float(fdi_dt)
    out["fdi_max_ratio"] = _plain(max_ratio)
    return out


def _plain(a: FloatArray) -> list[Any]:
    """A float array as nested lists of Python floats (NaN kept)."""
    out: list[Any] = np.asarray(a, dtype=float).tolist()
    return out
