"""The compiled plant step of a REMUS 100 fleet: every vehicle's faults, Fossen's scheme and its FDI in one numba call.

The plant of :class:`shoal.study.path_following.PathStepper` (its ``finish``) is, per vehicle and step,
:func:`shoal.models.fossen6.remus_step_with_faults`: a stuck or hard-over fin held, a propeller losing effectiveness
driven and acting at ``sqrt(1 - severity)`` of its speed, one step of Fossen's scheme.  The numpy loop calls that
function vehicle by vehicle, then the FDI (:func:`shoal.models.remus_fdi.fdi_update`); :func:`_k_fleet` calls the
same functions, compiled from the same source, for the whole fleet in one call, on arrays.  The two agree to
rounding (numba's ``sin``, ``cos``, ``exp`` and integer powers are libm's and repeated products, numpy's on a Python
float its own loops): ``tests/test_path_engines.py``.

Each vehicle's :class:`~shoal.models.fossen6.Remus6` travels as a flat row of floats (:func:`pack_remus`, its
fields in declaration order, the matrices row-major) and is rebuilt inside the kernel (:func:`_k_remus`): a row
costs nothing to pass, a nested named tuple a few microseconds per call.

The model's functions are compiled apart (:func:`shoal.models.compiled.separately_compiled`), not inlined at
numba-IR level as the 3-DOF and thruster kernels inline theirs: inlined, the REMUS 100's call tree took 8 minutes
to compile; apart, 15 s (AMD EPYC, cold), and the step costs about 1 us per vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models import fossen6 as f6
from shoal.models import remus_fdi as rf
from shoal.models.compiled import compile_kernels, flat_row
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed, on_disk

FloatArray = NDArray[np.float64]

#: Floats of a packed :class:`~shoal.models.fossen6.Remus6`: five 6x6 matrices and the scalars of the hull, then
#: the actuators.
N_HULL_SCALARS = len(f6.Hull6._fields) - 5
N_ACTUATOR = len(f6.RemusActuators._fields)
N_REMUS = 5 * 36 + N_HULL_SCALARS + N_ACTUATOR


def pack_remus(p: f6.Remus6) -> FloatArray:
    """``p`` as :data:`N_REMUS` floats: the hull's fields in declaration order (each :class:`~shoal.models.fossen6.Mat6`
    row-major), then the actuators'."""
    h = p.hull
    mats = [float(x) for m in (h.M, h.Minv, h.MRB, h.MA, h.ca_mask) for row in m for x in row]
    if len(mats) != 5 * 36 or f6.Hull6._fields[:5] != ("M", "Minv", "MRB", "MA", "ca_mask"):
        raise AssertionError("pack_remus is out of step with fossen6.Hull6")
    scalars = [float(getattr(h, name)) for name in f6.Hull6._fields[5:]]
    return np.array(mats + scalars + [float(x) for x in p.act], dtype=np.float64)


def _k_row(a: Any, o: Any) -> Any:
    return f6.Row6(a[o], a[o + 1], a[o + 2], a[o + 3], a[o + 4], a[o + 5])


def _k_mat(a: Any, o: Any) -> Any:
    return f6.Mat6(_k_row(a, o), _k_row(a, o + 6), _k_row(a, o + 12), _k_row(a, o + 18), _k_row(a, o + 24), _k_row(a, o + 30))


def _k_remus(a: Any) -> Any:
    """The :class:`~shoal.models.fossen6.Remus6` of a row of :func:`pack_remus` (also plain Python: the tests
    check it rebuilds the model)."""
    s = 180  # the five matrices
    hull = f6.Hull6(
        _k_mat(a, 0), _k_mat(a, 36), _k_mat(a, 72), _k_mat(a, 108), _k_mat(a, 144),
        a[s], a[s + 1], a[s + 2], a[s + 3], a[s + 4], a[s + 5], a[s + 6],
        a[s + 7], a[s + 8], a[s + 9], a[s + 10], a[s + 11], a[s + 12],
        a[s + 13], a[s + 14], a[s + 15], a[s + 16], a[s + 17], a[s + 18], a[s + 19], a[s + 20],
        a[s + 21], a[s + 22], a[s + 23], a[s + 24], a[s + 25], a[s + 26], a[s + 27], a[s + 28], a[s + 29],
    )  # fmt: skip
    o = s + N_HULL_SCALARS
    act = f6.RemusActuators(
        a[o], a[o + 1], a[o + 2], a[o + 3], a[o + 4], a[o + 5], a[o + 6], a[o + 7], a[o + 8], a[o + 9],
        a[o + 10], a[o + 11], a[o + 12], a[o + 13], a[o + 14], a[o + 15], a[o + 16], a[o + 17], a[o + 18],
    )  # fmt: skip
    return f6.Remus6(hull, act)


def pack_fdi(p: rf.FdiParams) -> FloatArray:
    """``p`` as 7 floats in field order (what the kernel reads: :func:`_k_fdi` rebuilds it)."""
    out: FloatArray = flat_row(p)
    return out


def _k_fdi(a: Any) -> Any:
    """The :class:`~shoal.models.remus_fdi.FdiParams` of :func:`pack_fdi` (also plain Python)."""
    return rf.FdiParams(int(a[0]), a[1], a[2], a[3], a[4], a[5], a[6])


def _k_fleet(pp: Any, eta: Any, nu: Any, act: Any, cmd: Any, stuck: Any, fk: Any, fj: Any, fon: Any, fang: Any,
             fc: Any, t: Any, dt: Any, fdi_packed: Any, fdi: Any, surge: Any, rpm_per_speed: Any) -> Any:  # fmt: skip
    """One step ``dt`` of every vehicle from time ``t`` and its FDI at ``t + dt`` (in place); the first vehicle that
    diverged, or -1."""
    fdi_p = _k_fdi(fdi_packed)
    for i in range(eta.shape[0]):
        p = _k_remus(pp[i])
        e1, n1, a1, stuck[i] = f6.remus_step_with_faults(
            p, dt, t, (eta[i, 0], eta[i, 1], eta[i, 2], eta[i, 3], eta[i, 4], eta[i, 5]),
            (nu[i, 0], nu[i, 1], nu[i, 2], nu[i, 3], nu[i, 4], nu[i, 5]), (act[i, 0], act[i, 1], act[i, 2]),
            (cmd[i, 0], cmd[i, 1], cmd[i, 2]), fk[i], fj[i], fon[i], fang[i], fc[i], stuck[i],
        )  # fmt: skip
        for k in range(6):
            eta[i, k], nu[i, k] = e1[k], n1[k]
        for k in range(3):
            act[i, k] = a1[k]
        for k in range(6):
            if not math.isfinite(e1[k]):
                return i
        r, a = fdi[i], p.act
        st = (r[0], r[1], r[2], r[3], r[4], r[5], r[6], int(r[7]), r[8])
        new = rf.fdi_update(
            fdi_p, st, t + dt, dt, a1, (cmd[i, 0], cmd[i, 1], cmd[i, 2]), nu[i, 0] if math.isnan(surge[i]) else surge[i],
            rpm_per_speed, a.delta_max, a.n_max, a.t_delta, a.t_n, -1 if fk[i] == f6.REMUS_NO_FAULT else fj[i], fon[i],
        )  # fmt: skip
        r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8] = new  # a heterogeneous tuple: unpacked, not indexed
    return -1


def _build() -> Callable[..., Any]:
    drop_if_models_changed(_k_fleet)
    g = globals()
    # the models compiled apart (IR-inlined, fossen6 takes minutes to compile), the helpers inlined into the step
    compile_kernels(g, {"f6": "shoal.models.fossen6", "rf": "shoal.models.remus_fdi"},
                    ("_k_row", "_k_mat", "_k_remus", "_k_fdi"), ("_k_fleet",))  # fmt: skip
    kernel: Callable[..., Any] = g["_k_fleet"]
    return kernel


_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_build)


def build() -> Callable[..., Any]:
    """Compile (or load from numba's disk cache) :func:`_k_fleet`, once per process; imports numba lazily."""
    return _KERNEL.get()


def is_cached() -> bool:
    """Whether numba's disk cache holds the kernel for this source and these model sources (the next build loads
    it in a fraction of a second; else it compiles, about 15 s).  Reads the cache's index, compiles nothing."""
    return _KERNEL.built or on_disk(_k_fleet)


@dataclass(frozen=True)
class FleetPlant:
    """A fleet's plant as the kernel reads it: the packed vehicles (N, :data:`N_REMUS`, :func:`pack_remus`) and each
    vehicle's fault as :func:`shoal.models.fossen6.remus_step_with_faults` reads it: its kind (``fossen6.REMUS_*``),
    actuator (0 rudder, 1 stern plane, 2 propeller), onset (s; inf: none), the stuck angle (rad; nan: the angle at
    the onset) or the hard-over's sign as a number, the propeller's speed factor ``sqrt(1 - severity)`` (1: none).
    Its FDI (:func:`shoal.models.remus_fdi.fdi_update` after each vehicle's step): ``fdi`` the FDI's numbers
    (:func:`pack_fdi`) and
    ``rpm_per_speed`` the speed autopilot's feedforward (the steady speed of an rpm).
    Built by :func:`shoal.study.path_following.fleet_plant`."""

    packed: FloatArray
    kind: NDArray[np.int64]
    actuator: NDArray[np.int64]
    onset: FloatArray
    held_angle: FloatArray
    factor: FloatArray
    fdi: FloatArray
    rpm_per_speed: float

    def step(self, t: float, dt: float, eta: FloatArray, nu: FloatArray, act: FloatArray, cmd: FloatArray,
             stuck: FloatArray, fdi: FloatArray, surge: FloatArray) -> int:  # fmt: skip
        """Advance every vehicle one step ``dt`` from ``t`` in place (``eta``, ``nu`` (N, 6), ``act`` (N, 3), ``stuck``
        (N,), nan where no fin is held) and its FDI (``fdi`` (N, 9), each row a
        :data:`~shoal.models.remus_fdi.FdiNumbers`, on the measured surge ``surge`` (N,), nan: the true one after the
        step); the first vehicle that diverged (0-based), or -1."""
        k = build()
        return int(k(self.packed, eta, nu, act, cmd, stuck, self.kind, self.actuator, self.onset, self.held_angle,
                     self.factor, t, dt, self.fdi, fdi, surge, self.rpm_per_speed))  # fmt: skip
