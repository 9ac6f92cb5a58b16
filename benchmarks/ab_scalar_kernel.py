"""Interleaved A/B of the compiled scalar kernel between two source trees (e.g. two commits).

Each round runs one fresh process per tree, alternating A and B:

* warm: the six agents x 100 s of ``thesis/3.7.2`` (or ``--scenario``; rk4, dt = 0.01, 10 000 steps), every run,
  ``simulate(problem, engine="numba")`` with numba's disk cache warm (a first untimed call loads
  it); the best of ``--repeat`` calls per scheme, in ms;
* with ``--cold``: a fresh process with an empty numba cache (``NUMBA_CACHE_DIR`` a new temporary
  directory) runs one short problem: CPU and wall seconds of that first call, which compiles the
  scalar kernel ``_k_run`` and everything it calls.

Usage::

    python benchmarks/ab_scalar_kernel.py SRC_A SRC_B [--rounds 3] [--repeat 7] [--cold] [--scenario NAME]

where SRC_A, SRC_B are ``src`` directories (e.g. of ``git archive`` exports of two commits).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

from bench_common import child_result, cpu_model

WARM = r"""
import dataclasses, json, time
from shoal.scenarios.loader import load_scenario
from shoal.sim import simulate
from shoal.study.runner import all_runs
out = {{}}
for run in all_runs(load_scenario({scenario!r})):
    p = run.problem
    simulate(p, integrator=run.integrator, engine="numba")
    ts = []
    for _ in range({repeat}):
        t = time.perf_counter()
        simulate(p, integrator=run.integrator, engine="numba")
        ts.append(time.perf_counter() - t)
    out[f"{{run.case}}/{{run.scheme}}".lstrip("/")] = min(ts) * 1e3
print("RESULT" + json.dumps(out))
"""

COLD = r"""
import dataclasses, json, time
from shoal.scenarios.loader import load_scenario
from shoal.sim import simulate
from shoal.study.runner import all_runs
run = next(iter(all_runs(load_scenario("thesis/3.7.2"))))
p = dataclasses.replace(run.problem, t_final=0.5)
c, w = time.process_time(), time.perf_counter()
simulate(p, integrator=run.integrator, engine="numba")
print("RESULT" + json.dumps({{"cold_cpu_s": time.process_time() - c, "cold_wall_s": time.perf_counter() - w}}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src_a")
    ap.add_argument("src_b")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--cold", action="store_true", help="also time the cold compile (empty numba cache)")
    ap.add_argument("--scenario", default="thesis/3.7.2", help="the bundled scenario of the warm runs")
    args = ap.parse_args()

    print(f"CPU: {cpu_model()}")
    for src in (args.src_a, args.src_b):  # warm the caches of both trees
        child_result(src, WARM.format(repeat=1, scenario=args.scenario))
    rows: dict[str, dict[str, list[float]]] = {"A": {}, "B": {}}
    for _ in range(args.rounds):
        for tag, src in (("A", args.src_a), ("B", args.src_b)):
            res = child_result(src, WARM.format(repeat=args.repeat, scenario=args.scenario))
            if args.cold:
                with tempfile.TemporaryDirectory(prefix="shoal-numba-") as tmp:
                    res.update(child_result(src, COLD.format(), {"NUMBA_CACHE_DIR": tmp}))
            for k, v in res.items():
                rows[tag].setdefault(k, []).append(v)
    print(f"{'measure':<22} {'A (median)':>12} {'B (median)':>12} {'B / A':>7}   rounds A | B  (ms; cold: s)")
    for k in rows["A"]:
        a, b = statistics.median(rows["A"][k]), statistics.median(rows["B"][k])
        spread = " ".join(f"{x:.4g}" for x in rows["A"][k]) + " | " + " ".join(f"{x:.4g}" for x in rows["B"][k])
        print(f"{k:<22} {a:>12.4g} {b:>12.4g} {b / a:>7.3f}   {spread}")


if __name__ == "__main__":
    main()
