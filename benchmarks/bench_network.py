"""Throughput (agent-steps/s) with the communication network on and off, numpy vs the compiled scalar engine.

The thesis fleet of the ``comm/*`` scenarios (six vehicles, rk4, dt = 0.01), the
semi-decentralized (desired-trajectory) scheme, whose controller exchanges two channels
(``z1d``, ``z1d_dot``).  Networks: ideal; a fixed 1 s delay (continuous, cubic history);
20 % Bernoulli loss with a 0.25 s broadcast period, 0.1 s delay and extrapolating hold
(``comm/loss``); TDMA with range-dependent delay, packets and 10 % loss (``comm/tdma``).
Each engine runs warm (the kernel compiled or loaded first), best of ``--repeat``; numpy
on a shorter run (its cost per step is constant).

Usage::

    python benchmarks/bench_network.py [--t-numba 60] [--t-numpy 10] [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from bench_common import cpu_model

from shoal.network.params import LinkParams, NetworkParams
from shoal.scenarios.loader import load_scenario
from shoal.sim import simulate
from shoal.study.runner import all_runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-numba", type=float, default=60.0)
    ap.add_argument("--t-numpy", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    run = next(r for r in all_runs(load_scenario("comm/delay")) if r.scheme == "semi_desired")
    tdma = next(r for r in all_runs(load_scenario("comm/tdma")) if r.scheme == "semi_desired").problem.network
    nets: dict[str, NetworkParams | None] = {
        "ideal": None,
        "delay 1 s": NetworkParams(model="acoustic", default=LinkParams(delay=1.0)),
        "loss 20 %, broadcast 0.25 s": NetworkParams(
            model="acoustic", default=LinkParams(delay=0.1, loss=0.2), broadcast_period=0.25, hold="extrapolate", seed=1
        ),
        "TDMA, range delay, loss 10 %": tdma,
    }
    n = run.problem.plant.fleet.n_agents
    print(f"CPU: {cpu_model()}; {n} agents, rk4 dt = {run.integrator.dt}, semi_desired")  # type: ignore[attr-defined]
    print("| network | numpy (agent-steps/s) | numba (agent-steps/s) | numba / numpy |")
    print("| --- | --- | --- | --- |")
    for label, net in nets.items():
        rates = {}
        for engine, t_final in (("numpy", args.t_numpy), ("numba", args.t_numba)):
            p = dataclasses.replace(run.problem, t_final=t_final, network=net)
            simulate(dataclasses.replace(p, t_final=1.0), integrator=run.integrator, engine=engine)  # warm
            best = float("inf")
            for _ in range(args.repeat):
                t = time.perf_counter()
                res = simulate(p, integrator=run.integrator, record_every=10, engine=engine)  # type: ignore[arg-type]
                best = min(best, time.perf_counter() - t)
            assert res.status == "ok"
            rates[engine] = n * round(t_final / run.integrator.dt) / best  # type: ignore[attr-defined]
        print(f"| {label} | {rates['numpy']:,.0f} | {rates['numba']:,.0f} | {rates['numba'] / rates['numpy']:.0f}x |")


if __name__ == "__main__":
    main()
