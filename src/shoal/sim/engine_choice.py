"""How ``engine="auto"`` picks an engine: the estimated wall time of every engine that can run a problem.

Each candidate engine's estimate is its **start-up** plus its **run**:

* start-up, for a compiled engine, from the state of its kernel (see
  :class:`KernelCache`): ``"loaded"`` (already called in this process: 0 s), ``"cached"``
  (numba's disk cache holds it: :data:`CACHE_LOAD_SECONDS` to import numba and load it),
  ``"cold"`` (to be compiled: :data:`shoal.sim.cold_start.COMPILE_SECONDS` of the
  kernel's variant, passed in as ``compile_seconds``).  The numpy engine starts at once.
* run: the compiled engines cost the same per agent-step whatever the fleet size
  (:data:`COMPILED_RATES`, agent-steps per second); the numpy engine is vectorised over
  the agents, so it costs a fixed time per step plus a little per agent-step
  (:data:`NUMPY_STEP_SECONDS`, :data:`NUMPY_AGENT_STEP_SECONDS`).  Each depends on what
  the problem brings (:data:`Kind`): the communication network and the on-board blocks
  (currents, sensors, the navigation filter, the computed FDI) make every engine slower.

``auto`` takes the cheapest estimate (ties: the order simd, numba, numpy) and records
why, with the estimates, in ``Result.metadata["engine_reason"]`` (the ``engine_reason``
column of ``runs.csv``), e.g. ``"numba: ~0.04 s (kernel cached; 600k agent-steps) <
numpy: ~1.2 s"``.  The start-up is charged once to the runs that share it: a command
that runs ``n`` problems passes ``shared_by=n`` (each run bears ``1/n`` of it), so a
long study compiles on a fresh install while a single short run does not.

The numbers are typical single-core times of one machine (docs/performance.md, "Engine
choice", measured by ``benchmarks/bench_engine_rates.py``); another machine scales them
alike, so the choice holds where their ratios do.  The engines agree to 1e-9, so the
choice changes the time of a run, not its numbers beyond that; a study that needs one
engine throughout asks for it (``simulation.engine``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

__all__ = [
    "CACHE_LOAD_SECONDS",
    "COMPILED_RATES",
    "NUMPY_AGENT_STEP_SECONDS",
    "NUMPY_STEP_SECONDS",
    "Estimate",
    "KernelCache",
    "KernelState",
    "Kind",
    "choose",
    "describe_choice",
    "estimate_compiled",
    "estimate_numpy",
    "kind_of",
]

#: What a problem brings that changes every engine's cost.
Kind = Literal["plain", "network", "onboard", "network+onboard"]
#: A compiled kernel's state: called in this process, in numba's disk cache, or to be compiled.
KernelState = Literal["loaded", "cached", "cold"]
#: A compiled engine's name, as ``Result.metadata["engine"]`` has it.
Compiled = Literal["simd", "numba"]

#: Seconds to import numba and load a kernel that numba's disk cache holds, in a process
#: that has not called it yet (measured 1.4-2.4 CPU s under load, ~0.6 s on a quiet
#: machine; docs/performance.md).
CACHE_LOAD_SECONDS = 1.5

#: The compiled engines' agent-steps per second on one core, per kind of problem (a
#: six-agent semi-decentralized run of the bundled scenarios, rk4, CPU seconds; flat in the
#: fleet size; with both the network and the on-board blocks, an estimate).
#: The SIMD kernel runs plain problems and packet networks; a kind it cannot run is absent.  A networked
#: problem runs one per lane (:mod:`shoal.sim.engines.simd_network`): alone, its chunk's seven other lanes
#: repeat it, so one run's rate is an eighth of the lanes' (~5e6 agent-steps/s per core in a batch since
#: the network's lane functions run without NRT).  The two network rates: benchmarks/bench_engine_rates.py
#: of 2026-12-24 (night; AMD EPYC: simd 0.70 M, numba 0.41 M, with numba plain at 1.18 M), scaled by the
#: plain rate to the day of the others (the scalar kernel's network functions run without NRT too).  The lanes
#: run currents (:mod:`shoal.sim.engines.simd_current`; sensors and the computed FDI stay on the scalar kernel,
#: so ``("simd", "onboard")`` applies to currents only): a lone ``env/current`` run (faults, FTC, a current)
#: 1.10 M agent-steps per CPU s on simd and 0.56 M on numba, with plain simd at 3.74 M (2026-12-25, AMD EPYC),
#: scaled to the table's day; with the network as well, an estimate (the network's rate, a little less).
COMPILED_RATES: dict[tuple[Compiled, Kind], float] = {
    ("simd", "plain"): 3.4e6,
    ("simd", "network"): 0.65e6,
    ("numba", "plain"): 1.1e6,
    ("numba", "network"): 0.38e6,
    ("simd", "onboard"): 1.0e6,
    ("simd", "network+onboard"): 0.6e6,
    ("numba", "onboard"): 0.58e6,
    ("numba", "network+onboard"): 0.25e6,
}

#: The numpy engine's seconds per step whatever the fleet size (Python overhead of the
#: stepper, the controller and the recorder over four rk4 stages), per kind of problem.
NUMPY_STEP_SECONDS: dict[Kind, float] = {
    "plain": 1.5e-3,
    "network": 2.0e-3,
    "onboard": 2.0e-3,
    "network+onboard": 2.5e-3,
}

#: The numpy engine's seconds per agent-step on top of :data:`NUMPY_STEP_SECONDS`
#: (the vectorised arithmetic; it matters for large fleets).
NUMPY_AGENT_STEP_SECONDS: dict[Kind, float] = {
    "plain": 9.0e-6,
    "network": 1.2e-5,
    "onboard": 1.2e-5,
    "network+onboard": 1.5e-5,
}


class KernelCache(Protocol):
    """Where ``auto`` learns the state of a kernel variant (:mod:`shoal.sim.cold_start` has the real one).

    ``is_loaded`` is asked first and must be cheap (no import, no build): a kernel that is
    not loaded is looked up in the disk cache only when its estimate could win.
    """

    def is_loaded(self, variant: str) -> bool:
        """Whether ``variant`` has been compiled or loaded in this process already."""
        ...

    def is_cached(self, variant: str) -> bool:
        """Whether numba's disk cache holds ``variant`` for this machine and this code."""
        ...


@dataclass(frozen=True)
class Estimate:
    """One engine's estimated wall time for a run: ``start_up`` (its share) plus ``run`` seconds.

    ``state`` is the compiled kernel's (None for numpy; ``"unloaded"`` where the disk cache
    was not read because even a cache load would lose); ``agent_steps`` the run's size.
    """

    engine: str
    start_up: float
    run: float
    state: KernelState | Literal["unloaded"] | None
    agent_steps: float

    @property
    def seconds(self) -> float:
        """The estimate: start-up share plus run."""
        return self.start_up + self.run

    def describe(self, details: bool = False) -> str:
        """``numba: ~0.04 s (kernel cached)``; ``details`` adds the run's agent-steps.

        Examples
        --------
        >>> Estimate("numba", 0.7, 0.4, "cached", 6e5).describe(True)
        'numba: ~1.1 s (kernel cached; 600k agent-steps)'
        >>> Estimate("numpy", 0.0, 1.234, None, 6e5).describe()
        'numpy: ~1.2 s'
        >>> Estimate("simd", 0.7, 0.001, "unloaded", 1200).describe()
        'simd: >= ~0.7 s (kernel not loaded)'
        """
        notes = []
        if self.state == "unloaded":
            head = f"{self.engine}: >= ~{_seconds(self.seconds)}"
            notes.append("kernel not loaded")
        else:
            head = f"{self.engine}: ~{_seconds(self.seconds)}"
            if self.state is not None:
                notes.append(f"kernel {self.state}" if self.state != "cold" else "kernel to compile")
        if details:
            notes.append(f"{_count(self.agent_steps)} agent-steps")
        return head + (f" ({'; '.join(notes)})" if notes else "")


def _seconds(s: float) -> str:
    """Two significant digits: ``0.04 s``, ``1.2 s``, ``95 s``, ``3.5 min``."""
    if s >= 120:
        return f"{s / 60:.2g} min"
    return f"{s:.2g} s" if s >= 1e-3 else "0.001 s"


def _count(n: float) -> str:
    """``1.2k``, ``600k``, ``36M``."""
    for scale, unit in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if n >= scale:
            return f"{n / scale:.3g}{unit}"
    return f"{n:.0f}"


def kind_of(has_network: bool, has_onboard: bool) -> Kind:
    """The cost kind of a problem with or without a network and on-board blocks.

    Examples
    --------
    >>> kind_of(True, False), kind_of(True, True)
    ('network', 'network+onboard')
    """
    if has_network and has_onboard:
        return "network+onboard"
    return "network" if has_network else "onboard" if has_onboard else "plain"


def estimate_numpy(kind: Kind, n_agents: int, n_steps: float) -> Estimate:
    """The numpy engine's estimate: ``n_steps * (NUMPY_STEP_SECONDS + n_agents * NUMPY_AGENT_STEP_SECONDS)``.

    Examples
    --------
    >>> round(estimate_numpy("plain", 6, 200).seconds, 4)
    0.3108
    """
    run = n_steps * (NUMPY_STEP_SECONDS[kind] + n_agents * NUMPY_AGENT_STEP_SECONDS[kind])
    return Estimate("numpy", 0.0, run, None, n_agents * n_steps)


def estimate_compiled(
    engine: Compiled, kind: Kind, agent_steps: float, state: KernelState, compile_seconds: float, shared_by: int = 1
) -> Estimate:
    """A compiled engine's estimate: its start-up in ``state`` (divided among ``shared_by`` runs) plus the run.

    ``compile_seconds``: the cold compile of the kernel's variant.

    Examples
    --------
    >>> e = estimate_compiled("numba", "plain", 2.2e6, "cached", 30.0)
    >>> round(e.start_up, 2), round(e.run, 2)
    (1.5, 2.0)
    >>> round(estimate_compiled("numba", "plain", 2.2e6, "cold", 30.0, shared_by=10).start_up, 2)
    3.0
    """
    start = {"loaded": 0.0, "cached": CACHE_LOAD_SECONDS, "cold": float(compile_seconds)}[state]
    rate = COMPILED_RATES.get((engine, kind))
    run = agent_steps / rate if rate else math.inf
    return Estimate(engine, start / max(1, shared_by), run, state, agent_steps)


def choose(
    candidates: Sequence[tuple[Compiled, str, float]],
    kind: Kind,
    n_agents: int,
    n_steps: float,
    cache: KernelCache,
    shared_by: int = 1,
) -> tuple[Estimate, list[Estimate]]:
    """The cheapest engine for a run, and every estimate made (cheapest first).

    Parameters
    ----------
    candidates
        The compiled engines that can run the problem, in order of preference, each as
        ``(engine, kernel variant, compile seconds of that variant)``; numpy is always a
        candidate, last.
    kind, n_agents, n_steps
        The problem's cost kind and size.
    cache
        The kernels' states.  A kernel that is not loaded is looked up in the disk cache
        only when a cache load could still win (the look-up imports numba).
    shared_by
        The number of runs that share each start-up (a command's runs).

    Examples
    --------
    >>> class Cache:
    ...     def is_loaded(self, variant): return False
    ...     def is_cached(self, variant): return True
    >>> best, _ = choose([("numba", "scalar", 30.0)], "plain", 6, 60_000, Cache())
    >>> best.engine, best.state
    ('numba', 'cached')
    >>> choose([("numba", "scalar", 30.0)], "plain", 6, 100, Cache())[0].engine
    'numpy'
    """
    agent_steps = float(n_agents) * float(n_steps)
    numpy = estimate_numpy(kind, n_agents, n_steps)
    made: list[Estimate] = []
    for engine, variant, compile_s in candidates:
        if cache.is_loaded(variant):
            made.append(estimate_compiled(engine, kind, agent_steps, "loaded", compile_s, shared_by))
            continue
        floor = estimate_compiled(engine, kind, agent_steps, "cached", compile_s, shared_by)
        if floor.seconds >= min([numpy.seconds, *(e.seconds for e in made)]):
            made.append(Estimate(engine, floor.start_up, floor.run, "unloaded", agent_steps))
            continue
        state: KernelState = "cached" if cache.is_cached(variant) else "cold"
        made.append(estimate_compiled(engine, kind, agent_steps, state, compile_s, shared_by))
    made.append(numpy)
    ranked = sorted(made, key=lambda e: e.seconds)  # stable: ties keep the order of preference
    return ranked[0], ranked


def describe_choice(ranked: Sequence[Estimate], shared_by: int = 1) -> str:
    """The reason ``auto`` records: the chosen estimate with the run's size, then the others, cheapest first.

    Examples
    --------
    >>> print(describe_choice([Estimate("numba", 0.0, 0.04, "loaded", 6e5), Estimate("numpy", 0.0, 1.2, None, 6e5)]))
    numba: ~0.04 s (kernel loaded; 600k agent-steps) < numpy: ~1.2 s
    """
    text = " < ".join(e.describe(details=k == 0) for k, e in enumerate(ranked))
    if shared_by > 1:
        text += f" (start-up shared by {shared_by} runs)"
    return text
