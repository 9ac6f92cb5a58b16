"""`shoal sweep` as the user runs it, against the bare batched engine on the same problems.

Scenario: the bundled ``thesis/3.7.3`` (six agents, 100 s, rk4 at dt = 0.01,
``record_every = 5``) with its first scheme (``semi_desired``, the thesis'
semi-decentralized DSC; ``--schemes all`` keeps all four) and a
``[monte_carlo]`` section that perturbs every agent's initial state::

    [monte_carlo]
    initial_eta = { distribution = "normal", std = [1.0, 1.0, 0.1] }
    initial_nu  = { distribution = "uniform", low = -0.05, high = 0.05 }

It prints, from one run of this script:

(a) the bare :func:`shoal.sim.batch.simulate_batch` on the same problems (the
    perturbed initial states of the same seeds, built once and shared as the
    sweep does), warm (kernels loaded by a first small call): in one call of
    all problems, and in calls of the sweep's chunk size (the results of each
    call dropped before the next, as the sweep does);
(b) ``shoal sweep FILE --monte-carlo N --seed 1 --out STORE -q`` in a fresh
    subprocess, end to end (interpreter start, imports, kernel cache load,
    preparation, simulation, metrics, the Parquet store);
(c) the same sweep in this process (``run_sweep``, warm), which leaves out
    the fixed cost of a new process;

and the ratios (b)/(a) and (c)/(a) against the faster of the two bare timings
(target: (b) within 2x of (a), and under 5 s for 1000 runs), with the CPU
model.  ``--repeat R`` interleaves (a) and (b) R times and keeps the best of
each (the machine may be shared).  ``--baseline SRC`` also times (b) with
another source tree first on ``PYTHONPATH`` (an earlier commit's ``src``),
interleaved, and prints the ratio.

Usage::

    PYTHONPATH=src python benchmarks/bench_sweep.py [--runs 1000] [--schemes semi_desired|all] [--workers 1]
        [--record-every N] [--repeat R] [--baseline SRC]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import tomli_w
from bench_common import MONTE_CARLO, children_cpu, cpu_model

from shoal.scenarios.build import build_initial, build_runs
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim.batch import simulate_batch
from shoal.study.sweep import auto_chunk_size, perturb_initial, plan_sweep, run_seeds, run_sweep


def scenario(schemes: str) -> dict[str, Any]:
    """The raw benchmark scenario: bundled thesis/3.7.3 with a [monte_carlo] section."""
    raw = copy.deepcopy(load_scenario("thesis/3.7.3").raw)
    if schemes != "all":
        keep = schemes.split(",")
        raw["schemes"] = [s for s in raw["schemes"] if s["id"] in keep]
    raw["monte_carlo"] = MONTE_CARLO
    return raw


def problems(raw: dict[str, Any], source: str, runs: int, seed: int) -> tuple[list[Any], Any]:
    """The sweep's problems: every scheme once per draw, perturbed initial states, the rest shared."""
    loaded = load_raw(raw, source)
    mc = loaded.spec.monte_carlo
    assert mc is not None
    case = loaded.cases[0]
    base = build_runs(case.spec, source, case.label)
    out = []
    for s in run_seeds(seed, runs):
        eta0, nu0 = build_initial(perturb_initial(case.spec, mc, s), len(loaded.spec.fleet.vehicles), source)
        out += [dataclasses.replace(r.problem, eta0=eta0, nu0=nu0) for r in base]
    return out, base[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--schemes", default="semi_desired", help="comma-separated scheme ids of thesis/3.7.3, or 'all'")
    ap.add_argument("--workers", type=int, default=1, help="shoal sweep --workers")
    ap.add_argument(
        "--record-every", type=int, default=None, help="set simulation.record_every in the file (default: the scenario's, 5)"
    )
    ap.add_argument("--repeat", type=int, default=1, help="interleaved repetitions of (a) and (b); best of each")
    ap.add_argument("--skip-in-process", action="store_true", help="leave out (c)")
    ap.add_argument(
        "--baseline", type=Path, default=None, help="another src/ tree: time (b) with it too, interleaved, and print the ratio"
    )
    args = ap.parse_args()

    raw = scenario(args.schemes)
    if args.record_every is not None:
        raw.setdefault("simulation", {})["record_every"] = args.record_every
    with tempfile.TemporaryDirectory(prefix="shoal-bench-sweep-") as tmp:
        path = Path(tmp) / "mc-3.7.3.toml"
        path.write_text(tomli_w.dumps(raw), encoding="utf-8")
        source = str(path)
        raw = load_scenario(source).raw
        probs, first = problems(raw, source, args.runs, args.seed)
        n_threads = os.cpu_count()
        print(f"CPU: {cpu_model()}; {os.cpu_count()} logical cores; python {platform.python_version()}")
        print(
            f"scenario: thesis/3.7.3 + [monte_carlo], schemes {args.schemes}; {args.runs} runs = {len(probs)} simulations "
            f"of {first.problem.plant.fleet.n_agents} agents x {first.problem.t_final:g} s, "
            f"{first.integrator.name} dt = {first.integrator.dt:g}, record_every = {first.record_every}"
        )

        # (a) the bare batched engine, warm; (b) the command in a fresh process; interleaved
        simulate_batch(probs[: min(len(probs), 16)], first.integrator, first.record_every, first.divergence_threshold)
        plan = plan_sweep(raw, source, [], args.runs, args.seed)
        chunk = auto_chunk_size(plan, args.runs) * max(len(plan.tasks[0].pairs), 1)
        t_one, t_chunked, t_cli, t_base = math.inf, math.inf, math.inf, math.inf
        cpu_base = math.inf
        cpu_one, cpu_chunked, cpu_cli = math.inf, math.inf, math.inf
        for rep in range(args.repeat):
            stats: dict[str, float] = {}
            t0, c0 = time.perf_counter(), time.process_time()
            simulate_batch(probs, first.integrator, first.record_every, first.divergence_threshold, stats=stats)
            t_one, cpu_one = min(t_one, time.perf_counter() - t0), min(cpu_one, time.process_time() - c0)
            t0, c0 = time.perf_counter(), time.process_time()
            for k in range(0, len(probs), chunk):
                simulate_batch(probs[k : k + chunk], first.integrator, first.record_every, first.divergence_threshold)
            t_chunked, cpu_chunked = min(t_chunked, time.perf_counter() - t0), min(cpu_chunked, time.process_time() - c0)
            store = Path(tmp) / f"store-cli-{rep}"
            cmd = [sys.executable, "-m", "shoal.cli.main", "sweep", source, "--monte-carlo", str(args.runs)]
            cmd += ["--seed", str(args.seed), "--out", str(store), "-q", "--workers", str(args.workers)]
            t0, c0 = time.perf_counter(), children_cpu()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            t_cli, cpu_cli = min(t_cli, time.perf_counter() - t0), min(cpu_cli, children_cpu() - c0)
            if proc.returncode != 0:
                print(proc.stdout, proc.stderr, sep="\n")
                raise SystemExit(f"shoal sweep exited {proc.returncode}")
            if args.baseline is not None:
                env = {
                    **os.environ,
                    "PYTHONPATH": os.pathsep.join([str(args.baseline.resolve()), os.environ.get("PYTHONPATH", "")]),
                }
                base_cmd = [
                    *cmd[: cmd.index("--out") + 1],
                    str(Path(tmp) / f"store-baseline-{rep}"),
                    *cmd[cmd.index("--out") + 2 :],
                ]
                t0, c0 = time.perf_counter(), children_cpu()
                proc = subprocess.run(base_cmd, capture_output=True, text=True, check=False, env=env)
                t_base, cpu_base = min(t_base, time.perf_counter() - t0), min(cpu_base, children_cpu() - c0)
                if proc.returncode != 0:
                    print(proc.stdout, proc.stderr, sep="\n")
                    raise SystemExit(f"shoal sweep (baseline) exited {proc.returncode}")
        detail = ", ".join(f"{k} {v:.2f}" for k, v in stats.items() if k != "throughput")
        t_bare = min(t_one, t_chunked)
        best = f" (best of {args.repeat})" if args.repeat > 1 else ""
        cpu_bare = min(cpu_one, cpu_chunked)
        print(f"wall seconds (CPU seconds of all threads){best}:")
        print(f"(a) simulate_batch, one call, warm:       {t_one:7.2f} ({cpu_one:6.2f})  [{detail} s]")
        print(f"    simulate_batch, calls of {chunk:4d}, warm: {t_chunked:7.2f} ({cpu_chunked:6.2f})")
        print(
            f"(b) shoal sweep (subprocess, end to end): {t_cli:7.2f} ({cpu_cli:6.2f})  -> (b)/(a) = "
            f"{t_cli / t_bare:.2f}x wall, {cpu_cli / cpu_bare:.2f}x CPU (target <= 2x)"
        )
        if args.baseline is not None:
            print(
                f"    the same with --baseline {args.baseline}: {t_base:7.2f} ({cpu_base:6.2f})  -> this/baseline "
                f"{t_cli / t_base:.2f}x wall, {cpu_cli / cpu_base:.2f}x CPU"
            )
        del probs

        # (c) the same sweep in this process, warm
        if not args.skip_in_process:
            t0, c0 = time.perf_counter(), time.process_time()
            rep = run_sweep(plan, Path(tmp) / "store-api", workers=args.workers)
            t_api, cpu_api = time.perf_counter() - t0, time.process_time() - c0
            print(
                f"(c) run_sweep in this process, warm:      {t_api:7.2f} ({cpu_api:6.2f})  -> (c)/(a) = "
                f"{t_api / t_bare:.2f}x wall, {cpu_api / cpu_bare:.2f}x CPU ({rep.chunk_size} runs per chunk)"
            )
        print(f"numba threads: {n_threads} (default); 1000-run target: (b) < 5 s")


if __name__ == "__main__":
    main()
