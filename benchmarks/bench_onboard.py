"""Speed of a run with a current and the sensors on: numpy engine against the compiled scalar kernel, one process.

Six vehicles, 100 s at dt = 0.01 (10 000 rk4 steps), a Gauss-Markov current known to the
controllers, the default sensors and EKF (the fault-free test scenario of tests/test_onboard.py
without the computed FDI).  The kernel is compiled (or loaded from the cache) before timing.

    python benchmarks/bench_onboard.py [--repeat 3] [--estimator]
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from bench_common import cpu_model

from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import validate
from shoal.sim import simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_onboard import _QUIET6  # the test scenario, one definition

#: The benchmarked scenario, with the computed FDI (``--estimator``) or without it.
WITH_FDI = _QUIET6.format(t_final=100.0).replace("dt = 0.05", "dt = 0.01") + (
    '[current]\nmodel = "gauss_markov"\nseed = 4\nknown = true\n[fdi.estimator]\ndesign_current = 0.5\n'
)
SCENARIO = WITH_FDI.replace('[fdi]\nsource = "estimator"\n', "").replace("[fdi.estimator]\ndesign_current = 0.5\n", "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--estimator", action="store_true", help="with the computed FDI ([fdi] source = 'estimator')")
    args = ap.parse_args()
    run = build_runs(validate(tomllib.loads(WITH_FDI if args.estimator else SCENARIO), "bench"), "bench")[0]
    p, integ = run.problem, run.integrator
    simulate(p, integrator=integ, record_every=10, engine="numba")  # compile or load the kernel
    best: dict[str, float] = {}
    results = {}
    for _ in range(args.repeat):
        for engine in ("numpy", "numba"):
            t = time.perf_counter()
            results[engine] = simulate(p, integrator=integ, record_every=10, engine=engine)  # type: ignore[arg-type]
            best[engine] = min(best.get(engine, np.inf), time.perf_counter() - t)
    diff = max(float(np.max(np.abs(getattr(results["numpy"], f) - getattr(results["numba"], f)))) for f in ("eta", "nu", "tau"))
    print(f"CPU: {cpu_model()}")
    what = "current + sensors + EKF" + (" + computed FDI" if args.estimator else "")
    print(f"6 vehicles, 100 s, dt 0.01, {what}; best of {args.repeat}")
    print(f"numpy {best['numpy']:.3f} s, numba {best['numba'] * 1e3:.1f} ms, ratio {best['numpy'] / best['numba']:.0f}x")
    print(f"max |numpy - numba| over eta, nu, tau: {diff:.3g}")


if __name__ == "__main__":
    main()
