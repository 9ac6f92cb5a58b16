"""Which compiled kernels a set of runs needs, and whether numba's disk cache already holds them (the cold-start notice).

The compiled engines (:mod:`shoal.sim.engines.simd_driver`, the ``"simd"`` kernel, and
:mod:`shoal.sim.engines.scalar`, the ``"scalar"`` one) are compiled by numba on their
first call in a new installation (about 30 s each) and loaded from numba's
on-disk cache afterwards (well under a second).  Commands that are about to
run use :func:`cold_kernels` to say so before the wait, instead of a progress
bar that stands still; nothing here prints.

The check is cheap: it reads the cache index of each kernel's dispatcher
(numba invalidates an index when the kernel's source file changes; the
fingerprint of :mod:`shoal.sim.engines.kernel_cache` covers the inlined model functions)
and looks for an entry compiled for this machine and this code; it compiles nothing.
It ignores the argument types (each kernel is called with one signature), so
it can only err towards "cached".
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Literal, Protocol

from shoal.sim.integrators import ExplicitRK, Integrator, rk4
from shoal.sim.simulate import AUTO_FAST_MIN_AGENT_STEPS, FleetProblem

Kernel = Literal["simd", "scalar"]

#: the order kernels are reported in
KERNELS: tuple[Kernel, ...] = ("simd", "scalar")

#: typical compile time of one kernel on a current x86 core, s (what the notice announces)
COMPILE_SECONDS = 30


def planned_kernel(problem: FleetProblem, integrator: Integrator | None = None, engine: str = "auto") -> Kernel | None:
    """The compiled kernel :func:`shoal.sim.simulate` will use for ``problem``; None for the numpy path.

    Follows the choice ``simulate`` makes (``engine``: ``"auto"``, ``"simd"``,
    ``"numba"`` or ``"numpy"``): simd if it supports the problem, else the scalar
    kernel, neither for runs too short to pay for loading a kernel.
    """
    integ = integrator if integrator is not None else rk4(0.01)
    if engine == "numpy":
        return None
    if engine == "auto" and isinstance(integ, ExplicitRK):
        agent_steps = (problem.t_final - problem.t0) / integ.dt * problem.plant.fleet.n_agents
        if agent_steps < AUTO_FAST_MIN_AGENT_STEPS:
            return None
    if engine in ("auto", "simd"):
        from shoal.sim.engines import simd_driver

        if simd_driver.unsupported_reason_many([problem], integ) is None:
            return "simd"
    if engine in ("auto", "numba"):
        from shoal.sim.engines import scalar

        if scalar.unsupported_reason(problem, integ) is None:
            return "scalar"
    return None


def _dispatcher(kernel: Kernel) -> Any:
    if kernel == "simd":
        from shoal.sim.engines import simd

        return simd.build()
    from shoal.sim.engines import scalar

    return scalar._build_kernel()


def is_cached(kernel: Kernel) -> bool:
    """Whether numba's disk cache holds ``kernel`` compiled for this machine and this code.

    True also when numba is missing or its cache cannot be read (nothing will
    be compiled then, or it cannot be told).
    """
    try:
        disp = _dispatcher(kernel)
    except ImportError:
        return True
    if getattr(disp, "overloads", None):
        return True  # already compiled or loaded in this process
    from shoal.sim.engines.kernel_cache import stamp_stale

    try:
        if stamp_stale(getattr(disp, "py_func", disp)):
            return False  # the model functions changed: the cached kernel will be dropped and recompiled
    except Exception:  # numba internals moved: assume cached rather than announce a wait that may not come
        return True
    cache = getattr(disp, "_cache", None)
    try:
        index = cache._cache_file._load_index()  # type: ignore[union-attr]
        want = cache._index_key(None, disp.targetctx.codegen())[1:]  # type: ignore[union-attr]
    except Exception:  # numba internals moved: assume cached rather than announce a wait that may not come
        return True
    return any(tuple(key[1:]) == tuple(want) for key in index)


class RunLike(Protocol):
    """What :func:`cold_start_notice` reads of a run (:class:`shoal.scenarios.BuiltRun` has it)."""

    @property
    def problem(self) -> FleetProblem: ...

    @property
    def integrator(self) -> Integrator: ...

    @property
    def engine(self) -> str: ...


def cold_kernels(runs: Iterable[tuple[FleetProblem, Integrator | None, str]]) -> list[Kernel]:
    """The kernels that ``runs`` (``(problem, integrator, engine)`` each) need and numba's cache lacks.

    Examples
    --------
    >>> cold_kernels([])
    []
    """
    needed = {planned_kernel(p, integ, engine) for p, integ, engine in runs}
    return [k for k in KERNELS if k in needed and not is_cached(k)]


def cold_start_message(kernels: Iterable[Kernel]) -> str | None:
    """The line a command shows before it compiles ``kernels`` (None when there are none).

    Examples
    --------
    >>> print(cold_start_message(["simd"]))
    compiling the simulation kernel (simd; first run only, about 30 s) ...
    >>> cold_start_message([]) is None
    True
    """
    names = list(kernels)
    if not names:
        return None
    what = "kernel" if len(names) == 1 else "kernels"
    return f"compiling the simulation {what} ({', '.join(names)}; first run only, about {COMPILE_SECONDS * len(names)} s) ..."


def cold_start_notice(runs: Iterable[RunLike]) -> str | None:
    """The line to show before ``runs`` start when they will compile kernels first; None when cached.

    ``runs`` are built runs (``problem``, ``integrator``, ``engine``), e.g.
    :func:`shoal.study.runner.all_runs` of a scenario.  Commands print it; the
    library never does.
    """
    return cold_start_message(cold_kernels((r.problem, r.integrator, r.engine) for r in runs))
