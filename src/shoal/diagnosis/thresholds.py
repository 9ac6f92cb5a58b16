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
from shoal.models import fdi as fdi_model
from shoal.vehicles.model import FleetModel

FloatArray = NDArray[np.float64]


def uncertainty_bound_body(fleet: FleetModel, rho: FloatArray, frame: str = "earth_acceleration") -> FloatArray:
    """Body-force bound (N, 3) of the uncertainty with bound ``rho`` (N, 3).

    ``frame="body_force"`` returns ``rho`` itself; ``"earth_acceleration"`` (thesis 3.7)
    gives ``sum_j |M_ij| rho'_j`` with ``rho' = [hypot(rho_x, rho_y)] * 2 + [rho_psi]``
    (:func:`shoal.models.fdi.uncertainty_bound_body`).
    """
    return fdi_model.uncertainty_bound_body(fleet.M, rho, frame)


def current_bound_body(fleet: FleetModel, current_max: float, speed_max: float, yaw_rate_max: float) -> FloatArray:
    """Bound (N, 3) on the force discrepancy an unknown current of speed <= ``current_max`` makes."""
    return fdi_model.current_bound_body(fleet.M, fleet.D, fleet.quadratic, current_max, speed_max, yaw_rate_max)


def jacobian_bound(fleet: FleetModel, speed_max: float, yaw_rate_max: float) -> FloatArray:
    """Entry-wise bound (N, 3, 3) on ``d(C(nu) nu + D(nu) nu)/d nu`` for ``|u|, |v| <= U``, ``|r| <= r_max``."""
    return fdi_model.jacobian_bound(fleet.M, fleet.D, fleet.quadratic, speed_max, yaw_rate_max)


def hessian_bound(fleet: FleetModel) -> FloatArray:
    """Per-row bound (N, 3) on the second derivatives of ``C(nu) nu + D(nu) nu`` (sum of |entries|)."""
    return fdi_model.hessian_bound(fleet.M, fleet.quadratic)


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
    return fdi_model.impulse_responses(a, bgain, params.beta, params.dt, fleet.M, jacobian, n_steps)


def noise_sigma(
    params: FdiParams, fleet: FleetModel, sigma_nu: FloatArray, speed_max: float = 0.0, yaw_rate_max: float = 0.0
) -> FloatArray:
    """Stationary standard deviation (N, 3) of the smoothed residual for white noise ``sigma_nu`` (3,) or (N, 3).

    ``speed_max`` and ``yaw_rate_max`` bound the Jacobian of the model force (0: linear damping only).
    """
    a, bgain = params.tustin
    J = jacobian_bound(fleet, speed_max, yaw_rate_max)
    return fdi_model.noise_sigma(a, bgain, params.beta, params.dt, min(params.gain), params.smoothing_time, fleet.M, J, sigma_nu)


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
