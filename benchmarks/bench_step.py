"""The step function's cost: ``advance(steps=1)`` called from Python against the same steps in one compiled call.

What a learning environment or a hardware-in-the-loop set-up pays per step. In one process, warm
(numba's cache loaded by an untimed first call), alternating the two ways ``--rounds`` times:

* ``loop``: ``S`` calls of ``shoal.sim.advance(problems, state, steps=1)`` on a batch of ``B``
  six-agent problems (thesis 3.7.2, semi-decentralized DSC, 100 s runs);
* ``one``: one call ``advance(problems, state, steps=S)`` (the same steps inside one compiled call per
  group of problems of one structure);
* ``per-problem``: the same ``S`` single steps, each problem advanced by its own ``RunState`` (one
  kernel call per problem and step: what a batch would cost without stacking).

The target of the diagram issue: ``loop`` at most 1.5x ``one`` for B = 1000. Reports the CPU.

Usage::

    python benchmarks/bench_step.py [--batch 1000] [--steps 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from bench_common import cpu_model

import shoal
from shoal import sim


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--per-problem-batch", type=int, default=100, help="B of the per-problem baseline (it is slow)")
    args = ap.parse_args()
    B, S = args.batch, args.steps
    p = shoal.load("thesis/3.7.2").with_values({"simulation.t_final": 100.0}).problem(scheme="semi_desired")
    probs = [p] * B
    st = sim.init(probs, engine="numba")
    sim.advance(probs, st, steps=1)  # warm: the kernels loaded or compiled
    print(f"CPU: {cpu_model()}; B = {B} six-agent problems, S = {S} steps, {args.rounds} rounds")
    for r in range(args.rounds):
        st = sim.init(probs, engine="numba")
        t = time.perf_counter()
        for _ in range(S):
            st, _ = sim.advance(probs, st, steps=1)
        loop = time.perf_counter() - t
        st = sim.init(probs, engine="numba")
        t = time.perf_counter()
        st, _ = sim.advance(probs, st, steps=S)
        one = time.perf_counter() - t
        few = [p] * args.per_problem_batch
        singles = [sim.init(q, engine="numba") for q in few]
        t = time.perf_counter()
        for _ in range(S):
            for q, s1 in zip(few, singles, strict=True):
                sim.advance(q, s1, steps=1)
        per = (time.perf_counter() - t) * B / len(few)
        print(f"round {r + 1}: loop {loop / S * 1e3:7.2f} ms/step, one call {one / S * 1e3:7.2f} ms/step, "
              f"loop/one {loop / one:5.2f}; per-problem calls {per / S * 1e3:7.2f} ms/step "
              f"(scaled from B = {len(few)}), per-problem/one {per / one:5.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
