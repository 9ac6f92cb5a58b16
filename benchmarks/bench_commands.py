"""The commands a user runs, timed end to end in fresh processes: ``shoal run``, ``shoal sweep``, the README's first line.

Parts (each optional, all by default except ``fresh``):

``run``
    ``shoal run thesis/3.7.2 --out DIR -q`` warm (numba's cache and Python's
    bytecode written by a first, untimed call), with figures and report, and
    with ``--no-figures --no-report``; as a user runs it, every call writes a
    new directory ``DIR``;
``sweep``
    ``shoal sweep`` of the Monte-Carlo of ``benchmarks/bench_sweep.py``
    (thesis/3.7.3, six agents x 100 s, ``--monte-carlo 1000 --seed 1``);
``fresh``
    the README's first command (read from the README: ``python3 -m venv
    .venv && INSTALL && .venv/bin/shoal run thesis/3.7.2``) in a fresh clone
    of this repository's HEAD, with a fresh ``.venv``, the venv, the
    installation and the first run timed apart; ``--cold-cache`` gives the
    installers empty caches (every wheel from the registry);
    ``--compare-install CMD`` also times CMD (e.g. ``.venv/bin/pip install
    --no-compile -e .``, the quick start's installation before tools/install.py)
    in a second fresh clone and venv, installation only, alternating.

Every timing is the wall time of the whole command (interpreter start,
imports, kernel-cache load, writing every file) and the CPU seconds of the
process and its children (``RUSAGE_CHILDREN``); ``--repeat R`` keeps the
best of R.  ``--baseline SRC`` times the same commands with another source
tree first on ``PYTHONPATH`` (e.g. a checkout of an earlier commit),
interleaved with this one, and prints the ratios.

``PYTHONDONTWRITEBYTECODE`` is removed from the commands' environment unless
``--keep-env``: a user's Python writes ``__pycache__``, and with it unset
every warm run recompiles every imported module from source (seconds).
The load average is printed before and after: on a shared machine, compare
the trees of one command run (interleaved), not numbers across runs.

Usage::

    python benchmarks/bench_commands.py [--parts run,sweep,fresh] [--repeat 3] [--python PY] [--baseline SRC]
        [--cold-cache] [--compare-install CMD]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from bench_common import MONTE_CARLO, children_cpu, cpu_model

ROOT = Path(__file__).resolve().parents[1]
#: Replaced by a directory that does not exist yet, at every call (``shoal run --out``).
NEW_DIR = "<new directory>"


def timed(cmd: Sequence[str], env: dict[str, str], cwd: Path | None = None) -> tuple[float, float]:
    """(wall s, CPU s of the command and its children) of one run of ``cmd``; exits on failure.

    A :data:`NEW_DIR` argument becomes a directory that does not exist yet (removed afterwards).
    """
    scratch = Path(tempfile.mkdtemp(prefix="shoal-bench-run-"))
    cmd = [str(scratch / "out") if a == NEW_DIR else a for a in cmd]
    t0, c0 = time.perf_counter(), children_cpu()
    proc = subprocess.run(list(cmd), capture_output=True, text=True, env=env, cwd=cwd, check=False)
    wall, cpu = time.perf_counter() - t0, children_cpu() - c0
    shutil.rmtree(scratch, ignore_errors=True)
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n")
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}")
    return wall, cpu


def environment(src: Path | None, keep: bool) -> dict[str, str]:
    """The commands' environment: ``src`` first on PYTHONPATH, PYTHONDONTWRITEBYTECODE dropped unless ``keep``."""
    env = dict(os.environ)
    if not keep:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), *filter(None, [env.get("PYTHONPATH", "")])])
    return env


def sweep_file(tmp: Path, python: str, env: dict[str, str]) -> Path:
    """Write the Monte-Carlo scenario of bench_sweep.py (thesis/3.7.3, first scheme, [monte_carlo]) into ``tmp``."""
    code = (
        "import copy,sys,tomli_w;from shoal.scenarios.loader import load_scenario;"
        "raw=copy.deepcopy(load_scenario('thesis/3.7.3').raw);raw['schemes']=raw['schemes'][:1];"
        f"raw['monte_carlo']={MONTE_CARLO!r};open(sys.argv[1],'w').write(tomli_w.dumps(raw))"
    )
    path = tmp / "mc-3.7.3.toml"
    subprocess.run([python, "-c", code, str(path)], check=True, env=env)
    return path


def commands(python: str, tmp: Path, parts: set[str], env: dict[str, str], runs: int) -> dict[str, list[str]]:
    """The timed commands of ``parts`` (each writes into ``tmp``)."""
    shoal = [python, "-m", "shoal.cli.main"]
    out: dict[str, list[str]] = {}
    if "run" in parts:
        out["shoal run thesis/3.7.2 (figures + report)"] = [*shoal, "run", "thesis/3.7.2", "--out", NEW_DIR, "-q"]
        out["shoal run thesis/3.7.2 --no-figures --no-report"] = [
            *shoal, "run", "thesis/3.7.2", "--out", NEW_DIR, "-q", "--no-figures", "--no-report",
        ]  # fmt: skip
    if "sweep" in parts:
        scen = sweep_file(tmp, python, env)
        out[f"shoal sweep --monte-carlo {runs} (thesis/3.7.3, 6 agents x 100 s)"] = [
            *shoal, "sweep", str(scen), "--monte-carlo", str(runs), "--seed", "1", "--out", str(tmp / "store"), "-q",
        ]  # fmt: skip
    return out


def quickstart() -> list[str]:
    """The README's first quick-start command, split at ``&&``: venv, installation, run."""
    out = subprocess.run(["bash", str(ROOT / ".ci" / "run"), "--print-quickstart"], capture_output=True, text=True, check=True)
    return [part.strip() for part in out.stdout.splitlines()[0].split("&&")]


def fresh_env(tmp: Path, keep: bool, cold: bool) -> dict[str, str]:
    """The environment of a fresh-clone command: no PYTHONPATH; with ``cold``, empty pip and uv caches."""
    env = environment(None, keep)
    env.pop("PYTHONPATH", None)
    if cold:
        env["PIP_NO_CACHE_DIR"] = "1"
        env["UV_CACHE_DIR"] = str(tempfile.mkdtemp(prefix="uv-cache-", dir=tmp))
    return env


def fresh_install(
    tmp: Path, name: str, install: str, keep: bool, cold: bool
) -> tuple[Path, tuple[float, float], tuple[float, float]]:
    """Clone HEAD into ``tmp/name``, make ``.venv`` and run ``install`` there: (clone, venv time, install time)."""
    clone = tmp / name
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    env = fresh_env(tmp, keep, cold)
    t_venv = timed(["python3", "-m", "venv", ".venv"], env, clone)
    t_install = timed(["bash", "-c", install], env, clone)
    return clone, t_venv, t_install


def fresh_clone(tmp: Path, keep: bool, cold: bool, compare: str | None) -> None:
    """The README's first command in a fresh clone of HEAD; venv, installation and first run timed apart."""
    venv, install, run = quickstart()
    assert venv == "python3 -m venv .venv" and run.endswith("shoal run thesis/3.7.2"), (venv, run)
    if compare:  # the other installation first, so both meet the same registry caches (if any)
        _, c_venv, c_install = fresh_install(tmp, "clone-compare", compare, keep, cold)
    clone, t_venv, t_pip = fresh_install(tmp, "clone", install, keep, cold)
    env = fresh_env(tmp, keep, cold)
    t_run = timed(["bash", "-c", run], env, clone)
    t_warm = timed([".venv/bin/shoal", "run", "thesis/3.7.2", "--out", str(tmp / "warm"), "-q"], env, clone)
    total = t_venv[0] + t_pip[0] + t_run[0]
    print(f"fresh clone ({'empty' if cold else 'existing'} installer caches), wall s (CPU s):")
    print(f"  {venv:<48} {t_venv[0]:7.2f} ({t_venv[1]:6.2f})")
    print(f"  {install:<48} {t_pip[0]:7.2f} ({t_pip[1]:6.2f})")
    print(f"  {run + ' (cold)':<48} {t_run[0]:7.2f} ({t_run[1]:6.2f})")
    print(f"  {'the README first command, in all':<48} {total:7.2f}  (target < 90 s)")
    print(f"  {'a second shoal run thesis/3.7.2 (warm)':<48} {t_warm[0]:7.2f} ({t_warm[1]:6.2f})")
    if compare:
        print(f"  compared: {venv} {c_venv[0]:.2f} ({c_venv[1]:.2f}), {compare} {c_install[0]:.2f} ({c_install[1]:.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--parts", default="run,sweep", help="comma-separated: run, sweep, fresh")
    ap.add_argument("--repeat", type=int, default=3, help="best of R (interleaved with --baseline)")
    ap.add_argument("--python", default=sys.executable, help="the interpreter of the environment to time")
    ap.add_argument("--baseline", type=Path, default=None, help="another src/ tree to time the same commands with")
    ap.add_argument("--runs", type=int, default=1000, help="Monte-Carlo runs of the sweep")
    ap.add_argument("--keep-env", action="store_true", help="keep PYTHONDONTWRITEBYTECODE if set")
    ap.add_argument("--cold-cache", action="store_true", help="fresh: empty pip and uv caches")
    ap.add_argument("--compare-install", default=None, help="fresh: also time this installation command in another clone")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    print(f"CPU: {cpu_model()}; {os.cpu_count()} logical cores; python {platform.python_version()}; {args.python}")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="shoal-bench-commands-") as name:
        tmp = Path(name)
        trees = {"this": ROOT / "src", **({"baseline": args.baseline.resolve()} if args.baseline else {})}
        envs = {k: environment(v, args.keep_env) for k, v in trees.items()}
        cmds = {k: commands(args.python, tmp / k, parts, envs[k], args.runs) for k in trees}
        best = {k: {c: (math.inf, math.inf) for c in cmds[k]} for k in trees}
        walls: dict[str, dict[str, list[float]]] = {k: {c: [] for c in cmds[k]} for k in trees}
        for k in trees:  # warm-up: bytecode, numba's cache
            for cmd in cmds[k].values():
                timed(cmd, envs[k])
        for _ in range(args.repeat):
            for k in trees:
                for label, cmd in cmds[k].items():
                    w, c = timed(cmd, envs[k])
                    walls[k][label].append(w)
                    bw, bc = best[k][label]
                    best[k][label] = (min(bw, w), min(bc, c))
        print(f"load average after: {os.getloadavg()[0]:.2f}")
        print(f"warm, best of {args.repeat} [median wall], wall s (CPU s of the process and its children):")
        for label in cmds["this"]:
            w, c = best["this"][label]
            line = f"  {label:<52} {w:6.2f} ({c:5.2f}) [{statistics.median(walls['this'][label]):5.2f}]"
            if "baseline" in best:
                bw, bc = best["baseline"][label]
                med = statistics.median(walls["baseline"][label])
                line += f"   baseline {bw:6.2f} ({bc:5.2f}) [{med:5.2f}]  this/baseline {w / bw:.2f}x wall, {c / bc:.2f}x CPU"
            print(line)
        if "fresh" in parts:
            fresh_clone(tmp, args.keep_env, args.cold_cache, args.compare_install)


if __name__ == "__main__":
    main()
