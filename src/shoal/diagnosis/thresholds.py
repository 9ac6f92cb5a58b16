r"""Thresholds of the computed FDI and the detection time they imply.

Derivation (docs/fdi.md gives it in full).  Without a fault the observer's residual is
``r = F(e)`` where ``F`` is the cascade of the observer low-pass ``K/(s+K)`` and the
smoothing low-pass ``1/(T_s s + 1)``, and the discrepancy ``e`` has three parts:

1. model uncertainty: ``|Delta_i| <= rho_i`` (thesis eq. 2.2.6 / sec. 3.7).  For the
   earth-frame *acceleration* uncertainty of sec. 3.7 the body-frame force is
   ``M R(psi)^T Delta_eta``; a rotation keeps the horizontal norm, so
   ``|(R^T Delta_eta)_{1,2}| <= hypot(rho_x, rho_y)`` and
   ``|(M R^T Delta_eta)_i| <= sum_j |M_ij| rho'_j`` (:func:`uncertainty_bound_body`);
2. the current, unknown to the observer, which uses the ground velocity ``nu`` in the
   still-water model while the plant runs on ``nu_r = nu - nu_c`` (Fossen 2011, ch. 10).
   With ``|nu_c,j| <= V_c`` (j = u, v), ``|u|, |v| <= U``, ``|r| <= r_max``:

   * linear damping: ``|D (nu - nu_r)|_i <= V_c (|D_i1| + |D_i2|)``;
   * Coriolis, from eq. (2.2.10): ``|C(nu) nu - C(nu_r) nu_r| <= [m22 V_c r_max,
     m11 V_c r_max, |m22 - m11| (2 U V_c + V_c^2) + |m23| r_max V_c]``;
   * quadratic damping ``q |a| b``: ``|q| (dA B + A dB)`` with the speed bounds above,
     ``dA = dB = V_c`` for u and v and 0 for r;
   * the body-frame current turning with the vehicle, ``M d(nu_c)/dt``:
     ``sum_j |M_ij| r_max V_c`` over j = u, v

   (:func:`current_bound_body`);
3. discretisation: the observer integrates ``c(nu) = C(nu) nu + D(nu) nu`` with the
   trapezoidal rule, whose error per step is ``dt^3 / 12 |c''|``; within a step the thrust
   is constant, so ``nu'' = -M^-1 J nu'`` and ``|c''| <= |J| |M^-1| |J| |a| + h |a|^2`` with
   ``J`` the Jacobian of ``c`` bounded at the speed bounds, ``h`` its Hessian bound and
   ``a = M^-1 (tau_cmd - c(nu))`` the acceleration.  The bound on the drive is
   ``dt^2 / 12`` times that, computed each step from known signals
   (:func:`discretisation_bound`);
4. sensor noise: white noise ``n`` of standard deviation ``sigma_j`` on the measured
   ``nu`` enters the discrete residual as ``K (M (n_{k+1} - n_k) + dt/2 J (n_k + n_{k+1}))``
   (linearised, ``J`` bounded entry-wise as above) and leaves ``r_s`` with a stationary
   standard deviation ``sigma_r,i = sqrt(sum_j sigma_j^2 sum_k h_ij[k]^2)``, ``h`` the impulse
   response of the two discrete filters (:func:`noise_sigma`).

Parts 1 to 3 are deterministic bounds; ``F`` has a non-negative impulse response of unit
area, so ``|F(e_1 + e_2)| <= F(b_1 + b_2)``: the observer filters the bound with the same
filters.  Part 3 is Gaussian: ``J_noise = n_sigma sigma_r`` (5 sigma: a per-sample tail
probability of 5.7e-7, before the confirmation counter).  The threshold is
``J = F(b_1 + b_2 + b_3) + n_sigma sigma_r + floor``.

Implied detection time.  A step fault force ``f`` on actuator j at ``t_F`` (e.g. a loss of
effectiveness ``s`` under a constant command ``tau``: ``f = -s tau``) drives
``|r_s| = |f| g(t - t_F)`` with ``g`` the step response of ``F``, in continuous time
``g(t) = 1 - (K T_s e^{-t/T_s} - e^{-K t}) / (K T_s - 1)``.  The alarm comes
``confirm_steps - 1`` steps after ``|f| g = J``; a fault with ``|f| <= J`` is never detected.
:func:`implied_detection_time` evaluates this on the discrete filters.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shoal.diagnosis.observer import FdiParams
from shoal.vehicles.model import FleetModel

FloatArray = NDArray[np.float64]

# (coefficient index, row, factor a in |a|, factor b) of the quadratic damping q |a| b; 0 u, 1 v, 2 r.
_QUADRATIC_TERMS = ((0, 0, 0, 0), (1, 1, 1, 1), (2, 1, 2, 1), (3, 1, 1, 2), (4, 1, 2, 2),
                    (5, 2, 1, 1), (6, 2, 2, 1), (7, 2, 1, 2), (8, 2, 2, 2))  # fmt: skip


def uncertainty_bound_body(fleet: FleetModel, rho: FloatArray, frame: str = "earth_acceleration") -> FloatArray:
    """Body-force bound (N, 3) of the uncertainty with bound ``rho`` (N, 3).

    ``frame="body_force"`` returns ``rho`` itself; ``"earth_acceleration"`` (thesis 3.7)
    gives ``sum_j |M_ij| rho'_j`` with ``rho' = [hypot(rho_x, rho_y)] * 2 + [rho_psi]``.
    """
    rho = np.asarray(rho, dtype=float)
    if frame == "body_force":
        return rho.copy()
    h = np.hypot(rho[..., 0], rho[..., 1])
    rp = np.stack([h, h, rho[..., 2]], axis=-1)
    return np.einsum("nij,...nj->...ni", np.abs(fleet.M), rp)


def current_bound_body(fleet: FleetModel, current_max: float, speed_max: float, yaw_rate_max: float) -> FloatArray:
    """Bound (N, 3) on the force discrepancy an unknown current of speed <= ``current_max`` makes."""
    vc, U, rm = float(current_max), float(speed_max), float(yaw_rate_max)
    M, D, q = fleet.M, fleet.D, fleet.quadratic
    out = vc * (np.abs(D[:, :, 0]) + np.abs(D[:, :, 1]))
    m11, m22, m23 = M[:, 0, 0], M[:, 1, 1], M[:, 1, 2]
    out[:, 0] += m22 * vc * rm
    out[:, 1] += m11 * vc * rm
    out[:, 2] += np.abs(m22 - m11) * (2 * U * vc + vc * vc) + np.abs(m23) * rm * vc
    out += rm * vc * (np.abs(M[:, :, 0]) + np.abs(M[:, :, 1]))
    size = (U + vc, U + vc, rm)
    delta = (vc, vc, 0.0)
    for idx, row, fa, fb in _QUADRATIC_TERMS:
        out[:, row] += np.abs(q[:, idx]) * (delta[fa] * size[fb] + size[fa] * delta[fb])
    return out


def jacobian_bound(fleet: FleetModel, speed_max: float, yaw_rate_max: float) -> FloatArray:
    """Entry-wise bound (N, 3, 3) on ``d(C(nu) nu + D(nu) nu)/d nu`` for ``|u|, |v| <= U``, ``|r| <= r_max``."""
    U, rm = float(speed_max), float(yaw_rate_max)
    M = fleet.M
    m11, m22, m23 = M[:, 0, 0], M[:, 1, 1], np.abs(M[:, 1, 2])
    dm = np.abs(m22 - m11)
    J = np.abs(fleet.D).copy()
    J[:, 0, 1] += m22 * rm
    J[:, 0, 2] += m22 * U + 2 * m23 * rm
    J[:, 1, 0] += m11 * rm
    J[:, 1, 2] += m11 * U
    J[:, 2, 0] += dm * U + m23 * rm
    J[:, 2, 1] += dm * U
    J[:, 2, 2] += m23 * U
    size = (U, U, rm)
    q = np.abs(fleet.quadratic)
    for idx, row, fa, fb in _QUADRATIC_TERMS:
        J[:, row, fa] += q[:, idx] * size[fb]
        J[:, row, fb] += q[:, idx] * size[fa]
    return J


def hessian_bound(fleet: FleetModel) -> FloatArray:
    """Per-row bound (N, 3) on the second derivatives of ``C(nu) nu + D(nu) nu`` (sum of |entries|)."""
    M = fleet.M
    m11, m22, m23 = M[:, 0, 0], M[:, 1, 1], np.abs(M[:, 1, 2])
    h = np.stack([2 * m22 + 2 * m23, 2 * m11, 2 * np.abs(m22 - m11) + 2 * m23], axis=-1)
    q = np.abs(fleet.quadratic)
    for idx, row, _fa, _fb in _QUADRATIC_TERMS:
        h[:, row] += 2 * q[:, idx]
    return h


def discretisation_bound(
    params: FdiParams, fleet: FleetModel, jacobian: FloatArray, hessian: FloatArray, nu: FloatArray, tau_cmd: FloatArray
) -> FloatArray:
    """Bound (N, 3) on the trapezoidal-rule error of the observer's drive over one step."""
    c = fleet.coriolis_times_nu(nu) + fleet.damping_times(nu, nu)
    acc = np.abs(fleet.mass_inv_times(np.asarray(tau_cmd, dtype=float) - c))
    JMinv = np.einsum("nij,njk->nik", jacobian, np.abs(fleet.M_inv))
    second = np.einsum("nij,njk,nk->ni", JMinv, jacobian, acc) + hessian * np.sum(acc, axis=-1, keepdims=True) ** 2
    return params.dt**2 / 12.0 * second


def _impulse_responses(params: FdiParams, fleet: FleetModel, n_steps: int, jacobian: FloatArray) -> FloatArray:
    """h[k, n, i, j]: response of r_s component i of agent n to a unit noise sample on nu_j at step 0."""
    a, bgain = params.tustin
    beta = params.beta
    dt = params.dt
    N = fleet.n_agents
    h = np.zeros((n_steps, N, 3, 3))
    r = np.zeros((N, 3, 3))
    rs = np.zeros((N, 3, 3))
    M, D = fleet.M, jacobian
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
    params: FdiParams, fleet: FleetModel, sigma_nu: FloatArray, speed_max: float = 0.0, yaw_rate_max: float = 0.0
) -> FloatArray:
    """Stationary standard deviation (N, 3) of the smoothed residual for white noise ``sigma_nu`` (3,) or (N, 3).

    ``speed_max`` and ``yaw_rate_max`` bound the Jacobian of the model force (0: linear damping only).
    """
    horizon = int(np.ceil(20.0 * (1.0 / min(params.gain) + params.smoothing_time) / params.dt)) + 2
    h = _impulse_responses(params, fleet, horizon, jacobian_bound(fleet, speed_max, yaw_rate_max))
    s2 = np.broadcast_to(np.asarray(sigma_nu, dtype=float) ** 2, (fleet.n_agents, 3))
    return np.sqrt(np.einsum("knij,nj->ni", h * h, s2))


def implied_detection_time(
    params: FdiParams, fault_force: FloatArray, threshold: FloatArray, horizon: float = 600.0
) -> FloatArray:
    """Time (s) after onset at which a step fault force is confirmed, per DOF; inf if never.

    Parameters
    ----------
    params
        The FDI.
    fault_force
        ``|f|`` (..., 3).
    threshold
        ``J`` (..., 3), constant.
    horizon
        Longest time (s) looked at.
    """
    a, bgain = params.tustin
    f = np.abs(np.asarray(fault_force, dtype=float))
    J = np.asarray(threshold, dtype=float)
    shape = np.broadcast_shapes(f.shape, J.shape)
    r = np.zeros(shape)
    rs = np.zeros(shape)
    first = np.full(shape, np.inf)
    for k in range(int(np.ceil(horizon / params.dt))):
        r = a * r + bgain * f
        rs = rs + params.beta * (r - rs)
        hit = (rs > J) & np.isinf(first)
        first = np.where(hit, (k + 1) * params.dt, first)
        if np.all(np.isfinite(first)):
            break
    return first + (params.confirm_steps - 1) * params.dt
