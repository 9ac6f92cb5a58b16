"""Faults and fault-tolerant control at healthy-fleet speed: `shoal sweep` Monte-Carlo runs side by side.

Three Monte-Carlo sweeps, each the command as the user runs it (``shoal sweep FILE --monte-carlo N
--seed 1 --out STORE -q`` in a fresh subprocess):

* ``healthy``: the bundled ``thesis/3.7.3`` with its ``semi_desired`` scheme (six agents, 100 s, rk4 at
  dt = 0.01) and the ``[monte_carlo]`` section of :mod:`bench_sweep` (perturbed initial states);
* ``4.3.2``: the bundled ``thesis/4.3.2`` (three LOE faults at 20 s, the FDI model's reports at 25 s,
  the fault-tolerant compensation; its three schemes, the stacked centralized one included) with
  the same ``[monte_carlo]`` section, ``engine = "auto"`` (the SIMD lane kernel where it runs them);
* ``4.3.2 numba``: the same with ``[simulation] engine = "numba"``: every run alone on the scalar
  compiled kernel, the path such runs took before the lane kernel ran faults;
* ``acoustic``: the bundled ``comm/loss`` at 20 % loss (the thesis fleet on the acoustic network:
  packets every 0.25 s, 0.1 s delay, extrapolating hold; its ``semi_desired`` scheme, 60 s) with the
  same ``[monte_carlo]`` section, on the lane kernel's packet network; ``acoustic numba`` the same
  forced to the scalar kernel (every run alone: the path such runs took before);
* ``current``: the bundled ``env/current`` case ``0.2 m/s known`` (thesis/4.3.2's faults and FTC, its
  three schemes, in a constant 0.2 m/s current the controllers know and compensate), on the lane
  kernel's current; ``current numba`` the same forced to the scalar kernel (the path before).

Each is timed at a small and a large number of draws; the marginal cost per agent-step is the
difference of the two wall times over the difference of their agent-steps (draws x schemes x agents
x steps), so that the start-up (interpreter, imports, kernel cache load) does not count.  It prints
the rates (M agent-steps/s), the ratio of each faulty sweep's cost per agent-step to the healthy
one's (target: the 4.3.2 and acoustic sweeps within 3x; the current's to the 4.3.2 one's too), the
engine the sweep's batched call chooses for each run and why, the CPU and the load average.
``--baseline SRC`` also times the ``healthy``, ``4.3.2``, ``acoustic`` and ``current`` sweeps (the
last two at their ``numba`` sizes) with another ``src/`` tree first on ``PYTHONPATH`` (an earlier
commit's), in the same run; ``--only`` keeps their baselines too.

Usage::

    PYTHONPATH=src python benchmarks/bench_realistic_sweep.py [--healthy 100,1000] [--faulty 20,200]
        [--numba 10,40] [--acoustic 40,400] [--acoustic-numba 10,40] [--current 20,200] [--current-numba 10,40]
        [--only LABELS] [--baseline SRC]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import tomli_w
from bench_common import MONTE_CARLO, children_cpu, cpu_model

from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import load_scenario
from shoal.sim.batch import simulate_batch

#: The thesis fleet on the acoustic network: packets every 0.25 s, 0.1 s delay, 20 % Bernoulli loss, extrapolating hold.
ACOUSTIC = "comm/loss@20 %"
#: thesis/4.3.2's faults and FTC in a constant 0.2 m/s current the controllers know.
CURRENT = "env/current@0.2 m/s known"


def scenario(name: str, schemes: str | None, engine: str) -> dict[str, Any]:
    """The raw bundled scenario ``name`` (``name@case``: that case only) with the benchmark's [monte_carlo]
    section, ``schemes`` kept (comma-separated ids; None: all) and ``engine`` set."""
    name, _, case = name.partition("@")
    raw = copy.deepcopy(load_scenario(name).raw)
    if case:
        raw["cases"] = [c for c in raw["cases"] if c["label"] == case]
    if schemes is not None:
        keep = schemes.split(",")
        raw["schemes"] = [s for s in raw["schemes"] if s["id"] in keep]
    raw["monte_carlo"] = MONTE_CARLO
    raw.setdefault("simulation", {})["engine"] = engine
    return raw


def agent_steps_per_draw(raw: dict[str, Any]) -> int:
    """Cases x schemes x agents x steps of one draw of ``raw``."""
    sim = raw.get("simulation", {})
    steps = round(float(sim.get("t_final", 100.0)) / float(sim.get("dt", 0.01)))
    return max(1, len(raw.get("cases", []))) * len(raw["schemes"]) * len(raw["fleet"]["vehicles"]) * steps


def engines(path: Path) -> Counter[str]:
    """The engines the sweep's batched call (:func:`~shoal.sim.batch.simulate_batch`, what ``shoal sweep`` runs
    ``engine = "auto"`` runs through) chooses for the scenario file ``path``'s runs, cut to 1 s, with the
    reason of each (the runs' ``engine`` and ``engine_reason`` metadata): how many runs each ran."""
    loaded = load_scenario(str(path))
    out: Counter[str] = Counter()
    for case in loaded.cases:
        runs = build_runs(case.spec, str(path), case.label)
        if runs[0].engine != "auto":
            out.update(f"{r.engine} (asked)" for r in runs)
            continue
        probs = [dataclasses.replace(r.problem, t_final=r.problem.t0 + 1.0) for r in runs]
        res = simulate_batch(probs, runs[0].integrator, runs[0].record_every, runs[0].divergence_threshold)
        out.update(f"{r.metadata.get('engine')} ({r.metadata.get('engine_reason', '')})" for r in res)
    return out


def sweep(path: Path, draws: int, store: Path, src: str | None) -> tuple[float, float]:
    """(wall s, CPU s) of ``shoal sweep path --monte-carlo draws`` in a fresh process (``src`` first on its path)."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-m", "shoal.cli.main", "sweep", str(path), "--monte-carlo", str(draws), "--seed", "1"]
    cmd += ["--out", str(store), "-q"]
    t0, c0 = time.perf_counter(), children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    wall, cpu = time.perf_counter() - t0, children_cpu() - c0
    if proc.returncode not in (0, 3):
        raise SystemExit(f"shoal sweep failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--healthy", default="100,1000", help="small,large draws of the healthy sweep")
    ap.add_argument("--faulty", default="20,200", help="small,large draws of the 4.3.2 sweep on the lane kernel")
    ap.add_argument("--numba", default="10,40", help="small,large draws of the 4.3.2 sweep forced to the scalar kernel")
    ap.add_argument("--acoustic", default="40,400", help="small,large draws of the acoustic-network sweep (lanes)")
    ap.add_argument("--acoustic-numba", default="10,40", help="small,large draws of it forced to the scalar kernel")
    ap.add_argument("--current", default="20,200", help="small,large draws of the current sweep (lanes)")
    ap.add_argument("--current-numba", default="10,40", help="small,large draws of it forced to the scalar kernel")
    ap.add_argument("--only", default=None, help="comma-separated labels of the sweeps to run (healthy always runs)")
    ap.add_argument("--baseline", type=Path, default=None, help="another src/ tree: healthy, 4.3.2, acoustic with it too")
    args = ap.parse_args()

    configs = [
        ("healthy", "thesis/3.7.3", "semi_desired", "auto", args.healthy, None),
        ("4.3.2", "thesis/4.3.2", None, "auto", args.faulty, None),
        ("4.3.2 numba", "thesis/4.3.2", None, "numba", args.numba, None),
        ("acoustic", ACOUSTIC, "semi_desired", "auto", args.acoustic, None),
        ("acoustic numba", ACOUSTIC, "semi_desired", "numba", args.acoustic_numba, None),
        ("current", CURRENT, None, "auto", args.current, None),
        ("current numba", CURRENT, None, "numba", args.current_numba, None),
    ]
    if args.baseline is not None:
        src = str(args.baseline.resolve())
        configs += [
            ("healthy baseline", "thesis/3.7.3", "semi_desired", "auto", args.healthy, src),
            ("4.3.2 baseline", "thesis/4.3.2", None, "auto", args.faulty, src),
            ("acoustic baseline", ACOUSTIC, "semi_desired", "auto", args.acoustic_numba, src),
            ("current baseline", CURRENT, None, "auto", args.current_numba, src),
        ]
    if args.only is not None:
        keep = {"healthy", *args.only.split(",")}
        configs = [c for c in configs if c[0].removesuffix(" baseline") in keep]
    print(f"CPU: {cpu_model()}; {os.cpu_count()} logical cores; load average {os.getloadavg()[0]:.2f}")
    rates: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="shoal-bench-realistic-") as tmp:
        for label, name, schemes, engine, sizes, src in configs:
            raw = scenario(name, schemes, engine)
            path = Path(tmp) / f"{label.replace(' ', '-')}.toml"
            path.write_text(tomli_w.dumps(raw), encoding="utf-8")
            small, large = (int(x) for x in sizes.split(","))
            sweep(path, 2, Path(tmp) / f"warm-{label}", src)  # the kernel caches, loaded or compiled
            w_s, c_s = sweep(path, small, Path(tmp) / f"s-{label}", src)
            store = Path(tmp) / f"l-{label}"
            w_l, c_l = sweep(path, large, store, src)
            per = agent_steps_per_draw(raw)
            marginal = (w_l - w_s) / ((large - small) * per)
            rates[label] = marginal
            used = "; ".join(f"{v} x {k}" for k, v in sorted(engines(path).items())) if src is None else "(baseline tree)"
            print(
                f"{label:18s} {name} draws {small}/{large} ({per / 1e6:.2f} M agent-steps a draw): wall {w_s:.2f}/{w_l:.2f} s, "
                f"CPU {c_s:.2f}/{c_l:.2f} s; marginal {1e-6 / marginal:.2f} M agent-steps/s "
                f"({marginal * 1e9:.1f} ns per agent-step); engines: {used}"
            )
    h = rates["healthy"]
    for label, r in rates.items():
        if label != "healthy":
            print(f"{label:18s} cost per agent-step / healthy: {r / h:.2f}x")
    if "current" in rates and "4.3.2" in rates:
        print(f"current sweep / 4.3.2 sweep (the same faults and FTC in still water): {rates['current'] / rates['4.3.2']:.2f}x")
    if "healthy baseline" in rates:
        print(f"healthy sweep, this tree / baseline (marginal per agent-step): {h / rates['healthy baseline']:.2f}x")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
