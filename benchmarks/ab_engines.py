"""Interleaved A/B of the engine speed targets between two source trees (e.g. two commits).

Each round runs one fresh process per tree, alternating A and B, with the numba disk
cache warm (a first untimed round compiles).  Measures, single thread:

* SIMD kernel agent-steps/s, semi-decentralized DSC, N = 6, B = 100 (B*N = 600), 2000 steps;
* six agents x 100 s, ``simulate()`` warm, engine ``auto`` (target < 20 ms);
* 1000-run Monte-Carlo (6 agents x 100 s, ``simulate_batch``, record_every=100; target < 5 s);
* with ``--cold``: the cold compile of the SIMD kernel, CPU seconds of the first ``simulate_batch``
  call in a fresh process with an empty numba cache (``NUMBA_CACHE_DIR`` a new temporary
  directory), and numba's own split of it (``compiler_lock`` / ``llvm_lock`` wall seconds of the
  two dispatchers).

Usage::

    python benchmarks/ab_engines.py SRC_A SRC_B [--rounds 3] [--mc-runs 1000] [--cold]

where SRC_A, SRC_B are ``src`` directories (e.g. of ``git archive`` exports of two commits).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench_common import child_result

CHILD = r"""
import json, sys, time
sys.path.insert(0, {bench!r})
from run_all import fleet_problem
from shoal.sim import rk4, simulate
from shoal.sim.batch import simulate_batch
out = {{}}
probs = [fleet_problem(6, 20.0, seed=k) for k in range(100)]
best = []
for _ in range(3):
    st = {{}}
    simulate_batch(probs, rk4(0.01), 2000, 1e6, n_threads=1, stats=st)
    best.append(st["kernel"])
out["simd_MAS"] = 6 * 100 * 2000 / min(best) / 1e6
p = fleet_problem(6, 100.0)
simulate(p, integrator=rk4(0.01))
ts = []
for _ in range(7):
    t = time.perf_counter(); simulate(p, integrator=rk4(0.01)); ts.append(time.perf_counter() - t)
out["six_100s_ms"] = min(ts) * 1e3
mc = [fleet_problem(6, 100.0, seed=k) for k in range({mc})]
t = time.perf_counter(); simulate_batch(mc, rk4(0.01), 100, 1e6, n_threads=1); out["mc_s"] = time.perf_counter() - t
print("RESULT" + json.dumps(out))
"""


COLD = r"""
import json, sys, time
sys.path.insert(0, {bench!r})
from run_all import fleet_problem
from shoal.sim import rk4
from shoal.sim.batch import simulate_batch
probs = [fleet_problem(6, 1.0, seed=k) for k in range(8)]
t = time.process_time()
simulate_batch(probs, rk4(0.01), 100, 1e6, n_threads=1)
out = {{"cold_compile_cpu_s": time.process_time() - t}}
from shoal.sim.engines import simd
for name, d in (("many", simd._KERNEL), ("chunk", simd._k_chunk)):
    timers = next(iter(d.overloads.values())).metadata.get("timers", {{}})
    out.update({{f"{{name}}_{{k}}_s": v for k, v in timers.items()}})
print("RESULT" + json.dumps(out))
"""


def run(src: str, mc: int, cold: bool = False) -> dict[str, float]:
    bench = str(Path(src).resolve().parent / "benchmarks")
    if cold:
        return child_result(src, COLD.format(bench=bench), {"NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="shoal-cold-")})
    return child_result(src, CHILD.format(bench=bench, mc=mc))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src_a")
    ap.add_argument("src_b")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--mc-runs", type=int, default=1000)
    ap.add_argument("--cold", action="store_true", help="time the cold compile (empty numba cache) instead")
    args = ap.parse_args()
    if args.cold:
        cold: dict[str, list[dict[str, float]]] = {"A": [], "B": []}
        for k in range(args.rounds):
            for tag, src in (("A", args.src_a), ("B", args.src_b)) if k % 2 == 0 else (("B", args.src_b), ("A", args.src_a)):
                r = run(src, 0, cold=True)
                cold[tag].append(r)
                print(tag, {key: round(v, 2) for key, v in r.items()}, flush=True)
        a, b = (min(r["cold_compile_cpu_s"] for r in cold[t]) for t in ("A", "B"))
        print(f"cold compile CPU s (best of {args.rounds})  A {a:7.2f}  B {b:7.2f}  B/A {b / a:6.3f}")
        return
    run(args.src_a, 10)
    run(args.src_b, 10)  # compile / load caches
    rows: dict[str, list[dict[str, float]]] = {"A": [], "B": []}
    for k in range(args.rounds):
        for tag, src in (("A", args.src_a), ("B", args.src_b)) if k % 2 == 0 else (("B", args.src_b), ("A", args.src_a)):
            r = run(src, args.mc_runs)
            rows[tag].append(r)
            print(tag, {key: round(v, 3) for key, v in r.items()}, flush=True)
    a = {key: max(r[key] for r in rows["A"]) if key == "simd_MAS" else min(r[key] for r in rows["A"]) for key in rows["A"][0]}
    b = {key: max(r[key] for r in rows["B"]) if key == "simd_MAS" else min(r[key] for r in rows["B"]) for key in rows["B"][0]}
    for key in a:
        print(f"{key:14s} A {a[key]:9.3f}  B {b[key]:9.3f}  B/A {b[key] / a[key]:6.3f}")


if __name__ == "__main__":
    main()
