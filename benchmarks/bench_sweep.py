"""`shoal sweep` as the user runs it, against the bare batched engine on the same problems.

Scenario: the bundled ``thesis/3.7.3`` (six agents, 100 s, rk4 at dt = 0.01,
``record_every = 5``) with its first scheme (``semi_desired``, the thesis'
semi-decentralized DSC; ``--schemes all`` keeps all four) and a
``[monte_carlo]`` section that perturbs every agent's initial state::

    [monte_carlo]
    initial_eta = { distribution = "normal", std = [1.0, 1.0, 0.1] }
    initial_nu  = { distribution = "uniform", low = -0.05, high = 0.05 }

It prints, from one run of this script:

(a) the bare :func:`shoal.sim.batch.simulate_batch` call on the same problems
    (the perturbed initial states of the same seeds, built once and shared as
    the sweep does), warm: kernels loaded by a first small call;
(b) ``shoal sweep FILE --monte-carlo N --seed 1 --out STORE -q`` in a fresh
    subprocess, end to end (interpreter start, imports, kernel cache load,
    preparation, simulation, metrics, the Parquet store);
(c) the same sweep in this process (``run_sweep``, warm), which leaves out
    the fixed cost of a new process;

and the ratios (b)/(a) and (c)/(a) (target: (b) within 2x of (a), and under
5 s for 1000 runs), with the CPU model.

Usage::

    PYTHONPATH=src python benchmarks/bench_sweep.py [--runs 1000] [--schemes semi_desired|all] [--workers 1]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import tomli_w

from shoal.scenarios.build import build_initial, build_runs
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim.batch import simulate_batch
from shoal.study.sweep import perturb_initial, plan_sweep, run_seeds, run_sweep

MONTE_CARLO = {
    "initial_eta": {"distribution": "normal", "std": [1.0, 1.0, 0.1]},
    "initial_nu": {"distribution": "uniform", "low": -0.05, "high": 0.05},
}


def cpu_model() -> str:
    """The CPU model name (lscpu / /proc/cpuinfo), or the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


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
    ap.add_argument("--skip-in-process", action="store_true", help="leave out (c)")
    args = ap.parse_args()

    raw = scenario(args.schemes)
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

        # (a) the bare batched engine, warm
        simulate_batch(probs[: min(len(probs), 16)], first.integrator, first.record_every, first.divergence_threshold)
        stats: dict[str, float] = {}
        t0 = time.perf_counter()
        simulate_batch(probs, first.integrator, first.record_every, first.divergence_threshold, stats=stats)
        t_bare = time.perf_counter() - t0
        detail = ", ".join(f"{k} {v:.2f}" for k, v in stats.items() if k != "throughput")
        print(f"(a) simulate_batch, warm:               {t_bare:7.2f} s  ({detail} s; SIMD kernel: {int(stats['throughput'])})")
        del probs

        # (b) the command, end to end, in a fresh process
        store = Path(tmp) / "store-cli"
        cmd = [sys.executable, "-m", "shoal.cli.main", "sweep", source, "--monte-carlo", str(args.runs)]
        cmd += ["--seed", str(args.seed), "--out", str(store), "-q", "--workers", str(args.workers)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        t_cli = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stdout, proc.stderr, sep="\n")
            raise SystemExit(f"shoal sweep exited {proc.returncode}")
        print(f"(b) shoal sweep (subprocess, end to end): {t_cli:7.2f} s  -> (b)/(a) = {t_cli / t_bare:.2f}x (target <= 2x)")

        # (c) the same sweep in this process, warm
        if not args.skip_in_process:
            plan = plan_sweep(raw, source, [], args.runs, args.seed)
            t0 = time.perf_counter()
            rep = run_sweep(plan, Path(tmp) / "store-api", workers=args.workers)
            t_api = time.perf_counter() - t0
            print(
                f"(c) run_sweep in this process, warm:     {t_api:7.2f} s  -> (c)/(a) = {t_api / t_bare:.2f}x "
                f"({rep.chunk_size} runs per chunk)"
            )
        print(f"numba threads: {n_threads} (default); 1000-run target: (b) < 5 s")


if __name__ == "__main__":
    main()
