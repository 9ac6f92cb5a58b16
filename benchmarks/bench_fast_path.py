"""Wall time of the numpy path vs the numba fast path (shoal.sim.engines.scalar).

Scenario: 6 agents, semi-decentralized consensus DSC (``semi_desired``) on the
Fig. 3.2 ring, thesis 3.7 gains and uncertainty, leader
``[15 sin(t/8), t/3, pi/6]``, 100 s with rk4 at dt = 0.01 (10 000 steps).

Usage::

    PYTHONPATH=src python benchmarks/bench_fast_path.py [--t-final 100] [--repeat 3] [--cold]

``--cold`` points numba at an empty cache directory first, so the first fast
call includes the full compilation instead of loading the on-disk cache.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from shoal.control import ConsensusDSC, ConsensusGains, DSCGains
from shoal.formation.offsets import thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs.thesis import fig_3_2
from shoal.sim import FleetPlant, FleetProblem, rk4, simulate
from shoal.sim.engines.scalar import simulate_fast, supports
from shoal.vehicles import FleetModel, ThesisUncertainty, get_vehicle

FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader")


def scenario(t_final: float) -> FleetProblem:
    n = 6
    fleet = FleetModel(tuple(get_vehicle("thesis-model-1") for _ in range(n)))
    unc = ThesisUncertainty()
    sigma = np.array(thesis_formation(n).offsets)
    ctrl = ConsensusDSC(
        fleet,
        DSCGains.uniform(1.8, 2.9, 10.0, n),
        unc,
        fig_3_2(),
        ConsensusGains(2.0, 4.0, 0.1),
        sigma,
        scheme="semi_desired",
    )
    rng = np.random.default_rng(0)
    eta0 = sigma + rng.normal(scale=2.0, size=(n, 3))
    return FleetProblem(
        FleetPlant(fleet, unc),
        ctrl,
        Reference.from_text("15*sin(t/8)", "t/3", "pi/6"),
        eta0,
        np.zeros((n, 3)),
        t_final,
        sigma,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-final", type=float, default=100.0)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold", action="store_true", help="compile from scratch (empty numba cache)")
    args = ap.parse_args()
    if args.cold:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="shoal-numba-")

    prob = scenario(args.t_final)
    integ = rk4(args.dt)
    if not supports(prob, integ):
        raise SystemExit("fast path not available (is numba installed?)")
    steps = round(args.t_final / args.dt)
    print(f"6 agents, semi_desired, {args.t_final:g} s, rk4 dt={args.dt:g} ({steps} steps)")

    t = time.perf_counter()
    res_fast = simulate_fast(prob, integ, 1, 1e6)
    first = time.perf_counter() - t
    print(f"fast path, first call ({'compile' if args.cold else 'compile or cache load'}, incl. numba import): {first:8.3f} s")

    fast_times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        res_fast = simulate_fast(prob, integ, 1, 1e6)
        fast_times.append(time.perf_counter() - t)
    numpy_times = []
    for _ in range(max(1, min(args.repeat, 2))):
        t = time.perf_counter()
        res_np = simulate(prob, integrator=integ)
        numpy_times.append(time.perf_counter() - t)

    t_fast, t_np = min(fast_times), min(numpy_times)
    print(f"numpy path (best of {len(numpy_times)}):       {t_np:8.3f} s")
    print(f"fast path, warm (best of {len(fast_times)}):    {t_fast:8.3f} s")
    print(f"speed-up numpy / fast (warm):    {t_np / t_fast:8.1f} x")
    assert res_fast is not None
    diff = max(float(np.max(np.abs(getattr(res_np, f) - getattr(res_fast, f)))) for f in FIELDS)
    print(f"max |numpy - fast| over all recorded arrays: {diff:.3g}  (status {res_np.status} / {res_fast.status})")


if __name__ == "__main__":
    main()
