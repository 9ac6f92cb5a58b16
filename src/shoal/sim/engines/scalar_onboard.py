"""The on-board blocks of :mod:`shoal.sim.onboard` inside the compiled scalar kernel.

The numpy engine drives :class:`~shoal.sim.onboard.OnboardRun`; this module does the same
with scalar loops in the kernel of :mod:`shoal.sim.engines.scalar_kernel`, on arrays prepared here from
the very objects the numpy engine uses, so the two engines give the same run:

* the current (``[current]``): a constant or depth-sheared field becomes one earth-frame
  velocity per agent, evaluated by the field itself; the Gauss-Markov process is sampled
  on the step grid up front (:func:`~shoal.environment.currents.sample_gauss_markov`, the
  same seeded draws) and held per step exactly as
  :class:`~shoal.environment.currents.GaussMarkovSeries` holds it.  The plant runs on the
  relative velocity and a known current adds its feed-forward to the command, both by the
  functions of :mod:`shoal.models.current`;
* the sensors and the navigation filter (``[sensing]``): the draws are those of
  :func:`~shoal.sensing.sensors.draw_sensor_noise` (made up front, passed in); the
  measurements use :mod:`shoal.models.sensors`, the EKF :mod:`shoal.models.navigation`,
  with the gates and the bottom-lock chain of :mod:`shoal.sensing`.  The controller
  computes from the estimate held over the step, as in the numpy engine.

* the computed FDI (``[fdi] source = "estimator"``): the observer, decision logic and
  severity of :func:`shoal.diagnosis.observer.fdi_step` and its threshold's per-step bounds
  (uncertainty, current, discretisation) every ``m`` steps, its decisions written into the
  kernel's FDI report arrays (the controller's only knowledge of faults, as ``LiveFDI``).

Not here: an ``expression`` current; :func:`unsupported_reason` names it.  With a
communication network as well, the controllers' messages are computed from the navigation
estimate and the links' ranges from the true positions, as in the numpy engine
(``scalar_network._n_exchange``).

The kernel functions (``_o_*``) are plain Python here; :func:`shoal.sim.engines.scalar_kernel._build_kernel`
compiles them with numba.  ``onb`` is the tuple of :func:`onboard_tables` (its state arrays
are updated in place); numba compiles the kernel without any of this when it is ``None``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.diagnosis.observer import FdiState
from shoal.diagnosis.thresholds import (
    current_bound_body,
    hessian_bound,
    jacobian_bound,
    noise_sigma,
    uncertainty_bound_body,
)
from shoal.environment.currents import ConstantCurrent, ShearCurrent, sample_gauss_markov
from shoal.models import current as current_model
from shoal.models import fossen3, navigation, uncertainty
from shoal.models import sensors as sensor_model
from shoal.models.navigation import I_PSI, I_R, I_U, I_V, I_X, I_Y, NX
from shoal.sensing.sensors import (
    N_BIAS,
    N_DVL_U,
    N_DVL_V,
    N_HEADING,
    N_OUT_X,
    N_OUT_Y,
    N_POS_X,
    N_POS_Y,
    N_RATE,
    U_DROPOUT,
    U_LOCK,
    U_OUTLIER,
    draw_sensor_noise,
)  # fmt: skip
from shoal.sim.engines.kernel_tables import _F_UNC_SCALE, _I_FRAME, FRAME_EARTH_ACCELERATION
from shoal.sim.engines.layout import COL_ETA, COL_NU, COL_PSI, COL_XC, DOF
from shoal.sim.onboard import OnboardParams
from shoal.sim.onboard import estimator_metadata as shared_estimator_metadata
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import UncertaintyModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# oI: integer flags (and the FDI's step counter, updated in place)
_OI_CURRENT, _OI_SERIES, _OI_KNOWN, _OI_SENSING, _OI_MODEL_INPUT, _OI_FIX_PERIOD = range(6)
_OI_EST, _OI_EVERY, _OI_CONFIRM, _OI_STEPS, _OI_EARTH = 6, 7, 8, 9, 10
_N_OI = 11
# oF: floats
_OF_T0, _OF_CUR_DT, _OF_H = 0, 1, 2
_OF_R_POS, _OF_R_HEAD, _OF_R_VEL, _OF_R_RATE = 3, 4, 5, 6
_OF_G_POS, _OF_G_HEAD, _OF_G_VEL, _OF_G_RATE = 7, 8, 9, 10
_OF_Q0, _OF_Q1, _OF_Q2 = 11, 12, 13
_OF_POS_SIGMA, _OF_OUT_P, _OF_OUT_SIGMA, _OF_DROP_P = 14, 15, 16, 17
_OF_HEAD_SIGMA, _OF_BIAS_STEP, _OF_RATE_SIGMA, _OF_DVL_SIGMA, _OF_P_LOSE, _OF_P_REGAIN = 18, 19, 20, 21, 22, 23
# the computed FDI: its step, smoothing coefficient, warm-up, forgetting, excitation, largest severity passed on,
# dt^2 / 12 of the discretisation bound, the bound's uncertainty scale, its time and start (updated in place)
_OF_FDI_DT, _OF_BETA, _OF_WARMUP, _OF_LAM, _OF_MIN_EXC, _OF_MAX_SEV, _OF_DISC, _OF_RHO_SCALE = range(24, 32)
_OF_FDI_T, _OF_FDI_T0 = 32, 33
_N_OF = 34
# rows of the FDI's (rows, N, 3) float table: FdiState's arrays, the command summed over a FDI step, the
# largest |r_s| / J, then constants: J_noise, the current bound, the Hessian bound, Tustin a and b, the floor
_FD_NU, _FD_C, _FD_R, _FD_RS, _FD_PHI1, _FD_PHI, _FD_B1, _FD_B, _FD_K, _FD_P, _FD_DET, _FD_TSUM, _FD_RATIO = range(13)
_FD_NOISE, _FD_CURB, _FD_HESS, _FD_A, _FD_BG, _FD_FLOOR = range(13, 19)
_N_FD = 19
# positions in the tuple
_T_OI, _T_OF, _T_CUR, _T_SERIES, _T_NORMAL, _T_UNIFORM, _T_X, _T_P, _T_BIAS, _T_LOCK, _T_VIEW, _T_STAGE, _T_SCR = range(13)
_T_FD, _T_COUNT, _T_JAC, _T_MEAS, _T_TAU = range(13, 18)
# rows of the (rows, N) measurement table: this step's DVL u, v, gyro r, DVL valid (1.0), for the FDI
_MS_U, _MS_V, _MS_R, _MS_VALID = range(4)
_N_MS = 4


def unsupported_reason(params: OnboardParams | None) -> str | None:
    """Why the scalar kernel cannot run these on-board blocks, or None."""
    if params is None or not params.active:
        return None
    cur = params.current
    if cur is not None and cur.gauss_markov is None and type(cur.field) not in (ConstantCurrent, ShearCurrent):
        return (f"current field {type(cur.field).__name__} (current.model = 'expression') runs in the numpy engine only; "
                "the compiled kernel has the constant, shear and Gauss-Markov currents")  # fmt: skip
    return None


def onboard_tables(
    params: OnboardParams,
    fleet: FleetModel,
    unc: UncertaintyModel,
    X0: FloatArray,
    h: float,
    n_steps: int,
    n_stages: int,
    t0: float,
) -> tuple[Any, ...]:
    """The arrays of the kernel's on-board part for a run of ``n_steps`` steps of ``h`` from the state ``X0`` (N, nx).

    ``fleet`` and ``unc``: the plant's vehicles and uncertainty (the computed FDI's nominal
    model and the bound of its threshold, as :class:`~shoal.sim.onboard.OnboardRun` takes them).
    """
    n, nx = X0.shape
    oI = np.zeros(_N_OI, dtype=np.int64)
    oF = np.zeros(_N_OF)
    oF[_OF_T0], oF[_OF_H], oF[_OF_CUR_DT] = t0, h, h
    cur_agent = np.zeros((n, 2))
    series = np.zeros((1, 2))
    cur = params.current
    if cur is not None:
        oI[_OI_CURRENT], oI[_OI_KNOWN] = 1, int(cur.known)
        depth = np.zeros(n) if not cur.depth else np.broadcast_to(np.asarray(cur.depth, dtype=float), (n,)).copy()
        if cur.gauss_markov is not None:
            s = sample_gauss_markov(cur.gauss_markov, cur.seed, h, n_steps + 1)  # type: ignore[arg-type]
            oI[_OI_SERIES] = 1
            oF[_OF_CUR_DT] = s.dt
            series = np.stack([s.speed * np.cos(s.direction), s.speed * np.sin(s.direction)], axis=-1)
        else:
            assert cur.field is not None
            vx, vy = cur.field.velocity(np.zeros(n), X0[:, 0], X0[:, 1], depth)  # uniform in t, x, y
            cur_agent = np.ascontiguousarray(np.stack([vx, vy], axis=-1), dtype=np.float64)
    normal = np.zeros((1, n, 9))
    uniform = np.zeros((1, n, 3))
    x = np.ascontiguousarray(X0[:, 0:NX], dtype=np.float64)
    P = np.zeros((n, NX, NX))
    bias = np.zeros(n)
    lock = np.ones(n, dtype=np.int64)
    sens = params.sensing
    if sens is not None:
        oI[_OI_SENSING], oI[_OI_MODEL_INPUT] = 1, int(sens.model_input)
        suite: Any = sens.suite  # the built-in SensorSuite and EkfParams (their fields)
        ekf: Any = sens.ekf
        oI[_OI_FIX_PERIOD] = suite.fix_period_steps(h)
        draws = draw_sensor_noise(sens.seed, n_steps + 1, n)
        normal, uniform = draws.normal, draws.uniform
        sig = np.broadcast_to(np.asarray(sens.initial_sigma, dtype=float), (n, NX))
        for k in range(NX):
            P[:, k, k] = sig[:, k] * sig[:, k]
        bias[:] = suite.heading.initial_bias_rad
        gates = [
            g if on else np.inf
            for g, on in zip((ekf.gate_2dof, ekf.gate_1dof, ekf.gate_2dof, ekf.gate_1dof), ekf.gated, strict=True)
        ]
        vals = {
            _OF_R_POS: ekf.position_sigma * ekf.position_sigma, _OF_R_HEAD: ekf.heading_sigma * ekf.heading_sigma,
            _OF_R_VEL: ekf.velocity_sigma * ekf.velocity_sigma, _OF_R_RATE: ekf.rate_sigma * ekf.rate_sigma,
            _OF_G_POS: gates[0], _OF_G_HEAD: gates[1], _OF_G_VEL: gates[2], _OF_G_RATE: gates[3],
            _OF_Q0: ekf.accel_psd[0], _OF_Q1: ekf.accel_psd[1], _OF_Q2: ekf.accel_psd[2],
            _OF_POS_SIGMA: suite.position.sigma_m, _OF_OUT_P: suite.position.outlier_probability,
            _OF_OUT_SIGMA: suite.position.outlier_sigma_m, _OF_DROP_P: suite.position.dropout_probability,
            _OF_HEAD_SIGMA: suite.heading.sigma_rad, _OF_BIAS_STEP: suite.heading.bias_walk_rad_per_sqrt_s * np.sqrt(h),
            _OF_RATE_SIGMA: suite.heading.rate_sigma_rad_s, _OF_DVL_SIGMA: suite.dvl.sigma_mps,
            _OF_P_LOSE: suite.dvl.loss_rate_per_s * h, _OF_P_REGAIN: h / suite.dvl.mean_loss_duration_s,
        }  # fmt: skip
        for k, v in vals.items():
            oF[k] = v
    view = np.empty((n, nx))
    stage = np.zeros((max(1, n_stages), n, DOF))
    scratch = np.zeros((4, NX, NX))  # C, Po, K (first two columns), xo (first row)
    fd, count, jac = _estimator_tables(params, fleet, unc, X0, h, t0, oI, oF)
    meas = np.zeros((_N_MS, n))
    return (oI, oF, cur_agent, np.ascontiguousarray(series, dtype=np.float64), np.ascontiguousarray(normal),
            np.ascontiguousarray(uniform), x, P, bias, lock, view, stage, scratch, fd, count, jac, meas,
            np.zeros((n, DOF)))  # fmt: skip


def _rho_bound(fleet: FleetModel, unc: UncertaintyModel, eta: FloatArray, nu: FloatArray) -> FloatArray:
    """The uncertainty bound in body force (OnboardRun._rho_bound)."""
    return uncertainty_bound_body(fleet, unc.bound(eta, nu), unc.frame)


def _estimator_tables(
    params: OnboardParams, fleet: FleetModel, unc: UncertaintyModel, X0: FloatArray, h: float, t0: float,
    oI: IntArray, oF: FloatArray,
) -> tuple[FloatArray, IntArray, FloatArray]:  # fmt: skip
    """The computed FDI's state and constants (fdi_init and OnboardRun.__init__); fills its entries of oI, oF."""
    n = X0.shape[0]
    fd = np.zeros((_N_FD, n, 3))
    count = np.zeros((n, 3), dtype=np.int64)
    jac = np.zeros((n, 3, 3))
    est = params.estimator
    if est is None:
        return fd, count, jac
    f: Any = est.fdi  # the built-in FdiParams (its fields)
    sens = params.sensing
    oI[_OI_EST], oI[_OI_EVERY], oI[_OI_CONFIRM] = 1, max(1, round(f.dt / h)), int(f.confirm_steps)
    oI[_OI_EARTH] = int(unc.frame != "body_force")
    sigma_nu = np.zeros(3)
    if sens is not None:
        sigma_nu = sens.suite.velocity_sigma()
    fd[_FD_NOISE] = f.n_sigma * noise_sigma(f, fleet, sigma_nu, est.speed_max, est.yaw_rate_max)
    fd[_FD_CURB] = current_bound_body(fleet, est.design_current, est.speed_max, est.yaw_rate_max)
    jac[:] = jacobian_bound(fleet, est.speed_max, est.yaw_rate_max)
    fd[_FD_HESS] = hessian_bound(fleet)
    a, bgain = f.tustin
    fd[_FD_A], fd[_FD_BG], fd[_FD_FLOOR] = a, bgain, np.asarray(f.floor)
    for k, v in {_OF_FDI_DT: f.dt, _OF_BETA: f.beta, _OF_WARMUP: f.warmup, _OF_LAM: f.forgetting,
                 _OF_MIN_EXC: f.min_excitation, _OF_MAX_SEV: est.max_severity, _OF_DISC: f.dt**2 / 12.0,
                 _OF_RHO_SCALE: float(getattr(unc, "scale", 0.0)), _OF_FDI_T: t0, _OF_FDI_T0: t0}.items():  # fmt: skip
        oF[k] = v
    eta0, nu0 = X0[:, COL_ETA:COL_NU], X0[:, COL_NU:COL_XC]
    p = fleet.params
    k0 = fossen3.coriolis_times(p, *(nu0[:, j] for j in range(DOF)), *(nu0[:, j] for j in range(DOF)))
    e0 = fossen3.damping_times(p, *(nu0[:, j] for j in range(DOF)), *(nu0[:, j] for j in range(DOF)))
    fd[_FD_NU] = nu0
    fd[_FD_C] = np.stack([k0[j] + e0[j] for j in range(DOF)], axis=-1)
    fd[_FD_B1] = fd[_FD_B] = _rho_bound(fleet, unc, eta0, nu0)
    fd[_FD_K] = 1.0
    fd[_FD_P] = 1.0
    fd[_FD_DET] = np.nan
    return fd, count, jac


def estimator_metadata(params: OnboardParams, onb: tuple[Any, ...], h: float) -> dict[str, object]:
    """The computed FDI's entries of ``Result.metadata`` from the kernel's tables (OnboardRun.metadata)."""
    est = params.estimator
    if est is None:
        return {}
    fd = onb[_T_FD]
    z = np.zeros_like(fd[_FD_K])
    state = FdiState(nu=z, c=z, r=z, r_s=z, phi1=z, phi=z, b1=z, b=z, k_hat=fd[_FD_K], p=z, count=onb[_T_COUNT],
                     detected_at=fd[_FD_DET], t=np.array(0.0), t_start=np.array(0.0))  # fmt: skip
    return shared_estimator_metadata(state, int(onb[_T_OI][_OI_STEPS]) * h, est.fdi.dt, fd[_FD_RATIO])


def onboard_metadata(params: OnboardParams) -> dict[str, object]:
    """What a run reports in ``Result.metadata`` about its on-board blocks (as the numpy engine does)."""
    out: dict[str, object] = {}
    if params.current is not None:
        out["current"] = "on"
    if params.sensing is not None:
        out["sensing"] = "on"
    return out


# ---------------------------------------------------------------- kernel functions


def _o_current(t: Any, i: Any, oI: Any, oF: Any, cur: Any, series: Any) -> Any:
    """Earth-frame current ``(V_x, V_y)`` at agent i at time t (GaussMarkovSeries.velocity: the sample of its step).

    ``oI, oF, cur, series``: the first four arrays of the tables (taken out of the tuple once per call of the caller).
    """
    if oI[_OI_SERIES] != 0:
        k = math.floor((t - oF[_OF_T0]) / oF[_OF_CUR_DT] + 1e-9)
        k = min(max(k, 0), series.shape[0] - 1)
        return series[k, 0], series[k, 1]
    return cur[i, 0], cur[i, 1]


def _o_has_current(onb: Any) -> Any:
    """True when a current acts on the plant."""
    return onb[_T_OI][_OI_CURRENT] != 0


def _o_view(X: Any, onb: Any) -> Any:
    """What the controller computes from: ``X`` with the held estimate as pose and velocity (sensors on), else ``X``."""
    if onb[_T_OI][_OI_SENSING] == 0:
        return X
    xh = onb[_T_X]
    view = onb[_T_VIEW]
    n, nx = X.shape
    for i in range(n):
        for m in range(NX):
            view[i, m] = xh[i, m]
        for m in range(NX, nx):
            view[i, m] = X[i, m]
    return view


def _o_command(t: Any, Xc: Any, tau: Any, st: Any, ff: Any, mp: Any, onb: Any) -> None:
    """The known current's feed-forward added to ``tau`` (OnboardRun.command) when ``ff``; stage ``st >= 0``: keep it
    for the filter.

    ``ff`` is False where a command from outside replaced the controllers' (it is then applied as given).
    ``mp``: the plant's :class:`shoal.sim.engines.scalar_records.Model`.
    """
    oI = onb[_T_OI]
    n = Xc.shape[0]
    if ff and oI[_OI_CURRENT] != 0 and oI[_OI_KNOWN] != 0:
        oF = onb[_T_OF]
        cur = onb[_T_CUR]
        series = onb[_T_SERIES]
        for i in range(n):
            vx, vy = _o_current(t, i, oI, oF, cur, series)
            c = np.cos(Xc[i, COL_PSI])
            s = np.sin(Xc[i, COL_PSI])
            cu, cv = current_model.body_current(c, s, vx, vy)
            p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
            tau[i, 0], tau[i, 1], tau[i, 2] = current_model.known_current_command(
                p, cu, cv, Xc[i, COL_NU], Xc[i, COL_NU + 1], Xc[i, COL_NU + 2], tau[i, 0], tau[i, 1], tau[i, 2]
            )
    if st >= 0 and (oI[_OI_SENSING] != 0 or oI[_OI_EST] != 0):
        stage = onb[_T_STAGE]
        for i in range(n):
            for d in range(DOF):
                stage[st, i, d] = tau[i, d]


def _o_plant(X: Any, t: Any, tau: Any, xcd: Any, out: Any, ipar: Any, fpar: Any, mp: Any, onb: Any) -> None:
    """Plant derivative in the current (FleetPlant.derivatives_in_current); without one the kernel calls ``_k_plant``."""
    n = X.shape[0]
    nx = X.shape[1]
    earth = 1.0 if ipar[_I_FRAME] == FRAME_EARTH_ACCELERATION else 0.0
    uscale = fpar[_F_UNC_SCALE]
    oI = onb[_T_OI]
    oF = onb[_T_OF]
    cur = onb[_T_CUR]
    series = onb[_T_SERIES]
    for i in range(n):
        psi = X[i, COL_PSI]
        c = np.cos(psi)
        s = np.sin(psi)
        n0, n1, n2 = X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2]
        p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
        out[i, COL_ETA], out[i, COL_ETA + 1], out[i, COL_ETA + 2] = fossen3.to_earth(c, s, n0, n1, n2)
        f0, f1, f2 = uncertainty.thesis_value(uscale, psi, np.sin(psi), np.cos(psi * psi))
        vx, vy = _o_current(t, i, oI, oF, cur, series)
        cu, cv = current_model.body_current(c, s, vx, vy)
        out[i, COL_NU], out[i, COL_NU + 1], out[i, COL_NU + 2] = current_model.acceleration_in_current(
            p, earth, c, s, n0, n1, n2, cu, cv, tau[i, 0], tau[i, 1], tau[i, 2], f0, f1, f2
        )
        for d in range(COL_XC, nx):
            out[i, d] = xcd[i, d - COL_XC]


def _o_take(x: Any, P: Any, xo: Any, Po: Any) -> None:
    """x, P = xo, Po (an accepted update or the prediction)."""
    for a in range(NX):
        x[a] = xo[a]
        for b in range(NX):
            P[a, b] = Po[a, b]


def _o_after_step(k1: Any, X: Any, b_tab: Any, mp: Any, fdi: Any, onb: Any) -> None:
    """Sense the true state at step ``k1``, update each agent's filter and, when due, the FDI (OnboardRun.after_step).

    ``mp``: the plant's :class:`~shoal.sim.engines.scalar_records.Model`; ``fdi``: the kernel's FDI reports
    (:class:`~shoal.sim.engines.scalar_records.Reports`), which the computed FDI's decisions overwrite.
    """
    oI = onb[_T_OI]
    if oI[_OI_SENSING] == 0 and oI[_OI_EST] == 0:
        return
    tau_step = onb[_T_TAU]
    stage = onb[_T_STAGE]
    for i in range(X.shape[0]):  # the command over the step: the stage commands with the tableau's weights
        for d in range(DOF):
            acc = 0.0
            for st in range(b_tab.shape[0]):
                acc = acc + b_tab[st] * stage[st, i, d]
            tau_step[i, d] = acc
    if oI[_OI_SENSING] != 0:
        _o_sense_and_filter(k1, X, mp, onb)
    if oI[_OI_EST] != 0:
        _o_fdi(X, mp, fdi, onb)


def _o_sense_and_filter(k1: Any, X: Any, mp: Any, onb: Any) -> None:
    """The sensors at step ``k1`` on the true state and each agent's EKF step (sense, then ekf_step)."""
    oI = onb[_T_OI]
    oF = onb[_T_OF]
    normal = onb[_T_NORMAL]
    uniform = onb[_T_UNIFORM]
    xh = onb[_T_X]
    Ph = onb[_T_P]
    bias = onb[_T_BIAS]
    lock = onb[_T_LOCK]
    scr = onb[_T_SCR]
    meas = onb[_T_MEAS]
    tau_step = onb[_T_TAU]
    C = scr[0]
    Po = scr[1]
    K = scr[2]
    xo = scr[3, 0]
    h = oF[_OF_H]
    due = k1 % oI[_OI_FIX_PERIOD] == 0
    model_input = oI[_OI_MODEL_INPUT] != 0
    each = range(NX)
    for i in range(X.shape[0]):
        nr = normal[k1, i]
        un = uniform[k1, i]
        # ---- the sensors (shoal.sensing.sensors.sense)
        outlier = due and un[U_OUTLIER] < oF[_OF_OUT_P]
        px, py = sensor_model.position_fix(
            X[i, COL_ETA], X[i, COL_ETA + 1], oF[_OF_POS_SIGMA], oF[_OF_OUT_SIGMA],
            nr[N_POS_X], nr[N_POS_Y], nr[N_OUT_X], nr[N_OUT_Y], 1.0 if outlier else 0.0,
        )  # fmt: skip
        pos_valid = due and un[U_DROPOUT] >= oF[_OF_DROP_P]
        head = sensor_model.heading(X[i, COL_PSI], bias[i], oF[_OF_HEAD_SIGMA], nr[N_HEADING])
        rate = sensor_model.with_noise(X[i, COL_NU + 2], oF[_OF_RATE_SIGMA], nr[N_RATE])
        vu = sensor_model.with_noise(X[i, COL_NU], oF[_OF_DVL_SIGMA], nr[N_DVL_U])
        vv = sensor_model.with_noise(X[i, COL_NU + 1], oF[_OF_DVL_SIGMA], nr[N_DVL_V])
        vel_valid = lock[i] != 0
        meas[_MS_U, i], meas[_MS_V, i], meas[_MS_R, i], meas[_MS_VALID, i] = vu, vv, rate, 1.0 if vel_valid else 0.0
        if vel_valid:
            lock[i] = 0 if un[U_LOCK] < oF[_OF_P_LOSE] else 1
        else:
            lock[i] = 1 if un[U_LOCK] < oF[_OF_P_REGAIN] else 0
        bias[i] = sensor_model.bias_walk(bias[i], oF[_OF_BIAS_STEP], nr[N_BIAS])
        # ---- the filter (shoal.sensing.ekf.ekf_step)
        x = xh[i]
        P = Ph[i]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        if model_input:
            p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
            a0, a1, a2 = fossen3.body_acceleration(p, x[I_U], x[I_V], x[I_R], tau_step[i, 0], tau_step[i, 1], tau_step[i, 2])
        c = np.cos(x[I_PSI])
        s = np.sin(x[I_PSI])
        u = x[I_U]
        v = x[I_V]
        navigation.predict_state(x, h, c, s, a0, a1, a2, xo)
        navigation.predict_covariance(P, h, c, s, u, v, oF[_OF_Q0], oF[_OF_Q1], oF[_OF_Q2], C, Po, each)
        _o_take(x, P, xo, Po)
        nis = navigation.update_two(x, P, I_X, I_Y, px, py, oF[_OF_R_POS], C, K, xo, Po, each)
        if pos_valid and nis <= oF[_OF_G_POS]:
            _o_take(x, P, xo, Po)
        nis = navigation.update_one(x, P, I_PSI, navigation.wrap(head - x[I_PSI]), oF[_OF_R_HEAD], C, K, xo, Po, each)
        if nis <= oF[_OF_G_HEAD]:
            _o_take(x, P, xo, Po)
        nis = navigation.update_two(x, P, I_U, I_V, vu, vv, oF[_OF_R_VEL], C, K, xo, Po, each)
        if vel_valid and nis <= oF[_OF_G_VEL]:
            _o_take(x, P, xo, Po)
        nis = navigation.update_one(x, P, I_R, rate - x[I_R], oF[_OF_R_RATE], C, K, xo, Po, each)
        if nis <= oF[_OF_G_RATE]:
            _o_take(x, P, xo, Po)


def _o_fdi(X: Any, mp: Any, fdi: Any, onb: Any) -> None:
    """The computed FDI every ``m`` steps: bounds, fdi_step, summarize, and the controller's knowledge (LiveFDI).

    The bounds are the 3-DOF model's (its M and M^-1 written out, the Jacobian bound's 3 x 3 blocks).
    """
    Mp, Mpi = mp.M, mp.Minv
    det_at, vsig = fdi.det_at, fdi.vsig
    oI = onb[_T_OI]
    oF = onb[_T_OF]
    fd = onb[_T_FD]
    count = onb[_T_COUNT]
    jac = onb[_T_JAC]
    meas = onb[_T_MEAS]
    tau_step = onb[_T_TAU]
    xh = onb[_T_X]
    n = X.shape[0]
    for i in range(n):
        for d in range(DOF):
            fd[_FD_TSUM, i, d] = fd[_FD_TSUM, i, d] + tau_step[i, d]
    oI[_OI_STEPS] += 1
    every = oI[_OI_EVERY]
    if oI[_OI_STEPS] % every != 0:
        return
    sensing = oI[_OI_SENSING] != 0
    dt = oF[_OF_FDI_DT]
    beta = oF[_OF_BETA]
    lam = oF[_OF_LAM]
    min_exc = oF[_OF_MIN_EXC]
    t1 = oF[_OF_FDI_T] + dt
    warm = t1 - oF[_OF_FDI_T0] >= oF[_OF_WARMUP] - 1e-9
    for i in range(n):
        p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
        t0 = fd[_FD_TSUM, i, 0] / every
        t1c = fd[_FD_TSUM, i, 1] / every
        t2 = fd[_FD_TSUM, i, 2] / every
        fd[_FD_TSUM, i, 0] = 0.0
        fd[_FD_TSUM, i, 1] = 0.0
        fd[_FD_TSUM, i, 2] = 0.0
        if sensing:
            valid = meas[_MS_VALID, i] != 0.0
            n0 = meas[_MS_U, i] if valid else xh[i, I_U]
            n1 = meas[_MS_V, i] if valid else xh[i, I_V]
            n2 = meas[_MS_R, i]
            psi = xh[i, I_PSI]
        else:
            valid = True
            n0, n1, n2 = X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2]
            psi = X[i, COL_PSI]
        # the threshold's deterministic bound: uncertainty (body force) + current + discretisation
        rho0, rho1, rho2 = uncertainty.thesis_bound(oF[_OF_RHO_SCALE], psi)
        if oI[_OI_EARTH] != 0:  # earth-frame acceleration: sum_j |M_ij| rho'_j with rho' = (hypot, hypot, rho_psi)
            hy = np.hypot(rho0, rho1)
            rb0 = (abs(Mp[i, 0, 0]) * hy + abs(Mp[i, 0, 1]) * hy) + abs(Mp[i, 0, 2]) * rho2
            rb1 = (abs(Mp[i, 1, 0]) * hy + abs(Mp[i, 1, 1]) * hy) + abs(Mp[i, 1, 2]) * rho2
            rb2 = (abs(Mp[i, 2, 0]) * hy + abs(Mp[i, 2, 1]) * hy) + abs(Mp[i, 2, 2]) * rho2
        else:
            rb0, rb1, rb2 = rho0, rho1, rho2
        k0, k1, k2 = fossen3.coriolis_times(p, n0, n1, n2, n0, n1, n2)
        e0, e1, e2 = fossen3.damping_times(p, n0, n1, n2, n0, n1, n2)
        c0, c1, c2 = k0 + e0, k1 + e1, k2 + e2
        q0, q1, q2 = fossen3.mass_inv_times(p, t0 - c0, t1c - c1, t2 - c2)
        acc = (abs(q0), abs(q1), abs(q2))
        sacc = (acc[0] + acc[1]) + acc[2]
        disc = [0.0, 0.0, 0.0]
        for a in range(3):
            s = 0.0
            for j in range(3):
                jm = 0.0
                for m in range(3):
                    jm += jac[i, a, m] * abs(Mpi[i, m, j])
                for m in range(3):
                    s += jm * jac[i, j, m] * acc[m]
            disc[a] = oF[_OF_DISC] * (s + fd[_FD_HESS, i, a] * (sacc * sacc))
        bound = (rb0 + fd[_FD_CURB, i, 0] + disc[0], rb1 + fd[_FD_CURB, i, 1] + disc[1], rb2 + fd[_FD_CURB, i, 2] + disc[2])
        # fdi_step
        m0, m1, m2 = fossen3.mass_times(p, n0 - fd[_FD_NU, i, 0], n1 - fd[_FD_NU, i, 1], n2 - fd[_FD_NU, i, 2])
        mom = (m0, m1, m2)
        nu = (n0, n1, n2)
        cc = (c0, c1, c2)
        tau = (t0, t1c, t2)
        active = False
        fmax = 0.0
        for d in range(DOF):
            a = fd[_FD_A, i, d]
            bg = fd[_FD_BG, i, d]
            drive = ((mom[d] - dt * tau[d]) + (0.5 * dt) * (fd[_FD_C, i, d] + cc[d])) / dt
            r = a * fd[_FD_R, i, d] + bg * drive
            phi1 = a * fd[_FD_PHI1, i, d] + bg * tau[d]
            b1 = a * fd[_FD_B1, i, d] + bg * bound[d]
            rs = fd[_FD_RS, i, d] + beta * (r - fd[_FD_RS, i, d])
            phi = fd[_FD_PHI, i, d] + beta * (phi1 - fd[_FD_PHI, i, d])
            b = fd[_FD_B, i, d] + beta * (b1 - fd[_FD_B, i, d])
            thr = (b + fd[_FD_NOISE, i, d]) + fd[_FD_FLOOR, i, d]
            ok = valid and warm
            if abs(rs) > thr and ok:
                count[i, d] += 1
            else:
                count[i, d] = 0
            if count[i, d] >= oI[_OI_CONFIRM] and np.isnan(fd[_FD_DET, i, d]):
                fd[_FD_DET, i, d] = t1
            y = rs + phi
            pk = fd[_FD_P, i, d]
            kh = fd[_FD_K, i, d]
            if abs(phi) > min_exc and ok:
                g = pk * phi / (lam + phi * pk * phi)
                fd[_FD_K, i, d] = kh + g * (y - kh * phi)
                fd[_FD_P, i, d] = min((pk - g * phi * pk) / lam, 1e6)
            fd[_FD_NU, i, d] = nu[d]
            fd[_FD_C, i, d] = cc[d]
            fd[_FD_R, i, d] = r
            fd[_FD_RS, i, d] = rs
            fd[_FD_PHI1, i, d] = phi1
            fd[_FD_PHI, i, d] = phi
            fd[_FD_B1, i, d] = b1
            fd[_FD_B, i, d] = b
            ratio = abs(rs) / thr
            if ratio > fd[_FD_RATIO, i, d] or np.isnan(ratio):
                fd[_FD_RATIO, i, d] = ratio
            if not np.isnan(fd[_FD_DET, i, d]):  # summarize: isolated actuators and their severity
                active = True
                fmax = max(fmax, min(max(1.0 - fd[_FD_K, i, d], 0.0), oF[_OF_MAX_SEV]))
        # the controller's knowledge (LiveFDI.inform): reported faulty from now on, varsigma = 1 - max f_hat
        det_at[i] = -np.inf if active else np.inf
        vsig[i] = 1.0 - fmax
    oF[_OF_FDI_T] = t1


JITTED = (
    "_o_current", "_o_has_current", "_o_view", "_o_command", "_o_plant", "_o_take", "_o_after_step",
    "_o_sense_and_filter", "_o_fdi",
)  # fmt: skip
#: inlined into their callers (no call boundary, no reference counting of their array arguments in the loops)
INLINED = frozenset({"_o_current", "_o_take", "_o_has_current", "_o_view", "_o_command", "_o_plant"})
