"""The compiled step of a 6-DOF vehicle's navigation: its sensors, sensor faults, filter and sensor FDI in one call.

What :class:`shoal.sensing.navigation6.Navigation6` runs at every step of a REMUS 100 on its own sensors, in the
compiled path-following engine (:func:`_k_navigate`): the truth of the filter's states, the sensors' measurement and
their faults (:mod:`shoal.models.sensors6`, the functions the numpy path calls too), the vehicle model's body
acceleration at the prior estimate under the measured actuators (:func:`shoal.models.fossen6.remus_rates`, and the
restoring moments' derivative by roll and pitch), the prediction and the updates of :mod:`shoal.models.navigation6`,
the sensor FDI's window tests, and the NEES and standard deviations of the record.  The numpy filter
(:mod:`shoal.sensing.ekf6`) stays the reference; the two agree to rounding (``tests/test_navigation6_compiled.py``).
After a test fires, the exclusion's re-run of the filter is Python calling the filter's step (:func:`_k_step`).

The models are compiled apart (:func:`shoal.models.compiled.separately_compiled`), as the other REMUS 100 kernels'.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models import fossen6 as f6
from shoal.models import navigation6 as n6
from shoal.models import sensors6 as ms6
from shoal.models.compiled import compile_kernels, register_modules
from shoal.sim.engines import remus_plant as rp
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed, on_disk

FloatArray = NDArray[np.float64]

#: :func:`_k_navigate`'s status for a state that is not finite or a negative variance (besides
#: :data:`~shoal.models.navigation6.OK` and :data:`~shoal.models.navigation6.SINGULAR`).
DIVERGED = 2


def _k_accel(pp: Any, x: Any, act: Any, accel: Any, jac: Any) -> None:
    """The model's body acceleration at ``x`` under the actuators ``act`` (still water) into ``accel`` (6), and its
    derivative by roll and pitch (:func:`shoal.models.fossen6.restoring_slopes`) into ``jac`` (6, 16)."""
    p = rp._k_remus(pp)
    eta = (x[0], x[1], x[2], x[3], x[4], x[5])
    nu = (x[6], x[7], x[8], x[9], x[10], x[11])
    a = (act[0], act[1], act[2])
    _, nu_dot, _ = f6.remus_rates(p, eta, nu, a, a)
    d_phi, d_theta = f6.restoring_slopes(p.hull, x[3], x[4])
    for i in range(6):
        accel[i] = nu_dot[i]
        for j in range(n6.NX6):
            jac[i, j] = 0.0
        jac[i, 3], jac[i, 4] = d_phi[i], d_theta[i]


def _k_step(x: Any, P: Any, q: Any, dt: Any, with_prediction: Any, aided: Any, pp: Any, act: Any, m: Any, lay: Any,
            fp: Any, excluded: Any, inno: Any, nis: Any, used: Any, arrived: Any, accel: Any, jac: Any, F: Any,
            w: Any, wk: Any) -> Any:  # fmt: skip
    """One step of the filter in place: the prediction (``with_prediction``; model-aided with ``aided``) and the
    updates; :data:`~shoal.models.navigation6.OK` or :data:`~shoal.models.navigation6.SINGULAR`."""
    if with_prediction:
        if aided:
            _k_accel(pp, x, act, accel, jac)
        n6.predict(x, P, dt, q, accel, jac, aided, F, wk[1], w)
    return n6.filter_update(x, P, m, lay, fp, excluded, inno, nis, used, arrived, wk)


def _k_navigate(k: Any, dt: Any, eta: Any, nu: Any, aided: Any, act: Any, st: Any, sp: Any, n: Any, u: Any,
                faults: Any, slots: Any, agent: Any, x: Any, P: Any, q: Any, pp: Any, lay: Any, fp: Any, excluded: Any,
                fdi_on: Any, nis_sum: Any, count: Any, y_sum: Any, fired_at: Any, estimate: Any, window_start: Any,
                samples: Any, threshold: Any, fired: Any, m: Any, truth: Any, inno: Any, nis: Any, used: Any,
                arrived: Any, std: Any, accel: Any, jac: Any, F: Any, w: Any, wk: Any, e: Any) -> Any:  # fmt: skip
    """One step ``k`` of a vehicle's navigation in place: the truth of the filter's states (``truth``), the sensors'
    measurement ``m`` of the truth ``eta``, ``nu`` (:func:`shoal.models.sensors6.measure`, the sensors' state ``st``
    advanced), its sensor faults (:func:`~shoal.models.sensors6.apply_faults`), the filter's step (:func:`_k_step`),
    the sensor FDI's window tests (with ``fdi_on``: :func:`~shoal.models.sensors6.fdi_window`, ``fired``) and the
    record's NEES and standard deviations.  Returns ``(status, nees, how many tests fired)``: the status
    :data:`~shoal.models.navigation6.SINGULAR` for a singular innovation covariance, :data:`DIVERGED` for a state
    that is not finite or a negative variance."""
    for i in range(6):
        truth[i], truth[6 + i] = eta[i], nu[i]
    for i in range(3):
        truth[12 + i] = st[1 + i]
    truth[15] = st[0]
    for i in range(m.shape[0]):
        m[i] = 0.0
    ms6.measure(sp, st, eta, nu, k, dt, n, u, m)
    t = k * dt
    if faults.shape[0] > 0:
        ms6.apply_faults(faults, slots, agent, t, m, n)
    status = _k_step(x, P, q, dt, k > 0, aided, pp, act, m, lay, fp, excluded, inno, nis, used, arrived, accel, jac,
                     F, w, wk)  # fmt: skip
    if status != n6.OK:
        return status, math.nan, 0
    n_fired = 0
    if fdi_on:
        n_fired = ms6.fdi_window(nis_sum, count, y_sum, fired_at, estimate, window_start, samples, threshold, t,
                                 used, nis, inno, fired)  # fmt: skip
    for i in range(n6.NX6):
        if not (math.isfinite(x[i]) and P[i, i] >= 0.0):
            return DIVERGED, math.nan, n_fired
    return status, n6.nees_std(x, P, truth, std, wk[0], e), n_fired


def _k_nees(x: Any, P: Any, truth: Any, std: Any, A: Any, e: Any) -> Any:
    """:func:`shoal.models.navigation6.nees_std` (a kernel of its own: the record's numbers)."""
    return n6.nees_std(x, P, truth, std, A, e)


#: The filter step, the NEES and the whole navigation step, compiled.
_Kernels = tuple[Callable[..., Any], Callable[..., Any], Callable[..., Any]]


def _build() -> _Kernels:
    drop_if_models_changed(_k_step)
    rp.build()  # the plant's helpers (its model row's rebuild, the fossen6 copy) compiled first: _k_accel calls them
    register_modules(("shoal.models.navigation", "shoal.models.sensors"))  # wrap; the sensor faults' arithmetic
    g = globals()
    compile_kernels(g, {"f6": "shoal.models.fossen6", "n6": "shoal.models.navigation6", "ms6": "shoal.models.sensors6"},
                    ("_k_accel",), ("_k_step", "_k_nees", "_k_navigate"))  # fmt: skip
    return g["_k_step"], g["_k_nees"], g["_k_navigate"]


_KERNELS: BuildOnce[_Kernels] = BuildOnce(_build)


def build() -> _Kernels:
    """Compile (or load from numba's disk cache) :func:`_k_step`, :func:`_k_nees` and :func:`_k_navigate`, once per
    process."""
    return _KERNELS.get()


def is_cached() -> bool:
    """Whether numba's disk cache holds the kernels for this source and these model sources (reads the cache's
    index, compiles nothing)."""
    return _KERNELS.built or all(on_disk(k) for k in (_k_step, _k_nees, _k_navigate))


class CompiledFilter6:
    """The compiled step of one vehicle's filter (:class:`shoal.sensing.navigation6.FilterKernel`), which
    :meth:`Navigation6.start` builds with ``kernel=CompiledFilter6``.

    Parameters
    ----------
    numbers
        The filter's numbers (:func:`shoal.sensing.ekf6.filter_numbers`: the ``F_*`` row of
        :mod:`shoal.models.navigation6`).
    layout
        Where the filter's values are in the measurement vector (:data:`shoal.sensing.ekf6.FILTER_LAYOUT`).
    model
        The model of a model-aided prediction (``None``: constant velocity).

    After each :meth:`step`, per sensor of the filter: ``arrived``, ``inno`` (6, 3), ``nis`` (6), ``used``.
    """

    def __init__(self, numbers: FloatArray, layout: NDArray[np.int64], model: f6.Remus6 | None) -> None:
        self._step, self._nees, self._navigate = build()
        if numbers.shape != (n6.N_FILTER,) or layout.shape != (n6.N_LAYOUT,):
            raise AssertionError("the filter's numbers or layout are out of step with shoal.models.navigation6")
        self.fp = np.ascontiguousarray(numbers, dtype=np.float64)
        self.layout = np.ascontiguousarray(layout, dtype=np.int64)
        self.pp = rp.pack_remus(model) if model is not None else np.zeros(rp.N_REMUS)
        self.model = model is not None
        self.inno = np.zeros((n6.N_SENSORS6, 3))
        self.nis = np.zeros(n6.N_SENSORS6)
        self.used = np.zeros(n6.N_SENSORS6, dtype=np.bool_)
        self.arrived = np.zeros(n6.N_SENSORS6, dtype=np.bool_)
        self.act = np.zeros(3)
        self.accel = np.zeros(6)
        self.jac = np.zeros((6, n6.NX6))
        self.F = np.zeros((n6.NX6, n6.NX6))
        self.w = np.zeros((12, 3, 3))
        self.wk = np.zeros((8, n6.NX6, n6.NX6))
        self.e = np.zeros(n6.NX6)
        self.m = np.zeros(ms6.N6_SLOTS)
        self.truth = np.zeros(n6.NX6)
        self.std = np.zeros(n6.NX6)
        self.fired = np.zeros(n6.N_SENSORS6, dtype=np.bool_)
        self._no_fdi = (np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros(0),
                        np.zeros(0), np.zeros(0))  # fmt: skip

    def _actuators(self, act_prev: tuple[float, ...] | None) -> bool:
        """Whether the prediction is model-aided (a model, and the actuators of the step before), those actuators
        put where the kernel reads them."""
        if not self.model or act_prev is None:
            return False
        self.act[:] = act_prev
        return True

    def step(self, x: FloatArray, P: FloatArray, q: FloatArray, dt: float, predict: bool, m: FloatArray,
             act_prev: tuple[float, ...] | None, excluded: NDArray[np.bool_]) -> int:  # fmt: skip
        """Predict (with ``predict``; model-aided on the actuators ``act_prev`` where given) and update ``x``, ``P``
        in place, except the ``excluded`` sensors (6); :data:`~shoal.models.navigation6.OK`, or
        :data:`~shoal.models.navigation6.SINGULAR` for a singular innovation covariance."""
        aided = self._actuators(act_prev)
        return int(self._step(x, P, q, dt, predict, aided, self.pp, self.act, m, self.layout, self.fp, excluded,
                              self.inno, self.nis, self.used, self.arrived, self.accel, self.jac, self.F, self.w,
                              self.wk))  # fmt: skip

    def navigate(self, k: int, dt: float, eta: tuple[float, ...], nu: tuple[float, ...], act_prev: tuple[float, ...] | None,
                 sensors: FloatArray, suite: FloatArray, n: FloatArray, u: FloatArray, faults: FloatArray,
                 slots: FloatArray, agent: int, x: FloatArray, P: FloatArray, q: FloatArray,
                 excluded: NDArray[np.bool_], fdi: tuple[FloatArray, ...] | None) -> tuple[int, float, int]:  # fmt: skip
        """A whole step ``k`` of the vehicle's navigation (:func:`_k_navigate`): the truth ``eta``, ``nu`` measured
        by the sensors (their state ``sensors`` (5) advanced, the suite's numbers ``suite``, the step's draws ``n``,
        ``u``), its sensor faults (``faults``: the run's fault table, ``slots``: :func:`shoal.sensing.faults6.fault_slots`),
        the filter predicted (on the actuators ``act_prev``) and updated in place, and the sensor FDI's window tests
        (``fdi``: its state's ``nis_sum``, ``count``, ``y_sum``, ``fired_at``, ``estimate``, ``window_start``,
        ``samples``, ``threshold`` arrays, updated in place; ``None``: none, or before its warm-up).  Returns
        ``(status, nees, how many tests fired)`` (status 0: done, else :data:`~shoal.models.navigation6.SINGULAR`
        or :data:`DIVERGED`); then ``m``, ``truth``, ``inno``, ``nis`` (NaN where a sensor did not arrive),
        ``used``, ``arrived``, ``std`` and ``fired`` hold the step's."""
        aided = self._actuators(act_prev)
        f = fdi if fdi is not None else self._no_fdi
        status, nees, n_fired = self._navigate(
            k, dt, eta, nu, aided, self.act, sensors, suite, n, u, faults, slots, agent, x, P, q, self.pp, self.layout,
            self.fp, excluded, fdi is not None, f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], self.fired, self.m,
            self.truth, self.inno, self.nis, self.used, self.arrived, self.std, self.accel, self.jac, self.F, self.w,
            self.wk, self.e,
        )  # fmt: skip
        return int(status), float(nees), int(n_fired)

    def nees_std(self, x: FloatArray, P: FloatArray, truth: FloatArray) -> tuple[float, FloatArray]:
        """The NEES of ``x`` against ``truth`` (NaN for a singular ``P``) and the standard deviations (NaN for a
        negative variance)."""
        std = np.empty(n6.NX6)
        return float(self._nees(x, P, truth, std, self.wk[0], self.e)), std
