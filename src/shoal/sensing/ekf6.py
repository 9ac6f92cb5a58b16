"""Extended Kalman filter of a 6-DOF vehicle's navigation (one vehicle, numpy).

State (16): ``x = [x, y, z, phi, theta, psi, u, v, w, p, q, r, b_p, b_q, b_r, b_psi]``: NED
position, zyx Euler attitude, body velocity over ground, body angular rates, the gyros' biases
and the AHRS heading bias (the sensors' random walks, :mod:`shoal.sensing.sensors6`).  The
depth sensor's offset is not a state (zeroed at the surface; it has no walk).

Prediction (choice: kinematics, not the vehicle's hydrodynamic model).  The exact
kinematics of the pose, with velocities and rates as random walks::

    p' = R(Theta) v,   Theta' = T(Theta) omega,   v' = a_v + w_v,   omega' = a_w + w_w,   b' = w_b

discretised by forward Euler at the step (``F = I + dt df/dx`` at the prior, analytic
Jacobians of ``R(Theta) v`` and ``T(Theta) omega``).  ``a = (a_v, a_w)`` is an optional known
body acceleration input: zero gives the constant-velocity model;
:class:`shoal.sensing.navigation6.Navigation6` passes the vehicle model's acceleration at the
prior estimate under the measured actuators (model-aided), with its derivative by roll and
pitch (the restoring moments) in ``F``; its dependence on the velocity (damping, Coriolis) is
treated as an input, as the 3-DOF filter treats its model's.  The process noise is
white acceleration on ``v`` and ``omega`` (:attr:`Ekf6Params.velocity_psd`,
:attr:`~Ekf6Params.rate_psd`), a white velocity error on the position
(:attr:`~Ekf6Params.position_psd`) and the biases' walks (the sensors' intensities,
:meth:`Ekf6Params.matching`).  Euler angles are singular at ``theta = +-90`` degrees; the
REMUS' pitch is limited to 30 degrees by its autopilot.

Measurements, applied one after another each step in this order: the position fix ``(x, y)``
and the range ``|p - p_b|`` (both gated: an innovation whose ``y^T S^-1 y`` exceeds the
chi-square quantile :attr:`~Ekf6Params.gate_probability` of its dimension is rejected, the
fixes' outliers), the depth ``z``, the AHRS ``(phi, theta, psi + b_psi)`` (the yaw innovation
wrapped), the DVL ``(u, v, w)`` and the gyros ``omega + b_g``.  Joseph-form update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.models.navigation import wrap
from shoal.sensing import sensors6 as s6

FloatArray = NDArray[np.float64]

NX6 = 16
I_POS = (0, 1, 2)
I_ATT = (3, 4, 5)
I_VEL = (6, 7, 8)
I_RATE = (9, 10, 11)
I_BG = (12, 13, 14)
I_BPSI = 15
#: The filter's sensors, in update order, and their dimensions.
SENSORS6 = ("position", "range", "depth", "attitude", "dvl", "gyro")
DIMS6 = (2, 1, 1, 3, 3, 3)
#: The filter's bias walks are the sensors' times this factor (in intensity), as the 3-DOF filter's
#: (:data:`shoal.sensing.ekf.BIAS_WALK_MARGIN`): the heading bias and the yaw gyro's bias are seen only through
#: the track between fixes, and with the bare walks the filter was overconfident in yaw (normalised yaw error
#: 3.4-3.8, heading bias 3.4-3.8 on one of three 300 s runs).
BIAS_WALK_MARGIN = 1.5


def _positive(value: float, key: str, *, zero: bool = True) -> None:
    if not (math.isfinite(value) and (value >= 0.0 if zero else value > 0.0)):
        raise ScenarioError(f"must be a finite number {'>=' if zero else '>'} 0, got {value!r}", key=f"navigation6.{key}")


@dataclass(frozen=True)
class Ekf6Params:
    """Tuning of the 6-DOF navigation filter.

    Parameters
    ----------
    position_psd
        Spectral density of a white velocity error on ``x, y`` (m^2/s): what dead reckoning
        leaves unmodelled between fixes.
    depth_psd
        The same on ``z`` (m^2/s): small, as the vertical kinematics ``z' = R(Theta) v`` is
        measured at every step (DVL, AHRS); a larger value lets the filter follow a drifting
        depth sensor, which the FDI then does not see.
    velocity_psd
        Spectral density of the white acceleration driving ``u, v, w`` (m^2/s^3).
    rate_psd
        Spectral density of the white angular acceleration driving ``p, q, r`` (rad^2/s^3).
    gyro_bias_psd, heading_bias_psd
        The bias walks' spectral densities (rad^2/s^3, rad^2/s); :meth:`matching` takes the
        sensors' intensities times :data:`BIAS_WALK_MARGIN`.
    depth_sigma, roll_pitch_sigma, heading_sigma, rate_sigma, dvl_sigma, position_sigma, range_sigma
        Measurement standard deviations the filter assumes.
    beacon
        The range beacon's NED position (``None``: no ranges).
    gate_probability
        Chi-square gate of the position fix and the range (a larger innovation is rejected).
    initial_sigma
        Standard deviations of the initial estimate (16 states).
    """

    position_psd: float = 1e-4
    depth_psd: float = 1e-6
    velocity_psd: float = 3e-4
    rate_psd: float = 3e-5
    gyro_bias_psd: float = float((BIAS_WALK_MARGIN * 1e-6) ** 2)
    heading_bias_psd: float = float((BIAS_WALK_MARGIN * np.deg2rad(0.5) / 60.0) ** 2)
    depth_sigma: float = 0.02
    roll_pitch_sigma: float = float(np.deg2rad(0.25))
    heading_sigma: float = float(np.deg2rad(1.0))
    rate_sigma: float = 0.002
    dvl_sigma: float = 0.01
    position_sigma: float = 1.0
    range_sigma: float = 0.5
    beacon: tuple[float, float, float] | None = None
    gate_probability: float = 0.999
    initial_sigma: tuple[float, ...] = (1.0, 1.0, 0.05, 0.005, 0.005, 0.02, 0.02, 0.02, 0.02,
                                        0.005, 0.005, 0.005, 1e-4, 1e-4, 1e-4, 0.005)  # fmt: skip

    def __post_init__(self) -> None:
        for key in ("position_psd", "depth_psd", "velocity_psd", "rate_psd", "gyro_bias_psd", "heading_bias_psd"):
            _positive(getattr(self, key), key)
        for key in ("depth_sigma", "roll_pitch_sigma", "heading_sigma", "rate_sigma", "dvl_sigma", "position_sigma",
                    "range_sigma"):  # fmt: skip
            _positive(getattr(self, key), key, zero=False)
        p = self.gate_probability
        if not (math.isfinite(p) and 0.0 < p < 1.0):
            raise ScenarioError(f"must be a finite probability in (0, 1), got {p!r}", key="navigation6.gate_probability")
        if len(self.initial_sigma) != NX6:
            raise ScenarioError(f"must be {NX6} numbers, got {len(self.initial_sigma)}", key="navigation6.initial_sigma")
        for v in self.initial_sigma:
            _positive(float(v), "initial_sigma", zero=False)

    @classmethod
    def matching(cls, suite: s6.SensorSuite6, **tuning: float) -> Ekf6Params:
        """The filter matched to ``suite``: its noise levels, bias walks and beacon (other fields from ``tuning``)."""
        a = suite.ahrs
        return cls(
            gyro_bias_psd=(BIAS_WALK_MARGIN * a.rate_bias_walk_rad_s_per_sqrt_s) ** 2,
            heading_bias_psd=(BIAS_WALK_MARGIN * a.heading_bias_walk_rad_per_sqrt_s) ** 2,
            depth_sigma=suite.depth.sigma_m,
            roll_pitch_sigma=a.roll_pitch_sigma_rad,
            heading_sigma=a.heading_sigma_rad,
            rate_sigma=a.rate_sigma_rad_s,
            dvl_sigma=suite.dvl.sigma_mps,
            position_sigma=suite.position.sigma_m,
            range_sigma=suite.range.sigma_m,
            beacon=suite.range.beacon,
            **tuning,  # type: ignore[arg-type]
        )

    def process_psd(self) -> FloatArray:
        """The diagonal of the continuous process noise (16)."""
        q = np.zeros(NX6)
        q[0:2] = self.position_psd
        q[2] = self.depth_psd
        q[list(I_VEL)] = self.velocity_psd
        q[list(I_RATE)] = self.rate_psd
        q[list(I_BG)] = self.gyro_bias_psd
        q[I_BPSI] = self.heading_bias_psd
        return q

    def gates(self) -> tuple[float, float]:
        """The chi-square gates of 2 (fix) and 1 (range) degrees of freedom."""
        from shoal.math import chi2  # scipy.stats.chi2's numbers without importing scipy.stats (~0.6 s)

        return float(chi2.ppf(self.gate_probability, 2)), float(chi2.ppf(self.gate_probability, 1))


#: Where the filter's values and arrival flags are in the measurement vector (:mod:`shoal.sensing.sensors6`), in
#: the order of the compiled filter's ``L_*`` offsets (:mod:`shoal.models.navigation6`).
FILTER_LAYOUT = np.array(
    [s6.M6_X, s6.M6_Y, s6.M6_RANGE, s6.M6_Z, s6.M6_ROLL, s6.M6_PITCH, s6.M6_YAW, s6.M6_U, s6.M6_P,
     s6.M6_FIX_OK, s6.M6_RANGE_OK, s6.M6_Z_OK, s6.M6_ATT_OK, s6.M6_VEL_OK, s6.M6_RATE_OK],
    dtype=np.int64,
)  # fmt: skip


def filter_numbers(p: Ekf6Params, gates: tuple[float, float]) -> FloatArray:
    """The filter's numbers as the compiled filter reads them (the ``F_*`` row of :mod:`shoal.models.navigation6`):
    the measurement standard deviations, the beacon (a flag and its position) and the gates."""
    b = p.beacon if p.beacon is not None else (0.0, 0.0, 0.0)
    row = [p.position_sigma, p.range_sigma, p.depth_sigma, p.roll_pitch_sigma, p.heading_sigma, p.dvl_sigma,
           p.rate_sigma, 0.0 if p.beacon is None else 1.0, *b, *gates]  # fmt: skip
    return np.array([float(v) for v in row], dtype=np.float64)


def _rotations(phi: float, theta: float, psi: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``R`` and its derivatives by ``phi``, ``theta``, ``psi`` (zyx, body -> NED)."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cf, -sf], [0.0, sf, cf]])
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    drx = np.array([[0.0, 0.0, 0.0], [0.0, -sf, -cf], [0.0, cf, -sf]])
    dry = np.array([[-st, 0.0, ct], [0.0, 0.0, 0.0], [-ct, 0.0, -st]])
    drz = np.array([[-sp, -cp, 0.0], [cp, -sp, 0.0], [0.0, 0.0, 0.0]])
    rzy = rz @ ry
    return rzy @ rx, rz @ dry @ rx, drz @ ry @ rx, rzy @ drx


def _t_matrix(phi: float, theta: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``T(Theta)`` (eq. 2.41) and its derivatives by ``phi`` and ``theta``."""
    cf, sf, ct, tt = math.cos(phi), math.sin(phi), math.cos(theta), math.tan(theta)
    sec = 1.0 / ct
    t = np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf * sec, cf * sec]])
    dphi = np.array([[0.0, cf * tt, -sf * tt], [0.0, -sf, -cf], [0.0, cf * sec, -sf * sec]])
    dth = np.array([[0.0, sf * sec * sec, cf * sec * sec], [0.0, 0.0, 0.0], [0.0, sf * tt * sec, cf * tt * sec]])
    return t, dphi, dth


def ekf6_init(truth: FloatArray, params: Ekf6Params, initial_draw: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The initial estimate: ``truth`` (16) plus ``initial_sigma`` times the keyed standard normal draws, and ``P0``."""
    sig = np.asarray(params.initial_sigma, dtype=float)
    x = np.asarray(truth, dtype=float) + sig * np.asarray(initial_draw, dtype=float)[:NX6]
    x[5] = wrap(x[5])
    return x, np.diag(sig**2)


def ekf6_predict(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    q: FloatArray,
    accel: FloatArray | None = None,
    accel_jacobian: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """One prediction step of ``dt`` with the process-noise densities ``q`` (16) and an optional body acceleration (6).

    ``accel_jacobian`` (6, 16): the acceleration's derivative by the states where it is modelled
    (added to ``F``'s velocity rows); ``None``: the acceleration is a pure input.
    """
    phi, theta, psi = float(x[3]), float(x[4]), float(x[5])
    rot, dr_th, dr_psi, dr_phi = _rotations(phi, theta, psi)
    tm, dt_phi, dt_th = _t_matrix(phi, theta)
    v, w = x[6:9], x[9:12]
    xn = x.copy()
    xn[0:3] += dt * (rot @ v)
    xn[3:6] += dt * (tm @ w)
    if accel is not None:
        xn[6:12] += dt * np.asarray(accel, dtype=float)
    xn[5] = wrap(xn[5])
    F = np.eye(NX6)
    F[0:3, 3] += dt * (dr_phi @ v)
    F[0:3, 4] += dt * (dr_th @ v)
    F[0:3, 5] += dt * (dr_psi @ v)
    F[0:3, 6:9] = dt * rot
    F[3:6, 3] += dt * (dt_phi @ w)
    F[3:6, 4] += dt * (dt_th @ w)
    F[3:6, 9:12] = dt * tm
    if accel_jacobian is not None:
        F[6:12, :] += dt * np.asarray(accel_jacobian, dtype=float)
    Pn = F @ P @ F.T
    Pn[np.diag_indices(NX6)] += q * dt
    return xn, Pn


class Update(NamedTuple):
    """One sensor's update: its innovation (padded to 3), normalised innovation squared, whether it was used."""

    innovation: FloatArray
    nis: float
    used: bool


def _joseph(x: FloatArray, P: FloatArray, H: FloatArray, y: FloatArray, Rm: FloatArray) -> tuple[FloatArray, FloatArray]:
    PHt = P @ H.T
    S = H @ PHt + Rm
    K = np.linalg.solve(S, PHt.T).T
    x1 = x + K @ y
    x1[5] = wrap(x1[5])
    A = np.eye(NX6) - K @ H
    return x1, A @ P @ A.T + K @ Rm @ K.T


def measurement_model(name: str, x: FloatArray, m: FloatArray, params: Ekf6Params) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(H, innovation, R)`` of sensor ``name`` at the estimate ``x`` for the measurement vector ``m``."""
    p = params
    if name == "position":
        H = np.zeros((2, NX6))
        H[0, 0] = H[1, 1] = 1.0
        return H, np.array([m[s6.M6_X] - x[0], m[s6.M6_Y] - x[1]]), np.eye(2) * p.position_sigma**2
    if name == "range":
        b = np.asarray(p.beacon, dtype=float)
        d = x[0:3] - b
        rng = max(float(np.linalg.norm(d)), 1e-6)
        H = np.zeros((1, NX6))
        H[0, 0:3] = d / rng
        return H, np.array([m[s6.M6_RANGE] - rng]), np.array([[p.range_sigma**2]])
    if name == "depth":
        H = np.zeros((1, NX6))
        H[0, 2] = 1.0
        return H, np.array([m[s6.M6_Z] - x[2]]), np.array([[p.depth_sigma**2]])
    if name == "attitude":
        H = np.zeros((3, NX6))
        H[0, 3] = H[1, 4] = H[2, 5] = H[2, I_BPSI] = 1.0
        y = np.array([m[s6.M6_ROLL] - x[3], m[s6.M6_PITCH] - x[4], wrap(m[s6.M6_YAW] - x[5] - x[I_BPSI])])
        rp, hd = p.roll_pitch_sigma**2, p.heading_sigma**2
        return H, y, np.diag([rp, rp, hd])
    if name == "dvl":
        H = np.zeros((3, NX6))
        H[0, 6] = H[1, 7] = H[2, 8] = 1.0
        return H, m[s6.M6_U : s6.M6_W + 1] - x[6:9], np.eye(3) * p.dvl_sigma**2
    H = np.zeros((3, NX6))
    for i in range(3):
        H[i, 9 + i] = H[i, 12 + i] = 1.0
    return H, m[s6.M6_P : s6.M6_R + 1] - x[9:12] - x[12:15], np.eye(3) * p.rate_sigma**2


#: Each filter sensor's arrival flag in the measurement vector.
ARRIVAL = {"position": s6.M6_FIX_OK, "range": s6.M6_RANGE_OK, "depth": s6.M6_Z_OK, "attitude": s6.M6_ATT_OK,
           "dvl": s6.M6_VEL_OK, "gyro": s6.M6_RATE_OK}  # fmt: skip


def ekf6_update(
    x: FloatArray,
    P: FloatArray,
    m: FloatArray,
    params: Ekf6Params,
    excluded: frozenset[str] = frozenset(),
    gates: tuple[float, float] | None = None,
) -> tuple[FloatArray, FloatArray, dict[str, Update]]:
    """Every arrived measurement of ``m`` in the order of :data:`SENSORS6`, except the ``excluded`` sensors.

    ``gates``: :meth:`Ekf6Params.gates`, computed once per run by the caller (or here).

    Returns the posterior and, per sensor that arrived, its :class:`Update` (the innovation
    and NIS against the prior of that update; ``used`` False where gated out or excluded).
    """
    gate2, gate1 = gates if gates is not None else params.gates()
    out: dict[str, Update] = {}
    for name in SENSORS6:
        if m[ARRIVAL[name]] == 0.0 or (name == "range" and params.beacon is None):
            continue
        H, y, Rm = measurement_model(name, x, m, params)
        S = H @ P @ H.T + Rm
        nis = float(y @ np.linalg.solve(S, y))
        pad = np.zeros(3)
        pad[: y.size] = y
        gate = gate2 if name == "position" else gate1 if name == "range" else math.inf
        used = name not in excluded and nis <= gate
        out[name] = Update(pad, nis, used)
        if used:
            x, P = _joseph(x, P, H, y, Rm)
    return x, P, out


def truth16(eta: FloatArray, nu: FloatArray, state: s6.SensorState6) -> FloatArray:
    """The true value of the filter's 16 states: pose, velocity, the sensors' biases this step."""
    return np.concatenate([np.asarray(eta, dtype=float), np.asarray(nu, dtype=float),
                           np.asarray(state.rate_bias, dtype=float), [state.heading_bias]])  # fmt: skip


def nees16(x: FloatArray, P: FloatArray, truth: FloatArray) -> float:
    """The normalised estimation error squared of one estimate (the yaw error wrapped)."""
    e = np.asarray(x - truth, dtype=float)
    e[5] = wrap(e[5])
    return float(e @ np.linalg.solve(P, e))
