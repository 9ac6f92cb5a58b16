"""A learning environment's step, this tree against another checkout's, alternating in one command.

``vector_env("thesis/3.7.2", B)`` (the default task, the SIMD lane kernel), ``S`` steps of random residuals
(warm: ten untimed steps first), best of 3; with ``--baseline SRC`` (the ``src`` folder of another checkout)
the same in a fresh process on that tree, pair by pair.  Prints ms per step and agent-steps per second, and
the CPU.

Usage::

    python benchmarks/bench_rl_step.py [--batch 1000] [--steps 100] [--pairs 4] [--baseline ../old/src]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_common import cpu_model


def _rate(batch: int, steps: int) -> float:
    """Best seconds per step of ``steps`` steps, of three."""
    import shoal.rl

    venv = shoal.rl.vector_env("thesis/3.7.2", batch)
    venv.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps, batch, venv.task.n_agents, venv.task.dof))
    for a in acts[:10]:
        venv.step(a)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        for a in acts:
            venv.step(a)
        best = min(best, (time.perf_counter() - t) / steps)
    return best


def _line(label: str, sec: float, agents: int) -> str:
    return f"{label}: {sec * 1e3:.3f} ms per step, {agents / sec / 1e6:.2f} M agent-steps/s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--baseline", default=None, help="the src folder of another checkout")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:  # one measurement, for the baseline's process: seconds per step on the last line
        print(_rate(args.batch, args.steps))
        return
    print(f"CPU: {cpu_model()}; {args.batch} fleets of 6 vehicles, {args.steps} steps a measurement")
    agents = 6 * args.batch
    for p in range(args.pairs):
        if args.baseline is not None:
            env = {**os.environ, "PYTHONPATH": str(Path(args.baseline).resolve())}
            cmd = [sys.executable, __file__, "--one", "--batch", str(args.batch), "--steps", str(args.steps)]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
            print(_line(f"pair {p}: baseline", float(out.strip().splitlines()[-1]), agents))
        print(_line(f"pair {p}: this tree", _rate(args.batch, args.steps), agents))


if __name__ == "__main__":
    main()
