"""Which compiled kernels a set of runs needs, and whether numba's disk cache already holds them (the cold-start notice).

The compiled engines (:mod:`shoal.sim.engines.simd_driver`, the ``"simd"`` kernel, and
:mod:`shoal.sim.engines.scalar`, the ``"scalar"`` one) are compiled by numba on their
first call in a new installation and loaded from numba's on-disk cache afterwards
(well under a second).  The scalar kernel is compiled once per *variant*: without
a network or on-board blocks, with the communication network's code
(:mod:`shoal.sim.engines.scalar_network`), with the on-board blocks' (currents,
sensors, EKF, computed FDI: :mod:`shoal.sim.engines.scalar_onboard`), or with both;
each is its own signature of the kernel and its own compile, and the ones with
the network or the on-board blocks take several times longer
(:data:`COMPILE_SECONDS`).  Commands that are about to
run use :func:`cold_kernels` to say so before the wait, instead of a progress
bar that stands still; nothing here prints.

The check is cheap: it reads the cache index of each kernel's dispatcher
(numba invalidates an index when the kernel's source file changes; the
fingerprint of :mod:`shoal.sim.engines.kernel_cache` covers the inlined model functions)
and looks for an entry compiled for this machine and this code; it compiles nothing.
For the scalar kernel it tells the variants apart by whether the signature's
network and on-board arguments are ``None``; it ignores the other argument
types, so it can only err towards "cached".
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Literal, Protocol

from shoal.sim.integrators import ExplicitRK, Integrator, rk4
from shoal.sim.simulate import AUTO_FAST_MIN_AGENT_STEPS, FleetProblem

Kernel = Literal["simd", "scalar"]
#: A compile the notice names: a kernel, and for the scalar kernel its variant.
Variant = Literal["simd", "scalar", "scalar+network", "scalar+onboard", "scalar+network+onboard"]

#: the order kernels are reported in
KERNELS: tuple[Kernel, ...] = ("simd", "scalar")
#: the order the compiles are reported in
VARIANTS: tuple[Variant, ...] = ("simd", "scalar", "scalar+network", "scalar+onboard", "scalar+network+onboard")

#: Typical cold compile of each variant, s of one core (what the notice announces).  Measured
#: (docs/performance.md): the SIMD kernel ~30 s, the plain scalar kernel ~25-30 s, the scalar
#: kernel with a network ~95 s (comm/delay), with a network and the on-board blocks 75-110 s;
#: with the on-board blocks alone, between the two (an estimate).
COMPILE_SECONDS: dict[Variant, int] = {
    "simd": 30,
    "scalar": 30,
    "scalar+network": 95,
    "scalar+onboard": 60,
    "scalar+network+onboard": 110,
}
#: How the notice names each variant.
VARIANT_NAMES: dict[Variant, str] = {
    "simd": "simd",
    "scalar": "scalar",
    "scalar+network": "scalar with the network",
    "scalar+onboard": "scalar with the on-board blocks",
    "scalar+network+onboard": "scalar with the network and the on-board blocks",
}
#: Positions of the network and on-board arguments in the scalar kernel's signature (``_k_run``).
_SCALAR_NET_ARG, _SCALAR_ONB_ARG = 9, 10


def planned_variant(problem: FleetProblem, integrator: Integrator | None = None, engine: str = "auto") -> Variant | None:
    """The kernel variant :func:`shoal.sim.simulate` will compile for ``problem``; None for the numpy path.

    :func:`planned_kernel`, and for the scalar kernel whether the run brings a
    network (``problem.has_network``) and on-board blocks (``problem.has_onboard``).
    """
    kernel = planned_kernel(problem, integrator, engine)
    if kernel != "scalar":
        return kernel
    net = bool(problem.has_network)
    onb = bool(problem.has_onboard)
    return "scalar+network+onboard" if net and onb else "scalar+network" if net else "scalar+onboard" if onb else "scalar"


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


def _is_variant(signature: Any, variant: Variant | str) -> bool:
    """Whether a signature of the scalar kernel is ``variant``'s (its network / on-board arguments ``None`` or not)."""
    if not variant.startswith("scalar"):
        return True
    try:
        net, onb = str(signature[_SCALAR_NET_ARG]), str(signature[_SCALAR_ONB_ARG])
    except (TypeError, IndexError, KeyError):
        return True  # cannot tell: err towards "cached"
    return (net != "none") == ("network" in variant) and (onb != "none") == ("onboard" in variant)


def is_cached(kernel: Kernel | Variant) -> bool:
    """Whether numba's disk cache holds ``kernel`` (or the scalar kernel's variant) compiled for this machine and this code.

    True also when numba is missing or its cache cannot be read (nothing will
    be compiled then, or it cannot be told).
    """
    variant = kernel
    kernel = "simd" if kernel == "simd" else "scalar"
    try:
        disp = _dispatcher(kernel)
    except ImportError:
        return True
    overloads = getattr(disp, "overloads", None)
    if overloads and any(_is_variant(sig, variant) for sig in overloads):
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
    return any(tuple(key[1:]) == tuple(want) and _is_variant(key[0], variant) for key in index)


class RunLike(Protocol):
    """What :func:`cold_start_notice` reads of a run (:class:`shoal.scenarios.BuiltRun` has it)."""

    @property
    def problem(self) -> FleetProblem: ...

    @property
    def integrator(self) -> Integrator: ...

    @property
    def engine(self) -> str: ...


def cold_kernels(runs: Iterable[tuple[FleetProblem, Integrator | None, str]]) -> list[Variant]:
    """The kernel variants that ``runs`` (``(problem, integrator, engine)`` each) need and numba's cache lacks.

    Examples
    --------
    >>> cold_kernels([])
    []
    """
    needed = {planned_variant(p, integ, engine) for p, integ, engine in runs}
    return [k for k in VARIANTS if k in needed and not is_cached(k)]


def _duration(seconds: int) -> str:
    """``about 95 s``, ``about 3 min``."""
    return f"about {seconds} s" if seconds < 120 else f"about {round(seconds / 60)} min"


def cold_start_message(kernels: Iterable[Variant]) -> str | None:
    """The line a command shows before it compiles ``kernels`` (None when there are none).

    Every variant is named, and the time is the sum of their typical compile
    times (:data:`COMPILE_SECONDS`), as numba compiles them one after the other.

    Examples
    --------
    >>> print(cold_start_message(["simd"]))
    compiling the simulation kernel (simd; first run only, about 30 s) ...
    >>> print(cold_start_message(["scalar+network"]))
    compiling the simulation kernel (scalar with the network; first run only, about 95 s) ...
    >>> print(cold_start_message(["simd", "scalar+network"]))
    compiling the simulation kernels (simd, scalar with the network; first run only, about 2 min) ...
    >>> cold_start_message([]) is None
    True
    """
    names = list(kernels)
    if not names:
        return None
    what = "kernel" if len(names) == 1 else "kernels"
    total = sum(COMPILE_SECONDS.get(k, COMPILE_SECONDS["scalar"]) for k in names)
    shown = ", ".join(VARIANT_NAMES.get(k, k) for k in names)
    return f"compiling the simulation {what} ({shown}; first run only, {_duration(total)}) ..."


def compile_status(kernel: Variant, number: int, count: int) -> str:
    """What a progress bar says while the run that compiles ``kernel`` starts (kernel ``number`` of ``count``).

    Examples
    --------
    >>> compile_status("scalar+network", 1, 2)
    'compiling kernel 1 of 2: scalar with the network, about 95 s ...'
    """
    seconds = COMPILE_SECONDS.get(kernel, COMPILE_SECONDS["scalar"])
    return f"compiling kernel {number} of {count}: {VARIANT_NAMES.get(kernel, kernel)}, {_duration(seconds)} ..."


def cold_start_notice(runs: Iterable[RunLike]) -> str | None:
    """The line to show before ``runs`` start when they will compile kernels first; None when cached.

    ``runs`` are built runs (``problem``, ``integrator``, ``engine``), e.g.
    :func:`shoal.study.runner.all_runs` of a scenario.  Commands print it; the
    library never does.
    """
    return cold_start_message(cold_kernels((r.problem, r.integrator, r.engine) for r in runs))
