"""The compiled plant step of a REMUS 100 fleet: every vehicle's faults and Fossen's scheme in one numba call.

The plant of :class:`shoal.study.path_following.PathStepper` (its ``finish``) is, per vehicle and step,
:func:`shoal.models.fossen6.remus_step_with_faults`: a stuck or hard-over fin held, a propeller losing effectiveness
driven and acting at ``sqrt(1 - severity)`` of its speed, one step of Fossen's scheme.  The numpy loop calls that
function vehicle by vehicle; :func:`_k_fleet` calls the same function, compiled from the same source, for the whole
fleet in one call, on arrays.  The two agree to rounding (numba's ``sin``, ``cos``, ``exp`` and integer powers are
libm's and repeated products, numpy's on a Python float its own loops): ``tests/test_path_engines.py``.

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
from shoal.models.compiled import separately_compiled
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed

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


def _k_fleet(pp: Any, eta: Any, nu: Any, act: Any, cmd: Any, stuck: Any, fk: Any, fj: Any, fon: Any, fang: Any,
             fc: Any, t: Any, dt: Any) -> Any:  # fmt: skip
    """One step ``dt`` of every vehicle from time ``t`` (in place); the first vehicle that diverged, or -1."""
    for i in range(eta.shape[0]):
        e1, n1, a1, stuck[i] = f6.remus_step_with_faults(
            _k_remus(pp[i]), dt, t, (eta[i, 0], eta[i, 1], eta[i, 2], eta[i, 3], eta[i, 4], eta[i, 5]),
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
    return -1


_JITTED = ("_k_row", "_k_mat", "_k_remus", "_k_fleet")


def _build() -> Callable[..., Any]:
    import numba

    drop_if_models_changed(_k_fleet)
    g = globals()
    g["f6"] = separately_compiled("shoal.models.fossen6")  # not IR-inlined: minutes to compile
    for name in _JITTED:  # the helpers inlined into the step, the step compiled
        if name == "_k_fleet":
            g[name] = numba.njit(cache=True, error_model="numpy", nogil=True)(g[name])
        else:
            g[name] = numba.njit(cache=True, error_model="numpy", inline="always", nogil=True)(g[name])
    kernel: Callable[..., Any] = g["_k_fleet"]
    return kernel


_KERNEL: BuildOnce[Callable[..., Any]] = BuildOnce(_build)


def build() -> Callable[..., Any]:
    """Compile (or load from numba's disk cache) :func:`_k_fleet`, once per process; imports numba lazily."""
    return _KERNEL.get()


def is_cached() -> bool:
    """Whether numba's disk cache holds the kernel for this source and these model sources (the next build loads
    it in a fraction of a second; else it compiles, about 15 s).  Reads the cache's index, compiles nothing."""
    if _KERNEL.built:
        return True
    from shoal.sim.engines.kernel_cache import _cache_file, stamp_stale

    try:
        return not stamp_stale(_k_fleet) and bool(_cache_file(_k_fleet)._load_index())
    except Exception:  # numba internals moved: assume cached rather than announce a wait that may not come
        return True


@dataclass(frozen=True)
class FleetPlant:
    """A fleet's plant as the kernel reads it: the packed vehicles (N, :data:`N_REMUS`, :func:`pack_remus`) and each
    vehicle's fault as :func:`shoal.models.fossen6.remus_step_with_faults` reads it: its kind (``fossen6.REMUS_*``),
    actuator (0 rudder, 1 stern plane, 2 propeller), onset (s; inf: none), the stuck angle (rad; nan: the angle at
    the onset) or the hard-over's sign as a number, the propeller's speed factor ``sqrt(1 - severity)`` (1: none).
    Built by :func:`shoal.study.path_following.fleet_plant`."""

    packed: FloatArray
    kind: NDArray[np.int64]
    actuator: NDArray[np.int64]
    onset: FloatArray
    held_angle: FloatArray
    factor: FloatArray

    def step(self, t: float, dt: float, eta: FloatArray, nu: FloatArray, act: FloatArray, cmd: FloatArray,
             stuck: FloatArray) -> int:  # fmt: skip
        """Advance every vehicle one step ``dt`` from ``t`` in place (``eta``, ``nu`` (N, 6), ``act`` (N, 3), ``stuck``
        (N,), nan where no fin is held); the first vehicle that diverged (0-based), or -1."""
        k = build()
        return int(k(self.packed, eta, nu, act, cmd, stuck, self.kind, self.actuator, self.onset, self.held_angle,
                     self.factor, t, dt))  # fmt: skip
