"""All performance benchmarks of the issue "speed and scale", side by side in one run.

Usage::

    python benchmarks/run_all.py [--quick]

(a) agent-steps/s of the semi-decentralized DSC against B*N = 6 .. 96000 (1 and 2 threads, old and new path),
(b) thesis 3.7.2 end to end (fresh process, warm) and the six-agent 100 s single run,
(c) a 1000-run Monte-Carlo (6 agents x 100 s) via simulate_batch,
(d) pure-Python per-agent loop and python-control baselines (checked first),
(e) fraction of the machine's measured FMA peak,
(f) cost against N = 10 .. 3000 on a sparse graph (linear in agents + edges).
Not part of the unit tests.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from shoal.control import ConsensusDSC, ConsensusGains, DSCGains
from shoal.formation.offsets import thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs import from_edges
from shoal.graphs.thesis import fig_3_2
from shoal.sim import FleetPlant, FleetProblem, rk4, simulate
from shoal.sim.batch import simulate_batch
from shoal.vehicles import FleetModel, ThesisUncertainty, get_vehicle

REF = Reference.from_text("15*sin(t/8)", "t/3", "pi/6")
#: hand count of the floating-point operations the SIMD kernel executes for one agent-step (rk4,
#: semi-decentralized consensus DSC, vector norm, analytic z1d_ddot, Fig. 3.2 graph: 2 off-diagonal
#: neighbours per agent; add/mul/sqrt/div 1, FMA 2), from shoal/sim/engines/simd.py, per stage:
#: disagreement start 12 + neighbour sums 2 x 6 x 2 + rate, norm and e-dot start 38 + z1d_ddot 24 +
#: two sin/cos 79 + DSC law 51 + plant and rk4 stage sums 70 = 298; x 4 stages + end of step 3 = 1195.
#: (The plant's M^-1 (tau - C nu - D nu) is the law's [ab0, ab1, u2] exactly when controller and
#: plant share the model, so C, D and M are evaluated only where tau is recorded.)
FLOPS_PER_AGENT_STEP = 1195


def fleet_problem(n: int, t_final: float, seed: int = 0, graph: object | None = None) -> FleetProblem:
    fl = FleetModel(tuple(get_vehicle("thesis-model-1") for _ in range(n)))
    sig = np.array(thesis_formation(n).offsets)
    g = fig_3_2() if graph is None else graph
    ctrl = ConsensusDSC(fl, DSCGains.uniform(1.8, 2.9, 10.0, n), ThesisUncertainty(), g, ConsensusGains(2.0, 4.0, 0.1), sig,
                        scheme="semi_desired")  # type: ignore[arg-type]  # fmt: skip
    rng = np.random.default_rng(seed)
    return FleetProblem(FleetPlant(fl, ThesisUncertainty()), ctrl, REF, sig + rng.normal(scale=2.0, size=(n, 3)),
                        np.zeros((n, 3)), t_final, sig)  # fmt: skip


def sparse_graph(n: int, seed: int = 0) -> object:
    rng = np.random.default_rng(seed)
    edges = [(i, i % n + 1, 1.0) for i in range(1, n + 1)]
    edges += [(int(a), int(b), 0.5) for a, b in rng.integers(1, n + 1, size=(n // 2, 2)) if a != b]
    return from_edges(n, edges, pinned=range(1, n + 1, 50))  # ~3-4 neighbours each


def best(f: object, repeat: int = 3) -> float:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()  # type: ignore[operator]
        out.append(time.perf_counter() - t)
    return min(out)


def _batch_rate(probs: list[FleetProblem], steps: int, n: int, threads: int, new: bool, repeat: int = 3) -> tuple[float, float]:
    """(wall, kernel-only) agent-steps/s of simulate_batch, best of ``repeat``."""
    wall, kern = [], []
    for _ in range(repeat):
        st: dict[str, float] = {}
        t = time.perf_counter()
        simulate_batch(probs, rk4(0.01), steps, 1e6, n_threads=threads, stats=st, throughput=new)
        wall.append(time.perf_counter() - t)
        kern.append(st["kernel"])
    work = n * len(probs) * steps
    return work / min(wall), work / min(kern)


def bench_throughput(quick: bool) -> None:
    print("\n(a) agent-steps/s against B*N, semi-decentralized DSC, rk4 dt=0.01, record only start/end, best of 3")
    print(
        "    old = per-problem scalar kernel (shoal.sim.engines.scalar, throughput=False);"
        " new = SIMD kernel (shoal.sim.engines.simd_driver);"
    )
    print("    wall = whole simulate_batch call, kernel = compiled call only")
    print(f"{'N':>5} {'B':>6} {'B*N':>7} {'steps':>6} {'old 1T':>8} {'new 1T':>8} {'new 2T':>8} {'2T/1T':>6}"
          f"  {'new kernel 1T / 2T':>20} {'new/old':>8}")  # fmt: skip
    cases = [(6, 1), (6, 10), (6, 100), (6, 600), (6, 2000), (6, 16000)]
    if quick:
        cases = [(6, 1), (6, 100), (6, 600)]
    for n, b in cases:
        steps = int(max(40, min(2000, 8e6 / (n * b))))
        probs = [fleet_problem(n, steps * 0.01, seed=k) for k in range(min(b, 50))]
        probs = [probs[k % len(probs)] for k in range(b)]
        old_steps = max(20, steps // 10)  # the old path is ~10x slower: a shorter run of the same problems
        short = [fleet_problem(n, old_steps * 0.01, seed=k) for k in range(min(b, 50))]
        old = _batch_rate([short[k % len(short)] for k in range(b)], old_steps, n, 1, False, 1)[0]
        w1, k1 = _batch_rate(probs, steps, n, 1, True)
        w2, k2 = _batch_rate(probs, steps, n, 2, True)
        print(f"{n:5d} {b:6d} {n * b:7d} {steps:6d} {old / 1e6:6.2f} M {w1 / 1e6:6.2f} M {w2 / 1e6:6.2f} M {w2 / w1:6.2f}"
              f"  {k1 / 1e6:8.2f} / {k2 / 1e6:6.2f} M {w1 / old:7.1f}x")  # fmt: skip


def bench_scaling(quick: bool) -> None:
    print("\n(f) scale in N: ring + random chords (~3.5 neighbours), semi-decentralized DSC, 1 thread, kernel time")
    print("    B = 1 (agents in lanes) and B = 8 (problems in lanes); ns per agent-step and per (agent + edge)-step")
    print(f"{'N':>6} {'edges':>7} {'B':>3} {'steps':>6} {'kernel s':>9} {'ns/agent-step':>14} {'ns/(agent+edge)-step':>21}")
    sizes = [10, 30, 100, 300, 1000, 3000] if not quick else [10, 100, 1000]
    for n in sizes:
        g = sparse_graph(n)
        edges = int(np.count_nonzero(np.asarray(g.laplacian)) - n) // 2  # type: ignore[attr-defined]
        for b in (1, 8):
            steps = int(max(20, min(2000, 2e6 / (n * b))))
            probs = [fleet_problem(n, steps * 0.01, seed=k, graph=g) for k in range(b)]
            _, k1 = _batch_rate(probs, steps, n, 1, True, 2)
            t = n * b * steps / k1
            print(f"{n:6d} {edges:7d} {b:3d} {steps:6d} {t:9.3f} {1e9 / k1:14.1f} {1e9 * t / ((n + edges) * b * steps):21.1f}")
    print("    memory: a Result holds n_records x N x 3 doubles x 8 fields; record_every=k keeps n_steps/k + 2 records")
    print("    (e.g. N = 1000, 1 h at dt = 0.01 with record_every=100: 3602 x 1000 x 3 x 8 x 8 B = 0.69 GB, vs 69 GB)")


def bench_thesis(quick: bool) -> None:
    print("\n(b) thesis 3.7.2 end to end: load_scenario('thesis/3.7.2') -> run_scenario (3 schemes x 6 agents x 60 s)")
    code = (
        "import time; t=time.perf_counter(); from shoal.scenarios.loader import load_scenario; "
        "from shoal.study.runner import run_scenario; r = run_scenario(load_scenario('thesis/3.7.2')); "
        "print(time.perf_counter()-t)"
    )
    env = dict(os.environ)
    cold = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout)
    print(f"  fresh process, numba disk cache warm (imports + cache load + run): {cold:8.3f} s")
    from shoal.scenarios.loader import load_scenario
    from shoal.study.runner import run_scenario

    run_scenario(load_scenario("thesis/3.7.2"))
    warm = best(lambda: run_scenario(load_scenario("thesis/3.7.2")), 3)
    print(f"  warm (same process, best of 3):                                    {warm * 1e3:8.1f} ms")
    p = fleet_problem(6, 100.0)
    print("  six agents x 100 s (10000 rk4 steps), simulate() warm, best of 7 (target < 20 ms):")
    for engine in ("auto", "numba"):
        simulate(p, integrator=rk4(0.01), engine=engine)  # type: ignore[arg-type]
        w1 = best(lambda e=engine: simulate(p, integrator=rk4(0.01), engine=e), 7)  # type: ignore[misc]
        w2 = best(lambda e=engine: simulate(p, integrator=rk4(0.01), record_every=100, engine=e), 7)  # type: ignore[misc]
        name = "auto (SIMD, agents in lanes)" if engine == "auto" else "numba (scalar, numpy to the bit)"
        print(f"    engine={name:34s} record_every=1 {w1 * 1e3:6.1f} ms, record_every=100 {w2 * 1e3:6.1f} ms")


def bench_monte_carlo(quick: bool) -> None:
    runs = 200 if quick else 1000
    print(f"\n(c) Monte-Carlo: {runs} runs x 6 agents x 100 s, random initial states, simulate_batch, record_every=100")
    probs = [fleet_problem(6, 100.0, seed=k) for k in range(runs)]
    for th in (1, 2):
        st: dict[str, float] = {}
        t = time.perf_counter()
        res = simulate_batch(probs, rk4(0.01), 100, 1e6, n_threads=th, stats=st)
        w = time.perf_counter() - t
        ok = sum(r.status == "ok" for r in res)
        print(f"  {th} thread(s): {w:7.2f} s total (prepare {st['prepare']:.2f}, kernel {st['kernel']:.2f}, results"
              f" {st['results']:.2f}), {ok}/{runs} ok, {runs * 6e4 / w / 1e6:.1f} M agent-steps/s"
              "  (target < 5 s for 1000)")  # fmt: skip


def bench_baselines(quick: bool) -> None:
    from baseline_python_loop import PythonLoopFleet

    t_final = 10.0 if quick else 100.0
    print(f"\n(d) baselines on the same 6-agent {t_final:g} s scenario (rk4 dt=0.01 for shoal and the Python loop)")
    p = fleet_problem(6, t_final)
    res = simulate(p, integrator=rk4(0.01))
    base = PythonLoopFleet(p)
    t = time.perf_counter()
    ts, xs = base.run_rk4(t_final, 0.01)
    t_loop = time.perf_counter() - t
    X = np.asarray(xs).reshape(len(xs), 6, 9)
    err_loop = float(np.max(np.abs(X[:, :, 0:3] - res.eta)))
    print(f"  check: max |eta_loop - eta_shoal| = {err_loop:.2e} (tolerance 1e-9)")
    assert err_loop < 1e-9
    t_shoal = best(lambda: simulate(p, integrator=rk4(0.01)), 7)
    t_dec = best(lambda: simulate(p, integrator=rk4(0.01), record_every=100), 7)
    print(f"  shoal warm, best of 7: every step recorded {t_shoal * 1e3:.1f} ms, every 100th step {t_dec * 1e3:.1f} ms")
    print(f"  pure-Python per-agent loop: {t_loop:8.2f} s   ratio {t_loop / t_shoal:8.0f} x (every step recorded by both)")
    try:
        import control
    except ImportError:
        print("  python-control not installed (pip install control): skipped")
        return
    sys_ = control.NonlinearIOSystem(lambda t, x, u, params: np.asarray(base.rhs(t, list(x))), None,
                                     inputs=0, outputs=54, states=54, name="fleet")  # fmt: skip
    T = np.asarray(ts)
    for stride, t_ref in ((1, t_shoal), (100, t_dec)):
        t = time.perf_counter()
        resp = control.input_output_response(sys_, T[::stride], 0, X0=np.asarray(base.x0), solve_ivp_method="RK45",
                                             solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-9})  # fmt: skip
        t_ctl = time.perf_counter() - t
        Xc = np.asarray(resp.states).T.reshape(len(T[::stride]), 6, 9)
        err_ctl = float(np.max(np.abs(Xc[:, :, 0:3] - res.eta[::stride])))
        print(f"  python-control input_output_response, {len(T[::stride])} output times: {t_ctl:6.2f} s, ratio to shoal"
              f" with the same output {t_ctl / t_ref:6.0f} x (target >= 1000 x); check max |d eta| = {err_ctl:.1e}")  # fmt: skip
        assert err_ctl < 2e-4
    print("  (check tolerance 2e-4: the rk4 dt=0.01 truncation error of shoal against RK45 at rtol=atol=1e-9)")


def bench_peak() -> None:
    import numba

    print("\n(e) fraction of the floating-point peak")
    # peak: 4 x 16 chained FMAs per lane on 32 lanes, vectorised by LLVM (AVX2 here), registers only
    lines = ["def fma_peak(acc, m, a, c):", "    for _ in range(m):", "        for b in range(acc.shape[1]):"]
    lines += [f"            x{j} = acc[{j}, b]" for j in range(4)]
    lines += [f"            x{j} = x{j} * a + c" for _ in range(16) for j in range(4)]
    lines += [f"            acc[{j}, b] = x{j}" for j in range(4)]
    src = "\n".join(lines) + "\n"
    ns: dict[str, object] = {}
    exec(src, ns)  # a generated benchmark loop, no user input
    fma_peak = numba.njit(fastmath=True)(ns["fma_peak"])
    acc = np.ones((4, 32))
    fma_peak(acc, 10, 0.999999, 1e-7)
    m = 200_000
    w = best(lambda: fma_peak(acc, m, 0.999999, 1e-7), 5)
    peak = 2.0 * 4 * 16 * acc.shape[1] * m / w
    print(f"  measured FMA peak, one core (numba, 128 independent FMA chains in registers, LLVM-vectorised, 2 flops per"
          f" FMA): {peak / 1e9:.1f} GFLOP/s")  # fmt: skip
    probs = [fleet_problem(6, 10.0, seed=k) for k in range(600)]
    _, rate = _batch_rate(probs, 1000, 6, 1, True)
    print(f"  SIMD kernel, 600 x 6 agents, 1 thread: {rate / 1e6:.2f} M agent-steps/s x {FLOPS_PER_AGENT_STEP} flops = "
          f"{rate * FLOPS_PER_AGENT_STEP / 1e9:.2f} GFLOP/s")  # fmt: skip
    print(f"  = {100 * rate * FLOPS_PER_AGENT_STEP / peak:.1f} % of the measured peak")
    at_peak = peak / FLOPS_PER_AGENT_STEP / 1e6
    print(f"  at the measured peak, {FLOPS_PER_AGENT_STEP} flops per agent-step would be {at_peak:.0f} M agent-steps/s"
          " (the issue estimates 1.7 thousand flops and 60 M)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    ap.add_argument("--parts", default="abcdef", help="which parts to run, e.g. 'ac' (default: all)")
    args = ap.parse_args()
    lines = subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()
    model = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("Model name")), platform.processor())
    print(f"{time.strftime('%Y-%m-%d %H:%M')}  {model}, {os.cpu_count()} cores, python {platform.python_version()}")
    t = time.perf_counter()
    simulate_batch([fleet_problem(6, 0.1)], rk4(0.01), 1, 1e6, throughput=False)
    print(f"batch kernel compile or cache load: {time.perf_counter() - t:.2f} s")
    t = time.perf_counter()
    simulate_batch([fleet_problem(6, 0.1)], rk4(0.01), 1, 1e6)
    print(f"SIMD throughput kernel compile or cache load: {time.perf_counter() - t:.2f} s")
    parts = {"a": bench_throughput, "b": bench_thesis, "c": bench_monte_carlo, "d": bench_baselines, "f": bench_scaling}
    for key, fn in parts.items():
        if key in args.parts:
            fn(args.quick)
    if "e" in args.parts:
        bench_peak()


if __name__ == "__main__":
    main()
