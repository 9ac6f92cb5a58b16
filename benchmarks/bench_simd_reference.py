"""shoal's SIMD kernel against an independent numba kernel of a comparable closed loop, in one process.

Usage::

    python benchmarks/bench_simd_reference.py [--rounds 7] [--problems 100] [--steps 2000] [--sweep 1000]

Both run single-threaded on B problems of N = 6 agents (B*N = 600 at the default), rk4 at
dt = 0.01: shoal's semi-decentralized DSC batch through ``simulate_batch(..., n_threads=1)``
(its ``stats["kernel"]``: the compiled kernel only), and :mod:`reference_kernel` (heterogeneous
Fossen 3-DOF vehicles, DSC with its first-order filter, a consensus generator on a ring).  The
two are timed alternately, round by round (best of the rounds, wall and CPU time of the kernel
call), after one untimed call each (compilation).  Prints agent-steps/s of each, their ratio,
the flops per agent-step of each and the CPU's name.

``--sweep RUNS`` then times the whole command a user runs, ``shoal sweep FILE --monte-carlo RUNS --seed 1
-q`` of the healthy Monte-Carlo (``thesis/3.7.3``, ``semi_desired``, 100 s, six agents, the ``[monte_carlo]``
of :mod:`bench_common`) in a fresh process (wall, best of ``--rounds``, after one warm-up sweep), against
the reference kernel's time for the same agent-steps on every core: at its measured one-thread rate
times the cores (perfect scaling, no start-up, no records, no metrics: the bound a hand-written kernel
sets), and at its rate measured with one thread per core running at once (what the cores give together:
shared caches, memory and clock).  Target: the sweep within 2x of it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

from bench_common import cpu_model
from bench_realistic_sweep import agent_steps_per_draw, scenario, sweep
from reference_kernel import build, flops_per_agent_step, problems
from run_all import FLOPS_PER_AGENT_STEP, fleet_problem

from shoal.sim import rk4
from shoal.sim.batch import simulate_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--problems", type=int, default=100)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--sweep", type=int, default=0, help="also time `shoal sweep` of this many healthy draws (0: no)")
    args = ap.parse_args()
    n, b, steps = 6, args.problems, args.steps
    work = n * b * steps
    probs = [fleet_problem(n, steps * 0.01, seed=k) for k in range(b)]
    ref = build(n, b)
    X0, PAR, rad, om = problems(n, b)

    def run_shoal() -> tuple[float, float]:
        st: dict[str, float] = {}
        c = time.process_time()
        simulate_batch(probs, rk4(0.01), steps, 1e6, n_threads=1, stats=st)
        return st["kernel"], time.process_time() - c

    def run_ref() -> tuple[float, float]:
        X = X0.copy()
        w, c = time.perf_counter(), time.process_time()
        ref(X, PAR, rad, om, 0.01, steps)
        return time.perf_counter() - w, time.process_time() - c

    t = time.process_time()
    run_shoal()
    t_shoal = time.process_time() - t
    t = time.process_time()
    run_ref()
    t_ref = time.process_time() - t
    print(f"first call (compile or cache load), CPU s: shoal {t_shoal:.1f}, reference {t_ref:.1f}")
    res: dict[str, list[tuple[float, float]]] = {"shoal": [], "reference": []}
    for k in range(args.rounds):
        order = (("shoal", run_shoal), ("reference", run_ref))
        for name, fn in order if k % 2 == 0 else order[::-1]:
            res[name].append(fn())
    rate = {name: work / min(w for w, _ in r) for name, r in res.items()}
    fl = {"shoal": FLOPS_PER_AGENT_STEP, "reference": flops_per_agent_step(n)}
    print(f"CPU: {cpu_model()}; N = {n}, B = {b}, {steps} rk4 steps, one thread, best of {args.rounds} rounds")
    for name in ("shoal", "reference"):
        walls = ", ".join(f"{work / w / 1e6:.2f}" for w, _ in res[name])
        print(f"{name:10s} {rate[name] / 1e6:6.2f} M agent-steps/s (rounds: {walls}); "
              f"{fl[name]} flops per agent-step, {rate[name] * fl[name] / 1e9:5.1f} GFLOP/s")  # fmt: skip
    print(f"shoal / reference: {rate['shoal'] / rate['reference']:.3f} (agent-steps/s); "
          f"reference flops / shoal flops: {fl['reference'] / fl['shoal']:.2f}")  # fmt: skip
    if args.sweep > 0:
        all_cores = _reference_all_cores(ref, (X0, PAR, rad, om, steps), work, args.rounds)
        _whole_sweep(args.sweep, args.rounds, rate["reference"], all_cores)


def _reference_all_cores(ref: Any, data: tuple[Any, ...], work: int, rounds: int) -> float:
    """The reference kernel's agent-steps/s on every core, measured: one thread per core, each integrating its
    own copy of the same B problems at once (the kernel releases the GIL); best of ``rounds``."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    X0, PAR, rad, om, steps = data
    cores = os.cpu_count() or 1
    best = float("inf")
    with ThreadPoolExecutor(max_workers=cores) as pool:
        for _ in range(rounds):
            xs = [X0.copy() for _ in range(cores)]
            w = time.perf_counter()
            list(pool.map(lambda X: ref(X, PAR, rad, om, 0.01, steps), xs))
            best = min(best, time.perf_counter() - w)
    return cores * work / best


def _whole_sweep(runs: int, rounds: int, ref_rate: float, ref_all_cores: float) -> None:
    """``shoal sweep`` of ``runs`` healthy draws, whole command, against the reference kernel on every core:
    at its one-thread rate times the cores (perfect scaling) and at its measured every-core rate."""
    import os
    import tempfile

    import tomli_w

    raw = scenario("thesis/3.7.3", "semi_desired", "auto")
    work = runs * agent_steps_per_draw(raw)
    cores = os.cpu_count() or 1
    ideal = work / (ref_rate * cores)
    measured = work / ref_all_cores
    with tempfile.TemporaryDirectory(prefix="shoal-bench-ref-sweep-") as tmp:
        path = Path(tmp) / "healthy.toml"
        path.write_text(tomli_w.dumps(raw), encoding="utf-8")
        sweep(path, 2, Path(tmp) / "warm", None)
        walls = [sweep(path, runs, Path(tmp) / f"s{k}", None)[0] for k in range(rounds)]
    best = min(walls)
    print(f"`shoal sweep --monte-carlo {runs}` ({work / 1e6:.0f} M agent-steps), fresh process, wall s: "
          f"{', '.join(f'{w:.2f}' for w in walls)}; best {best:.2f} s")  # fmt: skip
    print(f"reference kernel for the same agent-steps on {cores} cores at its one-thread rate: {ideal:.2f} s; "
          f"sweep / reference: {best / ideal:.2f}x (target: within 2x)")  # fmt: skip
    print(f"reference kernel on {cores} cores at once, measured ({ref_all_cores / 1e6:.2f} M agent-steps/s, "
          f"{ref_all_cores / (ref_rate * cores):.2f} of perfect scaling): {measured:.2f} s; "
          f"sweep / reference: {best / measured:.2f}x; load average {os.getloadavg()[0]:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
