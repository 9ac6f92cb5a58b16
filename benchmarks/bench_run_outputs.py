"""Time ``shoal run SCENARIO`` (figures and report included) as a user runs it, warm.

Each repetition runs the command in a fresh interpreter and records its wall time
and its CPU time (user + system, forked figure workers included).  With
``--against SRC`` (the ``src`` folder of another checkout) the two trees are run
alternately, so both see the same machine load, and the ratios are printed.

    python benchmarks/bench_run_outputs.py thesis/3.7.2 --repeat 5 --against ../old/src

The first repetition of each tree is a warm-up (kernels compiled or loaded once)
and is not counted.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE_SRC = Path(__file__).resolve().parents[1] / "src"


def run_once(src: Path, scenario: str, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one ``shoal run`` with ``src`` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "shoal.cli.main", "run", scenario, "-o", str(out), "-q"], env=env, check=True, capture_output=True
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    """Parse the arguments, run, print medians (and ratios against ``--against``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="thesis/3.7.2")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--against", type=Path, default=None, help="src folder of another checkout, run alternately")
    args = ap.parse_args()
    trees = {"this": HERE_SRC} | ({"against": args.against.resolve()} if args.against else {})
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeat + 1):
            for name, src in trees.items():
                wall, cpu = run_once(src, args.scenario, Path(tmp) / f"{name}-{rep}")
                if rep:
                    times[name].append((wall, cpu))
    for name, xs in times.items():
        walls, cpus = [x[0] for x in xs], [x[1] for x in xs]
        print(
            f"{name:8s} wall median {statistics.median(walls):6.2f} s (min {min(walls):.2f})   "
            f"CPU median {statistics.median(cpus):6.2f} s (min {min(cpus):.2f})"
        )
    if "against" in times:
        for k, what in ((0, "wall"), (1, "CPU")):
            ratio = statistics.median(x[k] for x in times["this"]) / statistics.median(x[k] for x in times["against"])
            print(f"{what} ratio this / against: {ratio:.2f}")


if __name__ == "__main__":
    main()
