"""Monte-Carlo studies of a path-following scenario (``shoal sweep PATH_SCENARIO --monte-carlo N``).

A path-following run's randomness is the acoustic network's (packet loss, jitter) and the
vehicles' sensors' (noise, dropouts, DVL lock): each draw gives every random process of the
scenario its own seed (``network.seed`` where the network is acoustic,
``path_following.sensing_seed`` where the vehicles navigate on their sensors), drawn as the
formation sweeps draw theirs (:func:`shoal.study.sweep.run_seeds`, :func:`~shoal.study.sweep.draw_seeds`),
and runs the whole scenario with them (:func:`shoal.study.path_following.run_path_following`,
numpy, one draw per process).  The draws go to the sweep's resumable Parquet store
(:class:`shoal.io.store.SweepStore`): one part per finished draw, so a crash or Ctrl-C keeps every
finished draw and the same command resumes; ``shoal sweep --summary STORE`` prints the statistics
over the draws of every metric of ``metrics.csv`` (``fleet`` rows stored as ``team``).  A scenario
with neither an acoustic network nor sensors has nothing to draw and is refused.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shoal.errors import ShoalError
from shoal.io.store import SweepStore
from shoal.scenarios.path_section import PathFollowingScenario, build_path_scenario
from shoal.study.path_following import run_path_following
from shoal.study.path_outputs import metric_rows
from shoal.study.sweep import SweepError, SweepReport, describe_difference, draw_seeds, manifest_header, run_seeds

__all__ = ["PathDraw", "PathSweepPlan", "plan_path_sweep", "run_path_draw", "run_path_sweep"]

#: Why a path-following draw does not run on a formation engine (the ``engine_reason`` of its rows).
ENGINE_REASON = "path following runs in its own numpy loop (docs/cooperative-path-following.md)"


@dataclass(frozen=True)
class PathDraw:
    """One draw: its run id, its 63-bit seed and the seeds it gives the scenario's random processes."""

    run_id: int
    seed: int
    values: dict[str, int]


@dataclass(frozen=True)
class PathSweepPlan:
    """A validated Monte-Carlo of a path-following scenario."""

    scenario: PathFollowingScenario
    n: int
    seed: int
    keys: tuple[str, ...]
    draws: tuple[PathDraw, ...]

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.scenario.name

    def manifest(self) -> dict[str, Any]:
        """The store manifest (its ``fingerprint`` identifies the command)."""
        ident = {"grid": {}, "monte_carlo": self.n, "seed": self.seed, "kind": "path_following"}
        types = dict.fromkeys(self.keys, "int")
        return {
            **manifest_header(self.name, self.scenario.source, self.scenario.raw, ident),
            "kind": "path_following",
            "grid": {},
            "monte_carlo": {"n": self.n, "seed": self.seed, "drawn": list(self.keys)},
            "param_columns": list(types),
            "param_types": types,
            "cases": [""],
            "schemes": [self.scenario.scheme],
            "n_runs": self.n,
            "run_ids": [d.run_id for d in self.draws],
            "runs": [{"run_id": d.run_id, "params": d.values, "seed": d.seed} for d in self.draws],
            "notes": [],
        }


def plan_path_sweep(sc: PathFollowingScenario, monte_carlo: int, seed: int) -> PathSweepPlan:
    """The draws of ``monte_carlo`` runs of ``sc`` from the root ``seed`` (a :class:`SweepError` if nothing is random)."""
    if monte_carlo < 1:
        raise SweepError(f"--monte-carlo must be >= 1 for a path-following scenario, got {monte_carlo}")
    if seed < 0:
        raise SweepError(f"--seed must be >= 0, got {seed}")
    random = (("network.seed", sc.network.model != "ideal"), ("path_following.sensing_seed", sc.navigation is not None))
    keys = tuple(k for k, on in random if on)
    if not keys:
        raise SweepError(
            f"{sc.source}: a Monte-Carlo of a path-following scenario draws the acoustic network's and the sensors' seeds, "
            "and this one has neither (an ideal network, the true state): every draw would be the same run; add "
            '[network] model = "acoustic" or a [path_following.sensing6] table'
        )
    draws = tuple(PathDraw(i, s, draw_seeds(keys, s)) for i, s in enumerate(run_seeds(seed, monte_carlo)))
    return PathSweepPlan(sc, monte_carlo, seed, keys, draws)


#: One draw's rows: its results rows and its run rows (:meth:`shoal.io.store.SweepStore.write_chunk`).
Rows = tuple[list[dict[str, Any]], list[dict[str, Any]]]


def _with_values(sc: PathFollowingScenario, values: dict[str, int]) -> PathFollowingScenario:
    raw = copy.deepcopy(sc.raw)
    for key, value in values.items():
        table, name = key.split(".")
        raw.setdefault(table, {})[name] = value
    return build_path_scenario(raw, sc.source)


def run_path_draw(sc: PathFollowingScenario, draw: PathDraw) -> Rows:
    """One draw's rows: its ``metrics.csv`` rows (``fleet`` as ``team``; a surface leader's as metrics of their own,
    ``surface_cross_track_rms``, ...) and its run row (status ``ok``, or ``diverged`` with the message of a
    diverging run or navigation filter)."""
    base = {"run_id": draw.run_id, **draw.values, "seed": draw.seed, "case": "", "scheme": sc.scheme}
    t0 = time.perf_counter()
    status, message, results = "ok", "", []
    try:
        r = run_path_following(_with_values(sc, draw.values))
        for row in metric_rows(r):
            agent, metric = ("team" if row["agent"] == "fleet" else row["agent"]), row["metric"]
            if agent == "surface":  # a mixed fleet's surface leader: its own metrics, never pooled with the REMUS'
                metric = f"surface_{metric}"
            results.append({**base, "agent": agent, "dof": row["dof"], "metric": metric, "value": row["value"]})
    except ShoalError as exc:  # a diverging run or filter: recorded, the study goes on
        status, message = "diverged", str(exc)
    run = {**base, "label": sc.scheme, "status": status, "t_diverged": None, "message": message,
           "wall_s": time.perf_counter() - t0, "engine": "numpy", "engine_reason": ENGINE_REASON}  # fmt: skip
    return results, [run]


def _draws(plan: PathSweepPlan, todo: list[PathDraw], workers: int) -> Iterator[Rows]:
    """The rows of each draw of ``todo`` as it finishes (in this process, or in ``workers`` processes)."""
    if workers == 1:
        for d in todo:
            yield run_path_draw(plan.scenario, d)
        return
    import multiprocessing

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        pending: set[Future[Any]] = {pool.submit(run_path_draw, plan.scenario, d) for d in todo}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                yield f.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def run_path_sweep(
    plan: PathSweepPlan, out: Path, *, workers: int = 1, progress: Callable[[int, int, int], None] | None = None
) -> SweepReport:
    """Run (or resume) the draws of ``plan`` into the store ``out``; one part per finished draw.

    ``progress(finished, total, failed so far)`` after each draw.  On ``KeyboardInterrupt`` every
    finished draw is already in the store; the interrupt propagates.
    """
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    store = SweepStore.create_or_resume(Path(out), plan.manifest(), describe_difference)
    done = store.finished_run_ids()
    todo = [d for d in plan.draws if d.run_id not in done]
    n_done, failed = len(done), 0
    if progress is not None:
        progress(n_done, plan.n, 0)
    for results, runs in _draws(plan, todo, min(workers, max(1, len(todo)))):
        store.write_chunk(results, runs)
        n_done += 1
        failed += sum(r["status"] != "ok" for r in runs)
        if progress is not None:
            progress(n_done, plan.n, failed)
    return SweepReport(store.path, plan.n, len(done), len(todo), store.status_counts(), [], chunk_size=1)
