"""The on-board blocks of :mod:`shoal.sim.onboard` inside the compiled scalar kernel.

The numpy engine drives :class:`~shoal.sim.onboard.OnboardRun`; this module does the same
with scalar loops in the kernel of :mod:`shoal.sim.fast`, on arrays prepared here from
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

Not here: the computed FDI (``[fdi] source = "estimator"``) and a communication network
together with on-board blocks; :func:`unsupported_reason` names them.

The kernel functions (``_o_*``) are plain Python here; :func:`shoal.sim.fast._build_kernel`
compiles them with numba.  ``onb`` is the tuple of :func:`onboard_tables` (its state arrays
are updated in place); numba compiles the kernel without any of this when it is ``None``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.environment.currents import ConstantCurrent, ShearCurrent, sample_gauss_markov
from shoal.models import current as current_model
from shoal.models import fossen3, navigation, uncertainty
from shoal.models import sensors as sensor_model
from shoal.models.fossen3 import Fossen3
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
from shoal.sim.onboard import OnboardParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Why the compiled scalar kernel refuses the computed FDI.
FDI_NUMPY_ONLY = 'the computed FDI ([fdi] source = "estimator") runs in the numpy engine only'

# oI: integer flags
_OI_CURRENT, _OI_SERIES, _OI_KNOWN, _OI_SENSING, _OI_MODEL_INPUT, _OI_FIX_PERIOD = range(6)
_N_OI = 6
# oF: floats
_OF_T0, _OF_CUR_DT, _OF_H = 0, 1, 2
_OF_R_POS, _OF_R_HEAD, _OF_R_VEL, _OF_R_RATE = 3, 4, 5, 6
_OF_G_POS, _OF_G_HEAD, _OF_G_VEL, _OF_G_RATE = 7, 8, 9, 10
_OF_Q0, _OF_Q1, _OF_Q2 = 11, 12, 13
_OF_POS_SIGMA, _OF_OUT_P, _OF_OUT_SIGMA, _OF_DROP_P = 14, 15, 16, 17
_OF_HEAD_SIGMA, _OF_BIAS_STEP, _OF_RATE_SIGMA, _OF_DVL_SIGMA, _OF_P_LOSE, _OF_P_REGAIN = 18, 19, 20, 21, 22, 23
_N_OF = 24
# positions in the tuple
_T_OI, _T_OF, _T_CUR, _T_SERIES, _T_NORMAL, _T_UNIFORM, _T_X, _T_P, _T_BIAS, _T_LOCK, _T_VIEW, _T_STAGE, _T_SCR = range(13)


def unsupported_reason(params: OnboardParams | None, has_network: bool) -> str | None:
    """Why the scalar kernel cannot run these on-board blocks, or None."""
    if params is None or not params.active:
        return None
    if params.estimator is not None:
        return FDI_NUMPY_ONLY
    cur = params.current
    if cur is not None and cur.gauss_markov is None and type(cur.field) not in (ConstantCurrent, ShearCurrent):
        return (f"current field {type(cur.field).__name__} (current.model = 'expression') runs in the numpy engine only; "
                "the compiled kernel has the constant, shear and Gauss-Markov currents")  # fmt: skip
    if has_network:
        return "a communication network together with a current or sensors runs in the numpy engine only"
    return None


def onboard_tables(params: OnboardParams, X0: FloatArray, h: float, n_steps: int, n_stages: int, t0: float) -> tuple[Any, ...]:
    """The arrays of the kernel's on-board part for a run of ``n_steps`` steps of ``h`` from the state ``X0`` (N, nx)."""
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
            s = sample_gauss_markov(cur.gauss_markov, cur.seed, h, n_steps + 1)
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
        suite, ekf = sens.suite, sens.ekf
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
    stage = np.zeros((max(1, n_stages), n, 3))
    scratch = np.zeros((4, NX, NX))  # C, Po, K (first two columns), xo (first row)
    return (oI, oF, cur_agent, np.ascontiguousarray(series, dtype=np.float64), np.ascontiguousarray(normal),
            np.ascontiguousarray(uniform), x, P, bias, lock, view, stage, scratch)  # fmt: skip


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
    if oI[1] != 0:
        k = math.floor((t - oF[0]) / oF[1] + 1e-9)
        k = min(max(k, 0), series.shape[0] - 1)
        return series[k, 0], series[k, 1]
    return cur[i, 0], cur[i, 1]


def _o_has_current(onb: Any) -> Any:
    """True when a current acts on the plant."""
    return onb[0][0] != 0


def _o_view(X: Any, onb: Any) -> Any:
    """What the controller computes from: ``X`` with the held estimate as pose and velocity (sensors on), else ``X``."""
    if onb[0][3] == 0:
        return X
    xh = onb[6]
    view = onb[10]
    n, nx = X.shape
    for i in range(n):
        for m in range(NX):
            view[i, m] = xh[i, m]
        for m in range(NX, nx):
            view[i, m] = X[i, m]
    return view


def _o_command(t: Any, Xc: Any, tau: Any, st: Any, Mp: Any, Mpi: Any, Dp: Any, qp: Any, onb: Any) -> None:
    """The known current's feed-forward added to ``tau`` (OnboardRun.command); stage ``st >= 0``: keep it for the filter."""
    oI = onb[0]
    n = Xc.shape[0]
    if oI[0] != 0 and oI[2] != 0:
        oF = onb[1]
        cur = onb[2]
        series = onb[3]
        for i in range(n):
            vx, vy = _o_current(t, i, oI, oF, cur, series)
            c = np.cos(Xc[i, 2])
            s = np.sin(Xc[i, 2])
            cu, cv = current_model.body_current(c, s, vx, vy)
            p = _o_model(Mp, Mpi, Dp, qp, i)
            tau[i, 0], tau[i, 1], tau[i, 2] = current_model.known_current_command(
                p, cu, cv, Xc[i, 3], Xc[i, 4], Xc[i, 5], tau[i, 0], tau[i, 1], tau[i, 2]
            )
    if st >= 0 and oI[3] != 0:
        stage = onb[11]
        for i in range(n):
            for d in range(3):
                stage[st, i, d] = tau[i, d]


def _o_model(M: Any, Mi: Any, D: Any, q: Any, i: Any) -> Any:
    """The :class:`~shoal.models.fossen3.Fossen3` record of agent i (as ``fast._k_model``)."""
    return Fossen3(
        M[i, 0, 0], M[i, 1, 1], M[i, 1, 2], M[i, 2, 1], M[i, 2, 2],
        Mi[i, 0, 0], Mi[i, 1, 1], Mi[i, 1, 2], Mi[i, 2, 1], Mi[i, 2, 2],
        D[i, 0, 0], D[i, 0, 1], D[i, 0, 2], D[i, 1, 0], D[i, 1, 1], D[i, 1, 2], D[i, 2, 0], D[i, 2, 1], D[i, 2, 2],
        q[i, 0], q[i, 1], q[i, 2], q[i, 3], q[i, 4], q[i, 5], q[i, 6], q[i, 7], q[i, 8],
    )  # fmt: skip


def _o_plant(
    X: Any, t: Any, tau: Any, xcd: Any, out: Any, ipar: Any, fpar: Any, Mp: Any, Mpi: Any, Dp: Any, qp: Any, onb: Any
) -> None:
    """Plant derivative (``fast._k_plant``), in the current when there is one (FleetPlant.derivatives_in_current)."""
    n = X.shape[0]
    nx = X.shape[1]
    earth = 1.0 if ipar[6] == 0 else 0.0
    uscale = fpar[8]
    oI = onb[0]
    oF = onb[1]
    cur = onb[2]
    series = onb[3]
    has_current = oI[0] != 0
    for i in range(n):
        psi = X[i, 2]
        c = np.cos(psi)
        s = np.sin(psi)
        n0, n1, n2 = X[i, 3], X[i, 4], X[i, 5]
        p = _o_model(Mp, Mpi, Dp, qp, i)
        out[i, 0], out[i, 1], out[i, 2] = fossen3.to_earth(c, s, n0, n1, n2)
        f0, f1, f2 = uncertainty.thesis_value(uscale, psi, np.sin(psi), np.cos(psi * psi))
        if has_current:
            vx, vy = _o_current(t, i, oI, oF, cur, series)
            cu, cv = current_model.body_current(c, s, vx, vy)
            out[i, 3], out[i, 4], out[i, 5] = current_model.acceleration_in_current(
                p, earth, c, s, n0, n1, n2, cu, cv, tau[i, 0], tau[i, 1], tau[i, 2], f0, f1, f2
            )
        else:
            a0, a1, a2 = fossen3.body_acceleration(p, n0, n1, n2, tau[i, 0], tau[i, 1], tau[i, 2])
            out[i, 3], out[i, 4], out[i, 5] = uncertainty.with_uncertainty(p, earth, c, s, a0, a1, a2, f0, f1, f2)
        for d in range(6, nx):
            out[i, d] = xcd[i, d - 6]


def _o_take(x: Any, P: Any, xo: Any, Po: Any) -> None:
    """x, P = xo, Po (an accepted update or the prediction)."""
    for a in range(NX):
        x[a] = xo[a]
        for b in range(NX):
            P[a, b] = Po[a, b]


def _o_after_step(k1: Any, X: Any, b_tab: Any, Mp: Any, Mpi: Any, Dp: Any, qp: Any, onb: Any) -> None:
    """Sense the true state at step ``k1`` and update each agent's filter (OnboardRun.after_step, without the FDI)."""
    oI = onb[0]
    if oI[3] == 0:
        return
    oF = onb[1]
    normal = onb[4]
    uniform = onb[5]
    xh = onb[6]
    Ph = onb[7]
    bias = onb[8]
    lock = onb[9]
    stage = onb[11]
    scr = onb[12]
    C = scr[0]
    Po = scr[1]
    K = scr[2]
    xo = scr[3, 0]
    h = oF[2]
    ns = b_tab.shape[0]
    due = k1 % oI[5] == 0
    model_input = oI[4] != 0
    each = range(NX)
    for i in range(X.shape[0]):
        nr = normal[k1, i]
        un = uniform[k1, i]
        # ---- the sensors (shoal.sensing.sensors.sense)
        outlier = due and un[U_OUTLIER] < oF[15]
        px, py = sensor_model.position_fix(X[i, 0], X[i, 1], oF[14], oF[16], nr[N_POS_X], nr[N_POS_Y], nr[N_OUT_X],
                                           nr[N_OUT_Y], 1.0 if outlier else 0.0)  # fmt: skip
        pos_valid = due and un[U_DROPOUT] >= oF[17]
        head = sensor_model.heading(X[i, 2], bias[i], oF[18], nr[N_HEADING])
        rate = sensor_model.with_noise(X[i, 5], oF[20], nr[N_RATE])
        vu = sensor_model.with_noise(X[i, 3], oF[21], nr[N_DVL_U])
        vv = sensor_model.with_noise(X[i, 4], oF[21], nr[N_DVL_V])
        vel_valid = lock[i] != 0
        if vel_valid:
            lock[i] = 0 if un[U_LOCK] < oF[22] else 1
        else:
            lock[i] = 1 if un[U_LOCK] < oF[23] else 0
        bias[i] = sensor_model.bias_walk(bias[i], oF[19], nr[N_BIAS])
        # ---- the filter (shoal.sensing.ekf.ekf_step)
        x = xh[i]
        P = Ph[i]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        if model_input:
            t0 = 0.0
            t1 = 0.0
            t2 = 0.0
            for st in range(ns):
                t0 = t0 + b_tab[st] * stage[st, i, 0]
                t1 = t1 + b_tab[st] * stage[st, i, 1]
                t2 = t2 + b_tab[st] * stage[st, i, 2]
            a0, a1, a2 = fossen3.body_acceleration(_o_model(Mp, Mpi, Dp, qp, i), x[I_U], x[I_V], x[I_R], t0, t1, t2)
        c = np.cos(x[I_PSI])
        s = np.sin(x[I_PSI])
        u = x[I_U]
        v = x[I_V]
        navigation.predict_state(x, h, c, s, a0, a1, a2, xo)
        navigation.predict_covariance(P, h, c, s, u, v, oF[11], oF[12], oF[13], C, Po, each)
        _o_take(x, P, xo, Po)
        nis = navigation.update_two(x, P, I_X, I_Y, px, py, oF[3], C, K, xo, Po, each)
        if pos_valid and nis <= oF[7]:
            _o_take(x, P, xo, Po)
        nis = navigation.update_one(x, P, I_PSI, navigation.wrap(head - x[I_PSI]), oF[4], C, K, xo, Po, each)
        if nis <= oF[8]:
            _o_take(x, P, xo, Po)
        nis = navigation.update_two(x, P, I_U, I_V, vu, vv, oF[5], C, K, xo, Po, each)
        if vel_valid and nis <= oF[9]:
            _o_take(x, P, xo, Po)
        nis = navigation.update_one(x, P, I_R, rate - x[I_R], oF[6], C, K, xo, Po, each)
        if nis <= oF[10]:
            _o_take(x, P, xo, Po)


JITTED = ("_o_current", "_o_has_current", "_o_view", "_o_command", "_o_model", "_o_plant", "_o_take", "_o_after_step")
#: inlined into their callers (no call boundary, no reference counting of their array arguments in the loops)
INLINED = frozenset({"_o_current", "_o_model", "_o_take", "_o_has_current", "_o_view", "_o_command", "_o_plant"})
