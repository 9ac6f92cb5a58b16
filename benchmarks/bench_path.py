"""REMUS 100 path following: the numpy loop against the compiled fleet calls, side by side in one run.

What users run, per ``path_following.engine`` (``numpy``: the reference loop; ``numba``: the fleet's guidance,
exchange over the network, autopilots, plant and FDI compiled, :mod:`shoal.sim.engines.remus_control`,
:mod:`~shoal.sim.engines.remus_network` and :mod:`~shoal.sim.engines.remus_plant`, what ``auto`` takes), on the
bundled ``remus/survey`` (five vehicles, 860 s at 0.05 s, the acoustic network, a stuck rudder and its computed FDI)
or another bundled REMUS scenario (``--scenario survey-navigation``: every vehicle on its own sensors, the 16-state
filter's step compiled too, :mod:`~shoal.sim.engines.remus_navigation`):

- ``shoal run`` of the scenario, the whole command in a fresh process (the kernel loaded from numba's disk cache,
  which the warm-up run fills), best of ``--rounds``;
- :func:`shoal.study.path_following.run_path_following` in this process, best of ``--rounds``;
- a learning environment's ``step`` (``shoal.rl.vector_env``, ``--batch`` fleets), agent-steps/s.

Rounds alternate the engines so that the host's drift falls on both alike.  Prints the CPU's name and the ratios::

    python benchmarks/bench_path.py --rounds 3
    python benchmarks/bench_path.py --scenario survey-navigation --t-final 200 --no-env
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_common import cpu_model

ENGINES = ("numpy", "numba")


def _scenario_files(folder: Path, t_final: float | None, name: str = "survey") -> dict[str, Path]:
    """The bundled ``remus/<name>`` with ``engine`` set to each of :data:`ENGINES` (and ``t_final``, if given)."""
    text = resources.files("shoal.scenarios.path_data").joinpath("remus", f"{name}.toml").read_text(encoding="utf-8")
    out = {}
    for engine in (*ENGINES, "baseline"):  # the baseline tree's file has no engine key (it did not know one)
        extra = (f'engine = "{engine}"\n' if engine != "baseline" else "") + (
            f"t_final = {t_final}\n" if t_final is not None else ""
        )
        body = text.replace("[path_following]\n", f"[path_following]\n{extra}", 1).replace(
            "t_final = 860.0\n", "", 1 if t_final else 0
        )
        path = folder / f"{name}-{engine}.toml"
        path.write_text(body, encoding="utf-8")
        out[engine] = path
    return out


def _cli_wall(path: Path | str, out: Path, src: str | None = None) -> float:
    """The wall time of ``shoal run PATH`` in a fresh process (of the tree ``src``, if given)."""
    env = {**os.environ, "PYTHONPATH": str(Path(src).resolve())} if src else None
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "shoal.cli.main", "run", str(path), "--out", str(out), "--force", "--no-figures", "-q"],
                   check=True, capture_output=True, env=env)  # fmt: skip
    return time.perf_counter() - t


def _env_rate(path: Path, batch: int, steps: int) -> float:
    import shoal.rl

    env = shoal.rl.vector_env(str(path), batch)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(2):
        env.step(rng.uniform(-0.2, 0.2, env.action_space.shape))
    t = time.perf_counter()
    for _ in range(steps):
        env.step(rng.uniform(-0.2, 0.2, env.action_space.shape))
    return steps * batch * env.task.n_agents / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--batch", type=int, default=4, help="fleets of the environment")
    ap.add_argument("--env-steps", type=int, default=200)
    ap.add_argument("--t-final", type=float, default=None, help="shorten the survey (s); default: the bundled 860 s")
    ap.add_argument("--baseline", default=None, help="a source tree (its src/) whose shoal run of the survey is timed too")
    ap.add_argument("--scenario", default="survey", help="the bundled remus/<scenario> (survey-navigation: on sensors)")
    ap.add_argument("--no-env", action="store_true", help="leave out the learning environment's step")
    args = ap.parse_args()
    from shoal.scenarios.path_section import load_path_scenario
    from shoal.study.path_following import run_path_following

    print(f"CPU: {cpu_model()}; python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory() as tmp:
        files = _scenario_files(Path(tmp), args.t_final, args.scenario)
        scs = {e: load_path_scenario(str(files[e])) for e in ENGINES}
        steps = round(scs["numpy"].t_final / scs["numpy"].dt) * scs["numpy"].n
        ref = {e: run_path_following(sc) for e, sc in scs.items()}  # warm-up: compiles or loads the kernel
        diff = float(np.max(np.abs(ref["numpy"].eta - ref["numba"].eta)))
        cli: dict[str, list[float]] = {e: [] for e in ENGINES}
        run: dict[str, list[float]] = {e: [] for e in ENGINES}
        env: dict[str, list[float]] = {e: [] for e in ENGINES}
        base: list[float] = []
        if args.baseline:
            _cli_wall(files["baseline"], Path(tmp) / "out-base", args.baseline)  # its own warm-up
        for _ in range(args.rounds):
            if args.baseline:
                base.append(_cli_wall(files["baseline"], Path(tmp) / "out-base", args.baseline))
            for e in ENGINES:
                cli[e].append(_cli_wall(files[e], Path(tmp) / f"out-{e}"))
                t = time.perf_counter()
                run_path_following(scs[e])
                run[e].append(time.perf_counter() - t)
                if not args.no_env:
                    env[e].append(_env_rate(files[e], args.batch, args.env_steps))
    print(f"remus/{args.scenario}: {scs['numpy'].n} vehicles, {scs['numpy'].t_final:g} s at {scs['numpy'].dt:g} s "
          f"({steps:,} agent-steps); largest |eta| difference numpy - numba over the run: {diff:.1e} m")  # fmt: skip
    print(f"{'':34s} {'numpy':>10s} {'numba':>10s} {'numpy / numba':>14s}")
    for label, data in (("shoal run (whole command, s)", cli), ("run_path_following (s)", run)):
        a, b = min(data["numpy"]), min(data["numba"])
        print(f"{label:34s} {a:10.2f} {b:10.2f} {a / b:14.2f}")
    if base:
        ratio = min(base) / min(cli["numba"])
        print(f"{'shoal run, the baseline tree (s)':34s} {min(base):10.2f} {'':10s} {ratio:14.2f} (baseline / numba)")
    if env["numpy"]:
        a, b = max(env["numpy"]), max(env["numba"])
        print(f"{'env step, agent-steps/s (B=' + str(args.batch) + ')':34s} {a:10.0f} {b:10.0f} {b / a:14.2f} (numba / numpy)")
    print(f"run_path_following agent-steps/s: numpy {steps / min(run['numpy']):,.0f}, numba {steps / min(run['numba']):,.0f}")


if __name__ == "__main__":
    main()
