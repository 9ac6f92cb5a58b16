"""The learning environment's speed: ``shoal.rl.vector_env`` against the bare compiled kernels on the same problems.

In one process, warm (the kernels loaded or compiled by an untimed first call), alternating ``--rounds`` times:

* ``env simd``: ``S`` calls of ``venv.step(random actions)`` on ``B`` fleets of six 3-DOF vehicles
  (thesis 3.7.2, semi-decentralized DSC, the default task: a residual force, observation
  ``state, error, neighbours``, reward formation error and effort), one control step (dt = 0.01 s)
  per call, on the SIMD lane kernel (``engine="simd"``, what ``"auto"`` picks), observation and
  reward compiled (one call per step); autoresets included;
* ``env simd, numpy obs``: the same with the numpy observation and reward (the reference);
* ``env scalar``: the same on the scalar kernel (``engine="numba"``) with the numpy observation
  and reward: the environment before it stepped on the SIMD kernel;
* ``kernel``: the same ``S`` steps of the same ``B`` problems with a random residual in one compiled
  call (``shoal.sim.advance(problems, state, steps=S, inputs={"tau_residual": ...})``), no
  observation or reward, and ``S`` calls of ``advance(steps=1)`` (what the environment calls), on
  the SIMD kernel and on the scalar kernel;
* ``faults``: the environment on thesis/4.3.2 (actuator faults, the fault-tolerant DSC), ``B`` fleets, the
  faults' onsets drawn per episode;
* ``6-DOF``: the environment on the bundled BlueROV2 thruster formations (ideal and acoustic network),
  ``--six-dof-batch`` fleets of four, on the numpy loop (one environment after the other), and on the REMUS 100
  survey (``remus/survey``: five vehicles, path following over the acoustic network, its guidance, autopilots,
  plant and FDI compiled: ``path_following.engine``, ``benchmarks/bench_path.py`` against the numpy loop), as many
  fleets;
* ``network``: the environment on comm/loss (20 % loss, 0.1 s delay, packets every 0.25 s),
  ``--network-batch`` fleets, each with its own network (one kernel call per fleet and step):
  compiled, without and with the ``neighbours`` observation (the receivers read by ``shoal.sim.received``).

Reports agent-steps per second and the CPU. With ``--vmas``, and where ``vmas`` and ``torch``
import, VMAS's ``navigation`` scenario with ``B`` environments of 6 agents on the CPU, random
actions, for comparison, in every round. PyTorch is heavy (and pins its own NumPy), so VMAS may
live in a virtual environment of its own: ``--vmas-python PATH`` runs its rounds with that
interpreter (this file with ``--vmas-only``), alternating with shoal's in the same command.

Usage::

    python benchmarks/bench_rl.py [--batch 1000] [--steps 200] [--rounds 3] [--vmas | --vmas-python PATH]
                                  [--vmas-threads 1]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_common import cpu_model


def _env_rate(venv: object, steps: int, rng: np.random.Generator) -> float:
    B, n, d = venv.num_envs, venv.task.n_agents, venv.task.dof  # type: ignore[attr-defined]
    acts = rng.uniform(-1, 1, (8, B, n, d))
    venv.reset(seed=0)  # type: ignore[attr-defined]
    t = time.perf_counter()
    for k in range(steps):
        venv.step(acts[k % 8])  # type: ignore[attr-defined]
    return B * n * steps / (time.perf_counter() - t)


def _kernel_rate(probs: list, steps: int, rng: np.random.Generator, one_call: bool, engine: str = "simd") -> float:
    from shoal import sim

    B, n = len(probs), 6
    res = rng.uniform(-20, 20, (B, n, 3))
    st = sim.init(probs, engine=engine)
    t = time.perf_counter()
    if one_call:
        sim.advance(probs, st, steps=steps, inputs={"tau_residual": res})
    else:
        for _ in range(steps):
            sim.advance(probs, st, steps=1, inputs={"tau_residual": res})
    return B * n * steps / (time.perf_counter() - t)


def _vmas_rate(B: int, steps: int, threads: int | None = None) -> float | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    if threads is not None:
        torch.set_num_threads(threads)
    env = vmas.make_env("navigation", num_envs=B, device="cpu", continuous_actions=True, n_agents=6, seed=0)
    env.reset()
    t = time.perf_counter()
    for _ in range(steps):
        env.step([torch.rand(B, 2) * 2 - 1 for _ in range(6)])
    return B * 6 * steps / (time.perf_counter() - t)


def _vmas_round(python: str | None, B: int, steps: int, threads: int | None = None) -> float | None:
    """One VMAS round: in this process, or with the interpreter ``python`` (this file, ``--vmas-only``)."""
    if python is None:
        return _vmas_rate(B, steps, threads)
    cmd = [python, __file__, "--vmas-only", "--batch", str(B), "--steps", str(steps)]
    cmd += [] if threads is None else ["--vmas-threads", str(threads)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    try:
        return float(out.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        print(f"VMAS with {python} failed: {out.stderr.strip().splitlines()[-1:] or out.returncode}")
        return None


def _vmas_text(vm: float | None, env: float) -> str:
    if vm is None:
        return "VMAS: not installed (pip install vmas torch)"
    return f"VMAS navigation {vm / 1e6:.3f} M agent-steps/s (env / VMAS = {env / vm:.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--network-batch", type=int, default=20)
    ap.add_argument("--six-dof-batch", type=int, default=8, help="fleets of the 6-DOF thruster formation's rate")
    ap.add_argument("--vmas", action="store_true")
    ap.add_argument("--vmas-python", default=None, help="an interpreter where vmas and torch import")
    ap.add_argument("--vmas-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument(
        "--vmas-threads",
        type=int,
        default=None,
        help="torch's CPU threads for VMAS (default: torch's own; 1 compares one core with one core)",
    )
    args = ap.parse_args()
    B, S = args.batch, args.steps
    if args.vmas_only:  # one VMAS round for --vmas-python: the rate alone on the last line
        _vmas_rate(B, 2, args.vmas_threads)
        print(_vmas_rate(B, S, args.vmas_threads))
        return
    import shoal.rl

    vmas = args.vmas or args.vmas_python is not None
    if vmas:
        _vmas_round(args.vmas_python, B, 2, args.vmas_threads)
    rng = np.random.default_rng(0)
    episode = 10.0  # s: S steps are inside one episode
    venv = shoal.rl.vector_env("thesis/3.7.2", B, engine="simd", episode_length=episode)
    ref = shoal.rl.vector_env("thesis/3.7.2", B, engine="simd", episode_length=episode)
    ref.fleets.compiled = False  # the numpy observation and reward
    old = shoal.rl.vector_env("thesis/3.7.2", B, engine="numba", episode_length=episode)
    old.fleets.compiled = False  # the environment before: scalar kernel, numpy observation and reward
    probs = [venv.task.problem] * B
    for engine in ("simd", "numba"):  # warm
        _kernel_rate(probs, 2, rng, True, engine)
    for env in (venv, ref, old):
        _env_rate(env, 2, rng)
    print(f"CPU: {cpu_model()}; B = {B} fleets of 6 vehicles, S = {S} steps of 0.01 s, {args.rounds} rounds")
    for r in range(args.rounds):
        env = _env_rate(venv, S, rng)
        env_np = _env_rate(ref, S, rng)
        env_old = _env_rate(old, S, rng)
        one = _kernel_rate(probs, S, rng, True)
        loop = _kernel_rate(probs, S, rng, False)
        one_old = _kernel_rate(probs, S, rng, True, "numba")
        loop_old = _kernel_rate(probs, S, rng, False, "numba")
        print(f"round {r}: env simd {env / 1e6:.2f} M agent-steps/s (numpy obs {env_np / 1e6:.2f} M), "
              f"env scalar {env_old / 1e6:.2f} M; kernel simd one call {one / 1e6:.2f} M, one call per step "
              f"{loop / 1e6:.2f} M; kernel scalar one call {one_old / 1e6:.2f} M, per step {loop_old / 1e6:.2f} M; "
              f"env / kernel = {env / one:.2f} (scalar {env_old / one_old:.2f}); env simd / env scalar = "
              f"{env / env_old:.1f}")  # fmt: skip
        if vmas:
            vm = _vmas_round(args.vmas_python, B, S, args.vmas_threads)
            print(f"round {r}: " + _vmas_text(vm, env) + ("" if vm is None else f"; scalar env / VMAS = {env_old / vm:.2f}"))
    for obs in (["state", "error"], ["state", "error", "neighbours"]):  # both compiled
        net = shoal.rl.vector_env("comm/loss", args.network_batch, case="20 %", scheme="semi_desired",
                                  episode_length=episode, observation=obs)  # fmt: skip
        _env_rate(net, 2, rng)
        rate = _env_rate(net, min(S, 100), rng)
        print(f"with the acoustic network (comm/loss 20 %, {args.network_batch} fleets, observation {obs}, "
              f"engine {net.task.engine}): {rate / 1e6:.3f} M agent-steps/s")  # fmt: skip
    faulty = shoal.rl.vector_env("thesis/4.3.2", B, randomize={"fault_onset": [0.5, 1.5]}, episode_length=episode)
    _env_rate(faulty, 2, rng)
    rate = _env_rate(faulty, S, rng)
    print(f"with actuator faults and FTC (thesis/4.3.2, {B} fleets, onsets drawn in [0.5, 1.5] s, engine "
          f"{faulty.task.engine}): {rate / 1e6:.3f} M agent-steps/s")  # fmt: skip
    for name in ("bluerov-formation-thruster-fault", "bluerov-formation-thruster-fault-acoustic"):  # 6-DOF, numpy loop
        six = shoal.rl.vector_env(name, args.six_dof_batch, scheme="semi_desired", episode_length=episode)
        _env_rate(six, 2, rng)
        rate = _env_rate(six, 40, rng)
        print(f"6-DOF thruster formation ({name}, {args.six_dof_batch} fleets of {six.task.n_agents} BlueROV2, "
              f"semi_desired, numpy): {rate:.0f} agent-steps/s ({rate / six.task.n_agents:.0f} fleet-steps/s)")  # fmt: skip
    remus = shoal.rl.vector_env("remus/survey", args.six_dof_batch, episode_length=episode)  # the loop, its fleet calls compiled
    _env_rate(remus, 2, rng)
    rate = _env_rate(remus, 40, rng)
    print(f"REMUS 100 path following (remus/survey, {args.six_dof_batch} fleets of {remus.task.n_agents}, acoustic "
          f"network, compiled): {rate:.0f} agent-steps/s ({rate / remus.task.n_agents:.0f} fleet-steps/s)")  # fmt: skip


if __name__ == "__main__":
    main()
