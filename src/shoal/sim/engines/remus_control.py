"""The compiled guidance and autopilots of a REMUS 100 fleet: one numba call each per step.

Per vehicle and step, :class:`shoal.study.path_following.PathStepper`'s ``begin`` runs the LOS/ALOS guidance
(:func:`shoal.models.guidance.los_step`) and the vehicle's path variable and its rate
(:func:`~shoal.models.guidance.path_variable`), then, once the coordination has set the speed references, the
autopilots (:func:`shoal.models.autopilots.vehicle_commands`).  The numpy loop calls those functions vehicle by
vehicle; :func:`_k_guidance` and :func:`_k_commands` call the same functions, compiled from the same source, for the
whole fleet on arrays.  The gains travel as rows of floats (:func:`pack_los`, :func:`pack_autopilot` of
``LosGains.params``, ``AutopilotGains.params``), rebuilt as their named tuples inside the kernel.  Between the two
calls the exchange over the network is compiled too (:mod:`shoal.sim.engines.remus_network`); the coordination
stays numpy.

Like the fleet plant (:mod:`shoal.sim.engines.remus_plant`) the model modules are compiled apart
(:func:`shoal.models.compiled.separately_compiled`); the two kernels compile in a few seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models import autopilots as ap
from shoal.models import fossen6 as f6
from shoal.models import guidance as gd
from shoal.models.compiled import compile_kernels, flat_row, register_modules
from shoal.sim.engines.build_once import BuildOnce
from shoal.sim.engines.kernel_cache import drop_if_models_changed, on_disk

FloatArray = NDArray[np.float64]

#: Columns of the guidance's output rows: :class:`shoal.models.guidance.GuidanceOutput`'s fields (``finished`` as
#: 0 or 1).
GUIDANCE_COLUMNS = gd.GuidanceOutput._fields


def pack_los(p: gd.LosParams) -> FloatArray:
    """``p`` as 6 floats in field order (``adaptive`` as 0 or 1): a named tuple costs microseconds to pass to a
    compiled function per call, an array nothing (:func:`_k_los` rebuilds it inside)."""
    out: FloatArray = flat_row(p)
    return out


def _k_los(a: Any) -> Any:
    """The :class:`~shoal.models.guidance.LosParams` of :func:`pack_los` (also plain Python: the tests check it)."""
    return gd.LosParams(a[0], a[1], a[2] > 0.5, a[3], a[4], a[5])


def pack_autopilot(p: ap.AutopilotParams) -> FloatArray:
    """``p`` as 28 floats: the heading's fields (``smc`` as 0 or 1), the depth's, the speed's."""
    out: FloatArray = flat_row(p)
    return out


def _k_autopilot(a: Any) -> Any:
    """The :class:`~shoal.models.autopilots.AutopilotParams` of :func:`pack_autopilot`."""
    h = ap.HeadingParams(a[0] > 0.5, a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12], a[13])
    d = ap.DepthParams(a[14], a[15], a[16], a[17], a[18], a[19], a[20], a[21], a[22])
    return ap.AutopilotParams(h, d, ap.SpeedParams(a[23], a[24], a[25], a[26], a[27]))


def _k_guidance(paths: Any, packed: Any, state: Any, eta: Any, nu: Any, starts: Any, units: Any, dt: Any, out: Any,
                s: Any, s_rate: Any) -> None:  # fmt: skip
    """Every vehicle's guidance at its pose ``eta`` (N, 6) on its path ``paths[i]`` (N, W, 3): the output rows
    ``out`` (N, 7), the path variable ``s`` and its rate ``s_rate`` (from ``nu``), and the guidance state ``state``
    (N, 3: the leg as a float, ``beta_hat``, ``alpha_hat``) advanced in place; ``packed``: the gains (:func:`pack_los`)."""
    gains = _k_los(packed)
    last = paths.shape[1] - 2
    for i in range(eta.shape[0]):
        e = (eta[i, 0], eta[i, 1], eta[i, 2], eta[i, 3], eta[i, 4], eta[i, 5])
        g = gd.GuidanceState(int(state[i, 0]), state[i, 1], state[i, 2])
        o, st = gd.los_step(paths[i], gains, g, (e[0], e[1], e[2]), dt)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = o.psi_d, o.theta_d, o.z_d, o.along
        out[i, 4], out[i, 5], out[i, 6] = o.cross, o.vertical, 1.0 if o.finished else 0.0
        v = f6.euler_kinematics(e, (nu[i, 0], nu[i, 1], nu[i, 2], nu[i, 3], nu[i, 4], nu[i, 5]))
        s[i], s_rate[i] = gd.path_variable(starts, units, st.leg, last, o.along, v)
        state[i, 0], state[i, 1], state[i, 2] = st.leg, st.beta_hat, st.alpha_hat


def _k_commands(packed: Any, ast: Any, eta: Any, nu: Any, psi_d: Any, theta_d: Any, z_d: Any, u_d: Any, u_int: Any,
                active: Any, los_vertical: Any, stop_propeller: Any, abort_speed: Any, dt: Any, cmds: Any) -> None:  # fmt: skip
    """Every vehicle's autopilot commands ``cmds`` (N, 3); the autopilot states ``ast`` (N, 8) and the speed
    integrals ``u_int`` (N,) advanced in place; ``packed``: the gains (:func:`pack_autopilot`)."""
    p = _k_autopilot(packed)
    for i in range(eta.shape[0]):
        a = ast[i]
        st = ap.AutopilotState(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7])
        c, new, u_int[i] = ap.vehicle_commands(
            p, st, (eta[i, 0], eta[i, 1], eta[i, 2], eta[i, 3], eta[i, 4], eta[i, 5]),
            (nu[i, 0], nu[i, 1], nu[i, 2], nu[i, 3], nu[i, 4], nu[i, 5]), psi_d[i], theta_d[i], z_d[i], u_d[i],
            u_int[i], active[i], los_vertical, stop_propeller[i], abort_speed, dt,
        )  # fmt: skip
        cmds[i, 0], cmds[i, 1], cmds[i, 2] = c[0], c[1], c[2]
        for k in range(8):
            ast[i, k] = new[k]


def _build() -> tuple[Callable[..., Any], Callable[..., Any]]:
    drop_if_models_changed(_k_guidance)  # the module's cached kernels, both
    register_modules(("shoal.models.navigation",))  # the autopilots' ssa is its wrap
    g = globals()
    compile_kernels(g, {"gd": "shoal.models.guidance", "ap": "shoal.models.autopilots", "f6": "shoal.models.fossen6"},
                    ("_k_los", "_k_autopilot"), ("_k_guidance", "_k_commands"))  # fmt: skip
    return g["_k_guidance"], g["_k_commands"]


_BUILT: BuildOnce[tuple[Callable[..., Any], Callable[..., Any]]] = BuildOnce(_build)


def build() -> tuple[Callable[..., Any], Callable[..., Any]]:
    """Compile (or load from numba's disk cache) ``(_k_guidance, _k_commands)``, once per process; imports numba
    lazily."""
    return _BUILT.get()


def is_cached() -> bool:
    """Whether numba's disk cache holds both kernels for these sources (:func:`shoal.sim.engines.kernel_cache.on_disk`);
    compiles nothing."""
    return _BUILT.built or (on_disk(_k_guidance) and on_disk(_k_commands))
