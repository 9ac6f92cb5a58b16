"""The on-board blocks of :mod:`shoal.sim.onboard` inside the compiled scalar kernel.

The numpy engine drives :class:`~shoal.sim.onboard.OnboardRun`; this module does the same
with scalar loops in the kernel of :mod:`shoal.sim.engines.scalar_kernel`, on arrays prepared here from
the same blocks and the same table arithmetic (:mod:`shoal.models`), so the two engines give the same run.

Every block is read through its kernel record (:func:`shoal.blocks.contract.kernel_record_of`),
never through its class; a block whose record declares a feature not in :data:`FEATURES` is
refused by :func:`unsupported_reason`, naming the block and the feature:

* the current (``[current]``, ``"current.constant"``, ``"current.shear"``,
  ``"current.gauss_markov"``): a constant or depth-sheared field becomes one earth-frame
  velocity per agent (:func:`shoal.models.current.earth_current`,
  :func:`~shoal.models.current.shear_speed`); the Gauss-Markov process is sampled on the step
  grid up front (:func:`shoal.models.draws.gauss_markov_series`, the numpy engine's seeded
  draws) and held per step exactly as :class:`~shoal.environment.currents.GaussMarkovSeries`
  holds it.  The plant runs on the relative velocity and a known current adds its
  feed-forward to the command, both by the functions of :mod:`shoal.models.current`;
* the sensors and the navigation filter (``[sensing]``, ``"sensors.suite"``,
  ``"navigation.ekf"``): the draws are those of :func:`shoal.models.draws.sensor_noise` (made
  up front, passed in); the measurements use :mod:`shoal.models.sensors`, the EKF
  :mod:`shoal.models.navigation`, with the gates and the bottom-lock chain of
  :mod:`shoal.sensing`.  The controller computes from the estimate held over the step, as in
  the numpy engine;
* the computed FDI (``[fdi] source = "estimator"``, ``"fdi.observer"``): the observer, decision
  logic and severity of :func:`shoal.diagnosis.observer.fdi_step` and its threshold's per-step
  bounds (uncertainty, current, discretisation; the constant parts from :mod:`shoal.models.fdi`
  on the vehicle's ``"vehicle.fossen3"`` record and the uncertainty's record) every ``m`` steps,
  its decisions written into the kernel's FDI report arrays (the controller's only knowledge
  of faults, as ``LiveFDI``).

Not here: an ``expression`` current (``"current.expression"``).  With a communication network
as well, the controllers' messages are computed from the navigation estimate and the links'
ranges from the true positions, as in the numpy engine (``scalar_network._n_exchange``).

The kernel functions (``_o_*``) are plain Python here; :func:`shoal.sim.engines.scalar_kernel._build_kernel`
compiles them with numba.  ``onb`` is the tuple of :func:`onboard_tables` (its state arrays
are updated in place); numba compiles the kernel without any of this when it is ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord, kernel_record_of
from shoal.errors import SimulationError
from shoal.math.components import stack
from shoal.models import current as current_model
from shoal.models import draws, fossen3, navigation, sensor_tables, uncertainty
from shoal.models import fdi as fdi_model
from shoal.models import sensors as sensor_model
from shoal.models.draws import (
    N_BIAS,
    N_DVL_U,
    N_DVL_V,
    N_HEADING,
    N_NORMAL,
    N_OUT_X,
    N_OUT_Y,
    N_POS_X,
    N_POS_Y,
    N_RATE,
    N_RATE_BIAS,
    U_DROPOUT,
    U_LOCK,
    U_OUTLIER,
)  # fmt: skip
from shoal.models.navigation import I_BPSI, I_BR, I_PSI, I_R, I_U, I_V, I_X, I_Y, NV, NX
from shoal.sim.engines.kernel_tables import _F_UNC_SCALE, _I_FRAME, FRAME_EARTH_ACCELERATION
from shoal.sim.engines.layout import COL_ETA, COL_NU, COL_PSI, COL_XC, DOF

if TYPE_CHECKING:
    from shoal.sim.onboard import OnboardParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# oI: integer flags (and the FDI's step counter, updated in place)
_OI_CURRENT, _OI_SERIES, _OI_KNOWN, _OI_SENSING, _OI_MODEL_INPUT, _OI_FIX_PERIOD = range(6)
_OI_EST, _OI_EVERY, _OI_CONFIRM, _OI_STEPS, _OI_EARTH = 6, 7, 8, 9, 10
_OI_SFDI = 11  # the sensor FDI is on
_N_OI = 12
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
# the filter's bias walks (compass, gyro) and the gyro bias' walk per step (the sensor's truth)
_OF_Q3, _OF_Q4, _OF_RBIAS_STEP, _OF_QP = 34, 35, 36, 37
# the computed FDI's hold after the measurement returns (FdiParams.relock_hold); the filter's factor on its
# acceleration noise for a reported agent (EkfParams.fault_accel_scale)
_OF_RELOCK, _OF_FSCALE = 38, 39
# the filter's acceleration noise while the DVL measures nothing (EkfParams.accel_psd_unlocked)
_OF_QU0, _OF_QU1, _OF_QU2 = 40, 41, 42
_N_OF = 43
# rows of the FDI's (rows, N, 3) float table: FdiState's arrays, the command summed over a FDI step, the
# largest |r_s| / J, then constants: J_noise, the current bound, the Hessian bound, Tustin a and b, the floor
_FD_NU, _FD_C, _FD_R, _FD_RS, _FD_PHI1, _FD_PHI, _FD_B1, _FD_B, _FD_K, _FD_P, _FD_DET, _FD_TSUM, _FD_RATIO = range(13)
_FD_NOISE, _FD_CURB, _FD_HESS, _FD_A, _FD_BG, _FD_FLOOR = range(13, 19)
# FdiState.valid_since per agent (the same in its three columns), updated in place
_FD_VSINCE = 19
_N_FD = 20
# positions in the tuple
_T_OI, _T_OF, _T_CUR, _T_SERIES, _T_NORMAL, _T_UNIFORM, _T_X, _T_P, _T_BIAS, _T_LOCK, _T_VIEW, _T_STAGE, _T_SCR = range(13)
_T_FD, _T_COUNT, _T_JAC, _T_MEAS, _T_TAU, _T_NAV, _T_NSCR = range(13, 20)
# the sensor faults' table (n_faults, 9; shoal.models.sensors.F_*, held values updated in place) and its scratch (2, 10):
# one agent's measurements and draws (shoal.models.sensors.M_*)
_T_SFAULT, _T_SFSCR = 20, 21
# the sensor FDI's tests (N, 4, 12; shoal.models.sensors.D_*, updated in place) and its configuration (4, 8; C_*): samples
# per window, threshold, exclude, warm-up, test, CUSUM reference, trial (shoal.sensing.sensor_fdi.SensorFdiParams.config)
_T_SFDI, _T_SFCFG = 22, 23
# columns of the navigation record (n_steps + 1, N, 23): OnboardRun.nav_record's layout (shoal.sim.onboard.NAV_*)
_NV_MEAN, _NV_STD, _NV_NEES, _NV_INNO = 0, NX, 2 * NX, 2 * NX + 1
_N_NV = 2 * NX + 7
# rows of the (rows, N) measurement table: this step's DVL u, v, gyro r, DVL valid (1.0), for the FDI
_MS_U, _MS_V, _MS_R, _MS_VALID = range(4)
_N_MS = 4


#: The features of the on-board blocks the kernel implements, by kind (what each block's kernel record declares).
FEATURES = {
    "current": frozenset({"current.constant", "current.shear", "current.gauss_markov"}),
    "sensors": frozenset({"sensors.suite"}),
    "navigation": frozenset({"navigation.ekf"}),
    "fdi": frozenset({"fdi.observer"}),
    "vehicle": frozenset({"vehicle.fossen3"}),
    "uncertainty": frozenset({"uncertainty.none", "uncertainty.thesis"}),
}
#: What a refusal adds for a kind whose variants a scenario chooses by a key.
_HINTS = {"current": " (current.model = '{variant}' runs in the numpy engine only; the compiled kernel has the constant, "
                     "shear and Gauss-Markov currents)"}  # fmt: skip


def _refusal(block: object, kind: str) -> str | None:
    """Why the kernel cannot run ``block`` of ``kind`` (by the feature its record declares), or None."""
    rec = kernel_record_of(block)
    if rec is None:
        return f"block {type(block).__name__} declares no {kind} feature the compiled kernel implements (no kernel_record)"
    if rec.feature in FEATURES[kind]:
        return None
    hint = _HINTS.get(rec.kind, "").format(variant=rec.feature.split(".", 1)[-1])
    return f"block {rec.block} declares feature {rec.feature}, which the compiled kernel does not implement{hint}"


def _record(block: object, kind: str) -> KernelRecord:
    """The kernel record of ``block``; a :class:`~shoal.errors.SimulationError` with the refusal where it has none the
    kernel implements."""
    why = _refusal(block, kind)
    rec = kernel_record_of(block)
    if why is not None or rec is None:
        raise SimulationError(f"the compiled kernel cannot run this run's on-board blocks: {why}")
    return rec


def _blocks(params: OnboardParams) -> list[tuple[object, str]]:
    """The on-board blocks of ``params`` with their kinds."""
    out: list[tuple[object, str]] = []
    cur = params.current
    if cur is not None:
        out.append((cur.gauss_markov if cur.gauss_markov is not None else cur.field, "current"))
    if params.sensing is not None:
        out += [(params.sensing.suite, "sensors"), (params.sensing.ekf, "navigation")]
    if params.estimator is not None:
        out.append((params.estimator.fdi, "fdi"))
    return out


def unsupported_reason(params: OnboardParams | None) -> str | None:
    """Why the scalar kernel cannot run these on-board blocks (the first block whose feature it does not implement), or
    None."""
    if params is None or not params.active:
        return None
    for block, kind in _blocks(params):
        why = _refusal(block, kind)
        if why is not None:
            return why
    return None


def onboard_tables(
    params: OnboardParams,
    fleet: object,
    unc: object,
    X0: FloatArray,
    h: float,
    n_steps: int,
    n_stages: int,
    t0: float,
) -> tuple[Any, ...]:
    """The arrays of the kernel's on-board part for a run of ``n_steps`` steps of ``h`` from the state ``X0`` (N, nx).

    ``fleet`` and ``unc``: the plant's vehicle and uncertainty blocks (the computed FDI's nominal
    model and the bound of its threshold, as :class:`~shoal.sim.onboard.OnboardRun` takes them),
    read through their kernel records (``"vehicle.fossen3"``; ``"uncertainty.none"`` or ``"uncertainty.thesis"``).
    """
    n, nx = X0.shape
    oI = np.zeros(_N_OI, dtype=np.int64)
    oF = np.zeros(_N_OF)
    oF[_OF_T0], oF[_OF_H], oF[_OF_CUR_DT] = t0, h, h
    cur_agent, series = _current_tables(params, X0, h, n_steps, oI)
    normal, uniform, P, bias = _sensing_tables(params, n, h, n_steps, oI, oF)
    x = np.zeros((n, NX))
    x[:, 0:NV] = X0[:, 0:NV]
    x[:, I_BPSI], x[:, I_BR] = bias[:, 0], bias[:, 1]  # the filter starts from the calibrated biases
    lock = np.ones(n, dtype=np.int64)
    view = np.empty((n, nx))
    stage = np.zeros((max(1, n_stages), n, DOF))
    scratch = np.zeros((4, NX, NX))  # C, Po, K (first two columns), xo (first row)
    fd, count, jac = _estimator_tables(params, _record(fleet, "vehicle"), _record(unc, "uncertainty"), X0, h, t0, oI, oF)
    meas = np.zeros((_N_MS, n))
    nav = _navigation_table(oI, x, P, n_steps)
    sfault = np.zeros((0, sensor_model.N_FAULT_COLUMNS))
    tests, config = sensor_tables.sensor_fdi_state(1), np.zeros((sensor_model.N_TESTED, 8))
    if params.sensing is not None:
        rows = _record(params.sensing.suite, "sensors").values.get("faults", ())
        sfault = np.array(rows, dtype=np.float64).reshape(len(rows), sensor_model.N_FAULT_COLUMNS)
        if params.sensing.fdi is not None:
            oI[_OI_SFDI] = 1
            period = sensor_model.fix_period(_record(params.sensing.suite, "sensors").values["rate_hz"], h) * h
            tests, config = sensor_tables.sensor_fdi_state(n), np.asarray(params.sensing.fdi.config(h, period), dtype=np.float64)
    return (oI, oF, cur_agent, np.ascontiguousarray(series, dtype=np.float64), np.ascontiguousarray(normal),
            np.ascontiguousarray(uniform), x, P, bias, lock, view, stage, scratch, fd, count, jac, meas,
            np.zeros((n, DOF)), nav, np.zeros((NX, NX + 1)), np.ascontiguousarray(sfault),
            np.zeros((2, sensor_model.N_MEAS_SLOTS)), tests, np.ascontiguousarray(config))  # fmt: skip


def _navigation_table(oI: IntArray, x: FloatArray, P: FloatArray, n_steps: int) -> FloatArray:
    """The navigation record (n_steps + 1, N, 23) with its first row (the initial estimate; NaN innovations); a
    placeholder without sensors."""
    n = x.shape[0]
    if oI[_OI_SENSING] == 0:
        return np.zeros((1, n, _N_NV))
    nav = np.full((n_steps + 1, n, _N_NV), np.nan)
    nav[0, :, _NV_MEAN : _NV_MEAN + NX] = x
    nav[0, :, _NV_STD : _NV_STD + NX] = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
    nav[0, :, _NV_NEES] = 0.0  # the filter starts at the true state
    return nav


def navigation_record(onb: tuple[Any, ...], t: FloatArray, t0: float, h: float) -> dict[str, FloatArray] | None:
    """``Result.navigation`` of a kernel run at the times ``t`` (None without sensors)."""
    if onb[_T_OI][_OI_SENSING] == 0:
        return None
    nav = onb[_T_NAV]
    k = np.clip(np.rint((np.asarray(t) - t0) / h).astype(np.int64), 0, nav.shape[0] - 1)
    rows = nav[k]
    return {"mean": rows[..., _NV_MEAN : _NV_MEAN + NX].copy(), "std": rows[..., _NV_STD : _NV_STD + NX].copy(),
            "nees": rows[..., _NV_NEES].copy(), "innovation": rows[..., _NV_INNO : _NV_INNO + 6].copy()}  # fmt: skip


def current_field(params: OnboardParams, n: int) -> FloatArray:
    """A field current's (V_x, V_y) per agent (n, 2), as this kernel holds it (zeros for a Gauss-Markov current):
    what the SIMD lanes read too (:mod:`shoal.sim.engines.simd_current`)."""
    cur = params.current
    if cur is None or cur.gauss_markov is not None:
        return np.zeros((n, 2))
    return _current_tables(params, np.zeros((n, 1)), 1.0, 0, np.zeros(_N_OI, dtype=np.int64))[0]


def gauss_markov_args(params: OnboardParams) -> tuple[Any, ...] | None:
    """``(mean, sigma, mu, lower, upper, seed)`` of a Gauss-Markov current, the arguments of
    :func:`shoal.models.draws.gauss_markov_series` after the step (None: no such current)."""
    cur = params.current
    if cur is None or cur.gauss_markov is None:
        return None
    rec = _record(cur.gauss_markov, "current")
    if rec.feature != "current.gauss_markov":
        return None
    v = rec.values
    return v["mean"], v["sigma"], v["mu"], v["lower"], v["upper"], cur.seed


def earth_series(gm: FloatArray) -> FloatArray:
    """(V_x, V_y) (..., 2) of a Gauss-Markov series of (speed, direction) (..., 2)."""
    speed, direction = np.array(gm[..., 0]), np.array(gm[..., 1])
    return np.stack([speed * np.cos(direction), speed * np.sin(direction)], axis=-1)


def _current_tables(params: OnboardParams, X0: FloatArray, h: float, n_steps: int, oI: IntArray) -> tuple[Any, Any]:
    """The current per agent (N, 2) (a field, uniform in t, x, y: evaluated once) and the Gauss-Markov series (K, 2).

    The series is the process sampled on the step grid (:func:`shoal.models.draws.gauss_markov_series`,
    the numpy engine's draws), held per step as ``GaussMarkovSeries`` holds it; fills oI's flags.
    """
    n = X0.shape[0]
    cur = params.current
    cur_agent = np.zeros((n, 2))
    series = np.zeros((1, 2))
    if cur is None:
        return cur_agent, series
    oI[_OI_CURRENT], oI[_OI_KNOWN] = 1, int(cur.known)
    depth = np.zeros(n) if not cur.depth else np.broadcast_to(np.asarray(cur.depth, dtype=float), (n,)).copy()
    gm_args = gauss_markov_args(params)
    if gm_args is not None:
        mean, sigma, mu, lower, upper, seed = gm_args
        gm = draws.gauss_markov_series(mean, sigma, mu, lower, upper, seed, h, n_steps + 1)
        oI[_OI_SERIES] = 1
        return cur_agent, earth_series(gm)
    rec = _record(cur.gauss_markov if cur.gauss_markov is not None else cur.field, "current")
    v = rec.values
    if rec.feature == "current.shear":
        speed = current_model.shear_speed(v["surface_speed"], v["shear"], depth)
    else:  # current.constant
        speed = v["speed"]
    vx, vy = current_model.earth_current(speed, np.cos(v["direction"]), np.sin(v["direction"]))
    vx, vy = np.broadcast_to(vx, (n,)), np.broadcast_to(vy, (n,))
    return np.ascontiguousarray(np.stack([vx, vy], axis=-1), dtype=np.float64), series


def _sensing_tables(
    params: OnboardParams, n: int, h: float, n_steps: int, oI: IntArray, oF: FloatArray
) -> tuple[Any, Any, Any, Any]:
    """The sensors' draws (normal, uniform), the filter's initial covariance and the compass and gyro biases (N, 2);
    fills oI, oF."""
    normal = np.zeros((1, n, N_NORMAL))
    uniform = np.zeros((1, n, 3))
    P = np.zeros((n, NX, NX))
    bias = np.zeros((n, 2))
    sens = params.sensing
    if sens is None:
        return normal, uniform, P, bias
    oI[_OI_SENSING], oI[_OI_MODEL_INPUT] = 1, int(sens.model_input)
    su, ekf = _record(sens.suite, "sensors").values, _record(sens.ekf, "navigation").values
    oI[_OI_FIX_PERIOD] = sensor_model.fix_period(su["rate_hz"], h)
    normal, uniform = draws.sensor_noise(sens.seed, n_steps + 1, n)
    given = np.asarray(sens.initial_sigma, dtype=float)
    sig = np.zeros((n, NX))
    sig[:, : given.shape[-1]] = given  # ekf_init: the biases' variances 0 unless given
    for k in range(NX):
        P[:, k, k] = sig[:, k] * sig[:, k]
    bias[:, 0], bias[:, 1] = su["initial_bias"], su["initial_rate_bias"]
    g1, g2 = ekf["gate_1dof"], ekf["gate_2dof"]
    gates = [g if on else np.inf for g, on in zip((g2, g1, g2, g1), ekf["gated"], strict=True)]
    q, qb, qu = ekf["accel_psd"], ekf["bias_psd"], ekf["accel_psd_unlocked"]
    vals = {
        _OF_QU0: qu[0], _OF_QU1: qu[1], _OF_QU2: qu[2],
        _OF_Q3: qb[0], _OF_Q4: qb[1], _OF_QP: ekf["position_psd"], _OF_FSCALE: ekf["fault_accel_scale"],
        _OF_RBIAS_STEP: su["rate_bias_walk"] * np.sqrt(h),
        _OF_R_POS: ekf["position_sigma"] * ekf["position_sigma"], _OF_R_HEAD: ekf["heading_sigma"] * ekf["heading_sigma"],
        _OF_R_VEL: ekf["velocity_sigma"] * ekf["velocity_sigma"], _OF_R_RATE: ekf["rate_sigma"] * ekf["rate_sigma"],
        _OF_G_POS: gates[0], _OF_G_HEAD: gates[1], _OF_G_VEL: gates[2], _OF_G_RATE: gates[3],
        _OF_Q0: q[0], _OF_Q1: q[1], _OF_Q2: q[2],
        _OF_POS_SIGMA: su["position_sigma"], _OF_OUT_P: su["outlier_probability"],
        _OF_OUT_SIGMA: su["outlier_sigma"], _OF_DROP_P: su["dropout_probability"],
        _OF_HEAD_SIGMA: su["heading_sigma"], _OF_BIAS_STEP: su["bias_walk"] * np.sqrt(h),
        _OF_RATE_SIGMA: su["rate_sigma"], _OF_DVL_SIGMA: su["dvl_sigma"],
        _OF_P_LOSE: su["dvl_loss_rate"] * h, _OF_P_REGAIN: h / su["dvl_mean_loss_duration"],
    }  # fmt: skip
    for k, v in vals.items():
        oF[k] = v
    return normal, uniform, P, bias


def _rho_bound(fleet: Mapping[str, Any], unc: KernelRecord, eta: FloatArray, nu: FloatArray) -> FloatArray:
    """The uncertainty bound in body force (OnboardRun._rho_bound) from the uncertainty's record."""
    if unc.feature == "uncertainty.thesis":
        rho = stack(*uncertainty.thesis_bound(unc.values["scale"], eta[..., 2]))
    else:  # uncertainty.none
        rho = np.zeros_like(eta)
    return fdi_model.uncertainty_bound_body(fleet["M"], rho, unc.values["frame"])


def _estimator_tables(
    params: OnboardParams, fleet: KernelRecord, unc: KernelRecord, X0: FloatArray, h: float, t0: float,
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
    f = _record(est.fdi, "fdi").values
    vm = fleet.values
    M, D, q = vm["M"], vm["D"], vm["quadratic"]
    oI[_OI_EST], oI[_OI_EVERY], oI[_OI_CONFIRM] = 1, max(1, round(f["dt"] / h)), int(f["confirm_steps"])
    oI[_OI_EARTH] = int(unc.values["frame"] != "body_force")
    sigma_nu = np.zeros(3)
    if params.sensing is not None:
        su = _record(params.sensing.suite, "sensors").values
        sigma_nu = np.array([su["dvl_sigma"], su["dvl_sigma"], su["rate_sigma"]])
    J = fdi_model.jacobian_bound(M, D, q, est.speed_max, est.yaw_rate_max)
    a, bgain = f["tustin_a"], f["tustin_b"]
    sig_r = fdi_model.noise_sigma(a, bgain, f["beta"], f["dt"], min(f["gain"]), f["smoothing_time"], M, J, sigma_nu)
    fd[_FD_NOISE] = f["n_sigma"] * sig_r
    fd[_FD_CURB] = fdi_model.current_bound_body(M, D, q, est.design_current, est.speed_max, est.yaw_rate_max)
    jac[:] = J
    fd[_FD_HESS] = fdi_model.hessian_bound(M, q)
    fd[_FD_A], fd[_FD_BG], fd[_FD_FLOOR] = a, bgain, np.asarray(f["floor"])
    for k, v in {_OF_FDI_DT: f["dt"], _OF_BETA: f["beta"], _OF_WARMUP: f["warmup"], _OF_LAM: f["forgetting"],
                 _OF_MIN_EXC: f["min_excitation"], _OF_MAX_SEV: est.max_severity, _OF_DISC: f["dt"] ** 2 / 12.0,
                 _OF_RHO_SCALE: float(unc.values["scale"]), _OF_FDI_T: t0, _OF_FDI_T0: t0,
                 _OF_RELOCK: f["relock_hold"]}.items():  # fmt: skip
        oF[k] = v
    eta0, nu0 = X0[:, COL_ETA:COL_NU], X0[:, COL_NU:COL_XC]
    p = vm["params"]
    k0 = fossen3.coriolis_times(p, *(nu0[:, j] for j in range(DOF)), *(nu0[:, j] for j in range(DOF)))
    e0 = fossen3.damping_times(p, *(nu0[:, j] for j in range(DOF)), *(nu0[:, j] for j in range(DOF)))
    fd[_FD_NU] = nu0
    fd[_FD_C] = np.stack([k0[j] + e0[j] for j in range(DOF)], axis=-1)
    fd[_FD_B1] = fd[_FD_B] = _rho_bound(vm, unc, eta0, nu0)
    fd[_FD_K] = 1.0
    fd[_FD_P] = 1.0
    fd[_FD_DET] = np.nan
    fd[_FD_VSINCE] = -np.inf
    return fd, count, jac


def estimator_metadata(params: OnboardParams, onb: tuple[Any, ...], h: float) -> dict[str, object]:
    """The computed FDI's entries of ``Result.metadata`` from the kernel's tables (OnboardRun.metadata)."""
    est = params.estimator
    if est is None:
        return {}
    fd = onb[_T_FD]
    seconds = int(onb[_T_OI][_OI_STEPS]) * h
    return fdi_model.estimator_metadata(fd[_FD_DET], fd[_FD_K], seconds, _record(est.fdi, "fdi").values["dt"], fd[_FD_RATIO])


def onboard_metadata(params: OnboardParams, onb: tuple[Any, ...] | None = None) -> dict[str, object]:
    """What a run reports in ``Result.metadata`` about its on-board blocks (as the numpy engine does)."""
    out: dict[str, object] = {}
    if params.current is not None:
        out["current"] = "on"
    if params.sensing is not None:
        out["sensing"] = "on"
    if onb is not None and onb[_T_OI][_OI_SFDI] != 0:
        out.update(sensor_tables.sensor_fdi_metadata(onb[_T_SFDI]))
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


def held_estimate(onb: tuple[Any, ...] | None) -> tuple[FloatArray, FloatArray] | None:
    """The navigation estimate the controllers compute from now (eta_hat, nu_hat), each (N, 3); None with sensing off.

    Read from the on-board tables of a compiled run (the numpy engine's ``OnboardRun.view``).
    """
    if onb is None or onb[_T_OI][_OI_SENSING] == 0:
        return None
    xh = onb[_T_X]
    return xh[:, 0:3].copy(), xh[:, 3:NV].copy()


def _o_view(X: Any, onb: Any) -> Any:
    """What the controller computes from: ``X`` with the held estimate as pose and velocity (sensors on), else ``X``."""
    if onb[_T_OI][_OI_SENSING] == 0:
        return X
    xh = onb[_T_X]
    view = onb[_T_VIEW]
    n, nx = X.shape
    for i in range(n):
        for m in range(NV):
            view[i, m] = xh[i, m]
        for m in range(NV, nx):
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
        _o_sense_and_filter(k1, X, mp, fdi, onb)
    if oI[_OI_EST] != 0:
        _o_fdi(X, mp, fdi, onb)


def _o_effectiveness(i: Any, t: Any, fdi: Any) -> Any:
    """The effectiveness agent i believes its actuators have at ``t`` (OnboardRun.effectiveness), for the filter's
    prediction: the FDI reports' ``varsigma`` once agent i is reported (the computed FDI writes them), else 1."""
    return fdi.vsig[i] if t >= fdi.det_at[i] else 1.0


def _o_record(row: Any, x: Any, P: Any, X: Any, i: Any, tb0: Any, tb1: Any, A: Any) -> None:
    """The navigation record's row of agent i after its filter step: estimate, standard deviations and the NEES
    ``e^T P^-1 e`` over the states of positive variance (Cholesky of that block in ``A``, then a forward solve)."""
    for a in range(NX):
        row[_NV_MEAN + a] = x[a]
        row[_NV_STD + a] = np.sqrt(P[a, a])
    m = 0
    for a in range(NX):
        if P[a, a] > 0.0:
            mm = 0
            for b in range(NX):
                if P[b, b] > 0.0:
                    A[m, mm] = P[a, b]
                    mm += 1
            if a < NV:
                e = x[a] - X[i, a]
            else:
                e = x[a] - (tb0 if a == I_BPSI else tb1)
            A[m, NX] = navigation.wrap(e) if a == I_PSI else e
            m += 1
    nees = 0.0
    for j in range(m):
        s = A[j, j]
        for q in range(j):
            s -= A[j, q] * A[j, q]
        if s <= 0.0:
            nees = np.nan
            break
        d = np.sqrt(s)
        A[j, j] = d
        for r in range(j + 1, m):
            v = A[r, j]
            for q in range(j):
                v -= A[r, q] * A[j, q]
            A[r, j] = v / d
        z = A[j, NX]
        for q in range(j):
            z -= A[j, q] * A[q, NX]
        z = z / d
        A[j, NX] = z
        nees += z * z
    row[_NV_NEES] = nees


def _o_predict(i: Any, x: Any, P: Any, model_input: Any, t_prev: Any, mp: Any, fdi: Any, onb: Any, locked: Any) -> None:
    """Agent i's filter prediction over the step (ekf_predict), in place: the nominal model driven by the step's
    command times the effectiveness the agent believes in (``model_input``), else constant velocity; the acceleration
    noise of ``acceleration_noise`` (``locked``: a DVL sample this step)."""
    oF = onb[_T_OF]
    scr = onb[_T_SCR]
    tau_step = onb[_T_TAU]
    C = scr[0]
    Po = scr[1]
    xo = scr[3, 0]
    h = oF[_OF_H]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    qs = oF[_OF_FSCALE] if t_prev >= fdi.det_at[i] else 1.0  # a reported agent: the model is an estimate
    q0 = oF[_OF_Q0] * qs
    q1 = oF[_OF_Q1] * qs
    q2 = oF[_OF_Q2] * qs
    if not locked:  # no DVL sample: the prediction alone carries the velocity
        q0 = max(q0, oF[_OF_QU0])
        q1 = max(q1, oF[_OF_QU1])
        q2 = max(q2, oF[_OF_QU2])
    if model_input:
        p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
        k_eff = _o_effectiveness(i, t_prev, fdi)
        e0, e1, e2 = k_eff * tau_step[i, 0], k_eff * tau_step[i, 1], k_eff * tau_step[i, 2]
        a0, a1, a2 = fossen3.body_acceleration(p, x[I_U], x[I_V], x[I_R], e0, e1, e2)
    c = np.cos(x[I_PSI])
    s = np.sin(x[I_PSI])
    navigation.predict_state(x, h, c, s, a0, a1, a2, xo)
    navigation.predict_covariance(P, h, c, s, x[I_U], x[I_V], q0, q1, q2, oF[_OF_Q3], oF[_OF_Q4], oF[_OF_QP], C, Po, range(NX))
    _o_take(x, P, xo, Po)


def _o_sense(k1: Any, i: Any, X: Any, onb: Any, due: Any) -> Any:
    """Agent ``i``'s sensors at step ``k1`` on the true state (shoal.sensing.sensors.sense), with the sensor faults and
    the sensor FDI's exclusions; the measurements' flags, the DVL's lock and the walked biases updated. Returns
    (px, py, pos_valid, head, head_valid, rate, rate_valid, vu, vv, vel_valid, tb0, tb1): tb the biases of the
    measurements (the truth of the filter's bias states)."""
    oI = onb[_T_OI]
    oF = onb[_T_OF]
    normal = onb[_T_NORMAL]
    uniform = onb[_T_UNIFORM]
    bias = onb[_T_BIAS]
    lock = onb[_T_LOCK]
    meas = onb[_T_MEAS]
    h = oF[_OF_H]
    nr = normal[k1, i]
    un = uniform[k1, i]
    # ---- the sensors (shoal.sensing.sensors.sense)
    outlier = due and un[U_OUTLIER] < oF[_OF_OUT_P]
    px, py = sensor_model.position_fix(
        X[i, COL_ETA], X[i, COL_ETA + 1], oF[_OF_POS_SIGMA], oF[_OF_OUT_SIGMA],
        nr[N_POS_X], nr[N_POS_Y], nr[N_OUT_X], nr[N_OUT_Y], 1.0 if outlier else 0.0,
    )  # fmt: skip
    pos_valid = due and un[U_DROPOUT] >= oF[_OF_DROP_P]
    head = sensor_model.heading(X[i, COL_PSI], bias[i, 0], oF[_OF_HEAD_SIGMA], nr[N_HEADING])
    rate = sensor_model.with_noise(X[i, COL_NU + 2] + bias[i, 1], oF[_OF_RATE_SIGMA], nr[N_RATE])
    vu = sensor_model.with_noise(X[i, COL_NU], oF[_OF_DVL_SIGMA], nr[N_DVL_U])
    vv = sensor_model.with_noise(X[i, COL_NU + 1], oF[_OF_DVL_SIGMA], nr[N_DVL_V])
    vel_valid = lock[i] != 0
    if vel_valid:
        lock[i] = 0 if un[U_LOCK] < oF[_OF_P_LOSE] else 1
    else:
        lock[i] = 1 if un[U_LOCK] < oF[_OF_P_REGAIN] else 0
    head_valid = True
    rate_valid = True
    if onb[_T_SFAULT].shape[0] > 0:  # the sensor faults (shoal.sensing.sensors._with_faults)
        px, py, pos_valid, head, head_valid, rate, rate_valid, vu, vv, vel_valid = _o_sensor_faults(
            i, k1 * h, onb, nr, px, py, pos_valid, head, rate, vu, vv, vel_valid
        )
    head_arrived = head_valid  # before reconfiguration: the compass' exclusion trial reads it (_o_trial)
    sf_on = oI[_OI_SFDI] != 0
    if sf_on:  # reconfiguration: the isolated sensors' measurements are not used (onboard.without_excluded)
        pos_valid = pos_valid and not _o_excluded(onb, i, 0)
        head_valid = head_valid and not _o_excluded(onb, i, 1)
        vel_valid = vel_valid and not _o_excluded(onb, i, 2)
        rate_valid = rate_valid and not _o_excluded(onb, i, 3)
    meas[_MS_U, i], meas[_MS_V, i], meas[_MS_R, i], meas[_MS_VALID, i] = vu, vv, rate, 1.0 if vel_valid else 0.0
    tb0 = bias[i, 0]  # the biases of this step's measurements (the truth of the filter's bias states)
    tb1 = bias[i, 1]
    bias[i, 0] = sensor_model.bias_walk(bias[i, 0], oF[_OF_BIAS_STEP], nr[N_BIAS])
    bias[i, 1] = sensor_model.bias_walk(bias[i, 1], oF[_OF_RBIAS_STEP], nr[N_RATE_BIAS])
    return px, py, pos_valid, head, head_valid, rate, rate_valid, vu, vv, vel_valid, tb0, tb1, head_arrived


def _o_sense_and_filter(k1: Any, X: Any, mp: Any, fdi: Any, onb: Any) -> None:
    """The sensors at step ``k1`` on the true state and each agent's EKF step (sense, then ekf_step)."""
    oI = onb[_T_OI]
    oF = onb[_T_OF]
    xh = onb[_T_X]
    Ph = onb[_T_P]
    scr = onb[_T_SCR]
    nav = onb[_T_NAV]
    C = scr[0]
    Po = scr[1]
    K = scr[2]
    xo = scr[3, 0]
    h = oF[_OF_H]
    due = k1 % oI[_OI_FIX_PERIOD] == 0
    model_input = oI[_OI_MODEL_INPUT] != 0
    each = range(NX)
    t_prev = oF[_OF_T0] + (k1 - 1) * h
    t1 = oF[_OF_T0] + k1 * h
    for i in range(X.shape[0]):
        px, py, pos_valid, head, head_valid, rate, rate_valid, vu, vv, vel_valid, tb0, tb1, arrived = _o_sense(k1, i, X, onb, due)
        sf_on = oI[_OI_SFDI] != 0
        # ---- the filter (shoal.sensing.ekf.ekf_step)
        x = xh[i]
        P = Ph[i]
        _o_predict(i, x, P, model_input, t_prev, mp, fdi, onb, vel_valid)
        row = nav[k1, i]
        row[_NV_INNO] = px - x[I_X] if pos_valid else np.nan
        row[_NV_INNO + 1] = py - x[I_Y] if pos_valid else np.nan
        nis = navigation.update_two(x, P, I_X, I_Y, px, py, oF[_OF_R_POS], C, K, xo, Po, each)
        if pos_valid and nis <= oF[_OF_G_POS]:
            if sf_on:  # the sensor FDI's tests (shoal.models.sensors.run_sensor_tests)
                _o_test(onb, i, 0, nis, row[_NV_INNO], row[_NV_INNO + 1], t1)
            _o_take(x, P, xo, Po)
        y = navigation.wrap(head - (x[I_PSI] + x[I_BPSI]))
        row[_NV_INNO + 2] = y if head_valid else np.nan
        nis = navigation.update_sum(x, P, I_PSI, I_BPSI, y, oF[_OF_R_HEAD], C, K, xo, Po, each)
        if head_valid and nis <= oF[_OF_G_HEAD]:
            if sf_on:
                _o_test(onb, i, 1, nis, y, 0.0, t1)
            _o_take(x, P, xo, Po)
        row[_NV_INNO + 3] = vu - x[I_U] if vel_valid else np.nan
        row[_NV_INNO + 4] = vv - x[I_V] if vel_valid else np.nan
        nis = navigation.update_two(x, P, I_U, I_V, vu, vv, oF[_OF_R_VEL], C, K, xo, Po, each)
        if vel_valid and nis <= oF[_OF_G_VEL]:
            if sf_on:
                _o_test(onb, i, 2, nis, row[_NV_INNO + 3], row[_NV_INNO + 4], t1)
            _o_take(x, P, xo, Po)
        row[_NV_INNO + 5] = rate - (x[I_R] + x[I_BR]) if rate_valid else np.nan
        nis = navigation.update_sum(x, P, I_R, I_BR, rate - (x[I_R] + x[I_BR]), oF[_OF_R_RATE], C, K, xo, Po, each)
        if rate_valid and nis <= oF[_OF_G_RATE]:
            if sf_on and vel_valid:  # the gyro's test pauses without the DVL (onboard.OnboardRun._navigate)
                _o_test(onb, i, 3, nis, row[_NV_INNO + 5], 0.0, t1)
            _o_take(x, P, xo, Po)
        if sf_on and not vel_valid:
            sensor_model.pause_test(onb[_T_SFDI][i, 3], onb[_T_SFCFG][3, 0])
        if sf_on:
            _o_trial(onb, i, x, P, head, arrived, t1)
        _o_record(row, x, P, X, i, tb0, tb1, onb[_T_NSCR])


def _o_excluded(onb: Any, i: Any, s: Any) -> Any:
    """Whether agent ``i``'s sensor ``s`` is excluded: isolated by the sensor FDI, or on trial, with exclusion on for it."""
    row = onb[_T_SFDI][i, s]
    at = row[sensor_model.D_AT]
    return onb[_T_SFCFG][s, 2] != 0.0 and (at == at or sensor_model.in_trial(row))  # at == at: isolated (not NaN)


def _o_test(onb: Any, i: Any, s: Any, nis: Any, y0: Any, y1: Any, t: Any) -> None:
    """Sensor ``s``'s innovation test of agent ``i`` (:func:`shoal.models.sensors.sensor_test`)."""
    sensor_model.sensor_test(onb[_T_SFDI][i], s, onb[_T_SFCFG], nis, y0, y1, t)


def _o_trial(onb: Any, i: Any, x: Any, P: Any, head: Any, arrived: Any, t: Any) -> None:
    """The compass' exclusion trial of agent ``i`` after its filter step (:func:`shoal.models.sensors.trial_step`): the
    compass innovation against the filter's heading and bias, and its variance."""
    if not sensor_model.in_trial(onb[_T_SFDI][i, sensor_model.T_HEADING]):
        return
    oF = onb[_T_OF]
    y = navigation.wrap(head - (x[I_PSI] + x[I_BPSI]))
    var = oF[_OF_R_HEAD] + P[I_PSI, I_PSI] + 2.0 * P[I_PSI, I_BPSI] + P[I_BPSI, I_BPSI]
    sensor_model.trial_step(onb[_T_SFDI][i], onb[_T_SFCFG], y, var, arrived, t, oF[_OF_H])


def _o_sensor_faults(
    i: Any,
    t: Any,
    onb: Any,
    nr: Any,
    px: Any,
    py: Any,
    pos_valid: Any,
    head: Any,
    rate: Any,
    vu: Any,
    vv: Any,
    vel_valid: Any,
) -> Any:
    """Agent ``i``'s measurements at time ``t`` under the sensor faults (:func:`shoal.models.sensors.apply_faults`)."""
    sm = onb[_T_SFSCR]
    m = sm[0]
    n = sm[1]
    m[sensor_model.M_PX], m[sensor_model.M_PY], m[sensor_model.M_POS_OK] = px, py, 1.0 if pos_valid else 0.0
    m[sensor_model.M_HEAD], m[sensor_model.M_HEAD_OK], m[sensor_model.M_RATE], m[sensor_model.M_RATE_OK] = head, 1.0, rate, 1.0
    m[sensor_model.M_VU], m[sensor_model.M_VV], m[sensor_model.M_VEL_OK] = vu, vv, 1.0 if vel_valid else 0.0
    n[sensor_model.M_PX], n[sensor_model.M_PY], n[sensor_model.M_HEAD] = nr[N_POS_X], nr[N_POS_Y], nr[N_HEADING]
    n[sensor_model.M_RATE], n[sensor_model.M_VU], n[sensor_model.M_VV] = nr[N_RATE], nr[N_DVL_U], nr[N_DVL_V]
    sensor_model.apply_faults(onb[_T_SFAULT], float(i), t, m, n)
    return (m[sensor_model.M_PX], m[sensor_model.M_PY], m[sensor_model.M_POS_OK] != 0.0, m[sensor_model.M_HEAD],
            m[sensor_model.M_HEAD_OK] != 0.0, m[sensor_model.M_RATE], m[sensor_model.M_RATE_OK] != 0.0,
            m[sensor_model.M_VU], m[sensor_model.M_VV], m[sensor_model.M_VEL_OK] != 0.0)  # fmt: skip


def _o_fdi(X: Any, mp: Any, fdi: Any, onb: Any) -> None:
    """The computed FDI every ``m`` steps: bounds, fdi_step, summarize, and the controller's knowledge (LiveFDI).

    The command is summed over the FDI's step; then per agent (:func:`_o_fdi_agent`) its measured
    velocity (:func:`_o_fdi_measured`), its threshold's bound (:func:`_o_fdi_bound`) and each
    DOF's observer, decision and severity (:func:`_o_fdi_dof`).
    """
    det_at, vsig = fdi.det_at, fdi.vsig
    oI = onb[_T_OI]
    oF = onb[_T_OF]
    fd = onb[_T_FD]
    tau_step = onb[_T_TAU]
    n = X.shape[0]
    for i in range(n):
        for d in range(DOF):
            fd[_FD_TSUM, i, d] = fd[_FD_TSUM, i, d] + tau_step[i, d]
    oI[_OI_STEPS] += 1
    every = oI[_OI_EVERY]
    if oI[_OI_STEPS] % every != 0:
        return
    t1 = oF[_OF_FDI_T] + oF[_OF_FDI_DT]
    warm = t1 - oF[_OF_FDI_T0] >= oF[_OF_WARMUP] - 1e-9
    for i in range(n):
        active, fmax = _o_fdi_agent(i, X, mp, onb, every, t1, warm)
        # the controller's knowledge (LiveFDI.inform): reported faulty from now on, varsigma = 1 - max f_hat
        det_at[i] = -np.inf if active else np.inf
        vsig[i] = 1.0 - fmax
    oF[_OF_FDI_T] = t1


def _o_fdi_agent(i: Any, X: Any, mp: Any, onb: Any, every: Any, t1: Any, warm: Any) -> Any:
    """One agent's FDI step at ``t1`` (fdi_step and summarize): ``(any actuator reported, largest severity)``."""
    fd = onb[_T_FD]
    p = fossen3.from_tables(mp.M, mp.Minv, mp.D, mp.q, i)
    t0 = fd[_FD_TSUM, i, 0] / every
    t1c = fd[_FD_TSUM, i, 1] / every
    t2 = fd[_FD_TSUM, i, 2] / every
    fd[_FD_TSUM, i, 0] = 0.0
    fd[_FD_TSUM, i, 1] = 0.0
    fd[_FD_TSUM, i, 2] = 0.0
    valid, n0, n1, n2, psi = _o_fdi_measured(i, X, onb)
    back = valid and fd[_FD_VSINCE, i, 0] == np.inf  # the first valid sample after an outage (fdi_step)
    since = (t1 if back else fd[_FD_VSINCE, i, 0]) if valid else np.inf
    for d in range(DOF):
        fd[_FD_VSINCE, i, d] = since
    k0, k1, k2 = fossen3.coriolis_times(p, n0, n1, n2, n0, n1, n2)
    e0, e1, e2 = fossen3.damping_times(p, n0, n1, n2, n0, n1, n2)
    c0, c1, c2 = k0 + e0, k1 + e1, k2 + e2
    q0, q1, q2 = fossen3.mass_inv_times(p, t0 - c0, t1c - c1, t2 - c2)
    bound = _o_fdi_bound(i, mp, onb, psi, abs(q0), abs(q1), abs(q2))
    m0, m1, m2 = fossen3.mass_times(p, n0 - fd[_FD_NU, i, 0], n1 - fd[_FD_NU, i, 1], n2 - fd[_FD_NU, i, 2])
    if back:
        m0, m1, m2 = 0.0, 0.0, 0.0
    mom = (m0, m1, m2)
    nu = (n0, n1, n2)
    cc = (c0, c1, c2)
    tau = (t0, t1c, t2)
    ok = valid and warm and t1 - since >= onb[_T_OF][_OF_RELOCK] - 1e-9
    active = False
    fmax = 0.0
    for d in range(DOF):
        if _o_fdi_dof(i, d, onb, mom[d], tau[d], cc[d], nu[d], bound[d], ok, t1, back):
            active = True  # summarize: isolated actuators and their severity
            fmax = max(fmax, min(max(1.0 - fd[_FD_K, i, d], 0.0), onb[_T_OF][_OF_MAX_SEV]))
    return active, fmax


def _o_fdi_measured(i: Any, X: Any, onb: Any) -> Any:
    """What the FDI of agent i measures: ``(valid, u, v, r, psi)`` (DVL and gyro, the estimate without bottom lock;
    the true state without sensors)."""
    if onb[_T_OI][_OI_SENSING] != 0:
        meas = onb[_T_MEAS]
        xh = onb[_T_X]
        valid = meas[_MS_VALID, i] != 0.0
        n0 = meas[_MS_U, i] if valid else xh[i, I_U]
        n1 = meas[_MS_V, i] if valid else xh[i, I_V]
        return valid, n0, n1, meas[_MS_R, i], xh[i, I_PSI]
    return True, X[i, COL_NU], X[i, COL_NU + 1], X[i, COL_NU + 2], X[i, COL_PSI]


def _o_fdi_bound(i: Any, mp: Any, onb: Any, psi: Any, a0: Any, a1: Any, a2: Any) -> Any:
    """The threshold's deterministic bound of agent i: uncertainty (body force) + current + discretisation.

    ``a``: ``|M^-1 (tau - c(nu))|``, the acceleration's size.  The bounds are the 3-DOF model's
    (its M and M^-1 written out, the Jacobian bound's 3 x 3 blocks).
    """
    Mp, Mpi = mp.M, mp.Minv
    oF = onb[_T_OF]
    fd = onb[_T_FD]
    jac = onb[_T_JAC]
    rho0, rho1, rho2 = uncertainty.thesis_bound(oF[_OF_RHO_SCALE], psi)
    if onb[_T_OI][_OI_EARTH] != 0:  # earth-frame acceleration: sum_j |M_ij| rho'_j with rho' = (hypot, hypot, rho_psi)
        hy = np.hypot(rho0, rho1)
        rb0 = (abs(Mp[i, 0, 0]) * hy + abs(Mp[i, 0, 1]) * hy) + abs(Mp[i, 0, 2]) * rho2
        rb1 = (abs(Mp[i, 1, 0]) * hy + abs(Mp[i, 1, 1]) * hy) + abs(Mp[i, 1, 2]) * rho2
        rb2 = (abs(Mp[i, 2, 0]) * hy + abs(Mp[i, 2, 1]) * hy) + abs(Mp[i, 2, 2]) * rho2
    else:
        rb0, rb1, rb2 = rho0, rho1, rho2
    acc = (a0, a1, a2)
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
    return rb0 + fd[_FD_CURB, i, 0] + disc[0], rb1 + fd[_FD_CURB, i, 1] + disc[1], rb2 + fd[_FD_CURB, i, 2] + disc[2]


def _o_fdi_dof(i: Any, d: Any, onb: Any, mom: Any, tau: Any, cc: Any, nu: Any, bound: Any, ok: Any, t1: Any, back: Any) -> Any:
    """fdi_step of actuator d of agent i (Tustin residual, smoothing, decision, RLS); True once it is reported."""
    oF = onb[_T_OF]
    fd = onb[_T_FD]
    count = onb[_T_COUNT]
    dt = oF[_OF_FDI_DT]
    beta = oF[_OF_BETA]
    lam = oF[_OF_LAM]
    a = fd[_FD_A, i, d]
    bg = fd[_FD_BG, i, d]
    drive = ((mom - dt * tau) + (0.5 * dt) * (fd[_FD_C, i, d] + cc)) / dt
    r = a * fd[_FD_R, i, d] + bg * drive
    phi1 = a * fd[_FD_PHI1, i, d] + bg * tau
    b1 = a * fd[_FD_B1, i, d] + bg * bound
    rs = fd[_FD_RS, i, d] + beta * (r - fd[_FD_RS, i, d])
    if back:  # the first valid sample after an outage: the residual restarts (fdi_step)
        r = 0.0
        rs = 0.0
    phi = fd[_FD_PHI, i, d] + beta * (phi1 - fd[_FD_PHI, i, d])
    b = fd[_FD_B, i, d] + beta * (b1 - fd[_FD_B, i, d])
    thr = (b + fd[_FD_NOISE, i, d]) + fd[_FD_FLOOR, i, d]
    if abs(rs) > thr and ok:
        count[i, d] += 1
    else:
        count[i, d] = 0
    if count[i, d] >= onb[_T_OI][_OI_CONFIRM] and np.isnan(fd[_FD_DET, i, d]):
        fd[_FD_DET, i, d] = t1
    y = rs + phi
    pk = fd[_FD_P, i, d]
    kh = fd[_FD_K, i, d]
    if abs(phi) > oF[_OF_MIN_EXC] and ok:
        g = pk * phi / (lam + phi * pk * phi)
        fd[_FD_K, i, d] = kh + g * (y - kh * phi)
        fd[_FD_P, i, d] = min((pk - g * phi * pk) / lam, 1e6)
    fd[_FD_NU, i, d] = nu
    fd[_FD_C, i, d] = cc
    fd[_FD_R, i, d] = r
    fd[_FD_RS, i, d] = rs
    fd[_FD_PHI1, i, d] = phi1
    fd[_FD_PHI, i, d] = phi
    fd[_FD_B1, i, d] = b1
    fd[_FD_B, i, d] = b
    ratio = abs(rs) / thr
    if ratio > fd[_FD_RATIO, i, d] or np.isnan(ratio):
        fd[_FD_RATIO, i, d] = ratio
    return not np.isnan(fd[_FD_DET, i, d])


JITTED = (
    "_o_current", "_o_has_current", "_o_view", "_o_command", "_o_plant", "_o_take", "_o_after_step",
    "_o_sense_and_filter", "_o_effectiveness", "_o_predict", "_o_record", "_o_fdi_measured", "_o_fdi_bound", "_o_fdi_dof",
    "_o_fdi_agent", "_o_fdi", "_o_sensor_faults", "_o_test", "_o_sense", "_o_excluded", "_o_trial",
)  # fmt: skip
#: inlined into their callers (no call boundary, no reference counting of their array arguments in the loops)
INLINED = frozenset({"_o_test", "_o_sense", "_o_excluded", "_o_trial", "_o_current", "_o_take", "_o_effectiveness", "_o_predict",
                     "_o_has_current", "_o_view",
                     "_o_command", "_o_plant", "_o_fdi_measured", "_o_fdi_bound", "_o_fdi_dof", "_o_fdi_agent"})  # fmt: skip
