"""Grids and Monte-Carlo studies of a path-following scenario (``shoal sweep PATH_SCENARIO [--grid ...] [--monte-carlo N]``).

A path-following run's randomness is the acoustic network's (packet loss, jitter) and the
vehicles' sensors' (noise, dropouts, DVL lock): each draw gives every random process of the
scenario its own seed (``network.seed`` where the network is acoustic,
``path_following.sensing_seed`` where the vehicles navigate on their sensors), drawn as the
formation sweeps draw theirs (:func:`shoal.study.sweep.run_seeds`, :func:`~shoal.study.sweep.draw_seeds`),
and runs the whole scenario with them (:func:`shoal.study.path_following.run_path_following`, on the
scenario's ``path_following.engine``: ``auto`` takes the compiled fleet calls; one draw per process).
The draws go to the sweep's resumable Parquet store (:class:`shoal.io.store.SweepStore`): one part per
finished draw, so a crash or Ctrl-C keeps every finished draw and the same command resumes;
``shoal sweep --summary STORE`` prints the statistics over the draws of every metric of ``metrics.csv``
(``fleet`` rows stored as ``team``).  A scenario
with neither an acoustic network nor sensors has nothing to draw and is refused.

``--grid key=v1,v2`` (dotted keys of the file, as ``--set``) runs every point of the cartesian product;
with ``--monte-carlo N`` each point runs the same ``N`` draws (draw ``i`` gives every point the same
seeds: the points are compared on common random numbers), without it each point runs once on the
scenario's own seeds.  Every point is validated before anything runs.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from shoal.errors import ShoalError
from shoal.io.store import SweepStore
from shoal.scenarios.path_section import PathFollowingScenario, build_path_scenario
from shoal.study.path_following import run_path_following
from shoal.study.path_outputs import metric_rows
from shoal.study.sweep import (
    SweepBackend,
    SweepError,
    SweepReport,
    apply_values,
    describe_difference,
    draw_seeds,
    manifest_header,
    parse_grid,
    run_seeds,
    value_kind,
)

__all__ = [
    "SEED_KEYS",
    "PathDraw",
    "PathSweepPlan",
    "plan_path_sweep",
    "run_path_draw",
    "run_path_sweep",
    "seed_keys",
    "with_values",
]

#: Why a path-following draw does not run on a formation engine (the ``engine_reason`` of its rows).
ENGINE_REASON = "path following runs in its own loop (docs/cooperative-path-following.md)"


@dataclass(frozen=True)
class PathDraw:
    """One run: its id, its 63-bit seed (``None``: the scenario's own seeds), the seeds it gives the scenario's
    random processes (``values``) and its grid point's values (``params``)."""

    run_id: int
    seed: int | None
    values: dict[str, int]
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PathSweepPlan:
    """A validated Monte-Carlo of a path-following scenario."""

    scenario: PathFollowingScenario
    n: int
    seed: int | None
    keys: tuple[str, ...]
    draws: tuple[PathDraw, ...]
    grid: dict[str, list[Any]] = field(default_factory=dict)
    param_types: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.scenario.name

    def manifest(self) -> dict[str, Any]:
        """The store manifest (its ``fingerprint`` identifies the command)."""
        ident = {"grid": self.grid, "monte_carlo": self.n, "seed": self.seed, "kind": "path_following"}
        return {
            **manifest_header(self.name, self.scenario.source, self.scenario.raw, ident),
            "kind": "path_following",
            "grid": self.grid,
            "monte_carlo": None if self.n == 0 else {"n": self.n, "seed": self.seed, "drawn": list(self.keys)},
            "param_columns": list(self.param_types),
            "param_types": self.param_types,
            "cases": [""],
            "schemes": [self.scenario.scheme],
            "n_runs": len(self.draws),
            "run_ids": [d.run_id for d in self.draws],
            "runs": [{"run_id": d.run_id, "params": {**d.params, **d.values}, "seed": d.seed} for d in self.draws],
            "notes": [],
        }


def plan_path_sweep(sc: PathFollowingScenario, monte_carlo: int, seed: int, grid: Sequence[str] = ()) -> PathSweepPlan:
    """The runs of ``sc``: every point of the ``--grid`` options times ``monte_carlo`` draws from the root ``seed``
    (or once on the scenario's seeds); a :class:`SweepError` or ``ScenarioError`` naming the key otherwise."""
    if monte_carlo < 0:
        raise SweepError(f"--monte-carlo must be >= 0, got {monte_carlo}")
    if seed < 0:
        raise SweepError(f"--seed must be >= 0, got {seed}")
    axes = parse_grid(grid)
    if not axes and monte_carlo == 0:
        raise SweepError("nothing to sweep: give --grid key=v1,v2,... and/or --monte-carlo N")
    points = [dict(zip([a.key for a in axes], combo, strict=True)) for combo in itertools.product(*(a.values for a in axes))]
    scenarios = [with_values(sc, p) for p in points]  # every point validated before anything runs
    keys: tuple[str, ...] = ()
    if monte_carlo:
        drawn = {k for s in scenarios for k in seed_keys(s)}
        keys = tuple(k for k in SEED_KEYS if k in drawn)
        if not keys:
            raise SweepError(
                f"{sc.source}: a Monte-Carlo of a path-following scenario draws the acoustic network's and the sensors' "
                "seeds, and this one has neither (an ideal network, the true state): every draw would be the same run; "
                'add [network] model = "acoustic" or a [path_following.sensing6] table'
            )
        clash = [a.key for a in axes if a.key in keys]
        if clash:
            raise SweepError(f"--grid {clash[0]}: every Monte-Carlo draw sets it; sweep it on the grid or draw it, not both")
    seeds: list[int | None] = list(run_seeds(seed, monte_carlo)) if monte_carlo else [None]
    draws = tuple(
        PathDraw(k * len(seeds) + i, s, draw_seeds(keys, s) if s is not None else {}, p)
        for k, p in enumerate(points)
        for i, s in enumerate(seeds)
    )
    types = {a.key: value_kind(a.values) for a in axes} | dict.fromkeys(keys, "int")
    grid_values = {a.key: list(a.values) for a in axes}
    return PathSweepPlan(sc, monte_carlo, seed if monte_carlo else None, keys, draws, grid_values, types)


#: The keys that seed a path-following scenario's random processes, in the order a draw sets them.
SEED_KEYS = ("network.seed", "path_following.sensing_seed")


def seed_keys(sc: PathFollowingScenario) -> tuple[str, ...]:
    """The keys of :data:`SEED_KEYS` that seed something random in ``sc``: the acoustic network's draws (packet loss,
    jitter), the sensors' (where the vehicles navigate on them)."""
    on = (sc.network.model != "ideal", sc.navigation is not None)
    return tuple(k for k, used in zip(SEED_KEYS, on, strict=True) if used)


#: One draw's rows: its results rows and its run rows (:meth:`shoal.io.store.SweepStore.write_chunk`).
Rows = tuple[list[dict[str, Any]], list[dict[str, Any]]]


def with_values(sc: PathFollowingScenario, values: dict[str, Any]) -> PathFollowingScenario:
    """``sc`` with the dotted ``values`` set, as ``--set`` sets them, and validated again."""
    if not values:
        return sc
    raw, _ = apply_values(sc.raw, values, sc.source)
    return build_path_scenario(raw, sc.source)


def run_path_draw(sc: PathFollowingScenario, draw: PathDraw) -> Rows:
    """One draw's rows: its ``metrics.csv`` rows (``fleet`` as ``team``; a surface leader's as metrics of their own,
    ``surface_cross_track_rms``, ...) and its run row (status ``ok``, or ``diverged`` with the message of a
    diverging run or navigation filter)."""
    base = {"run_id": draw.run_id, **draw.params, **draw.values, "seed": draw.seed, "case": "", "scheme": sc.scheme}
    t0 = time.perf_counter()
    status, message, results = "ok", "", []
    try:
        r = run_path_following(with_values(sc, {**draw.params, **draw.values}))
        for row in metric_rows(r):
            agent, metric = ("team" if row["agent"] == "fleet" else row["agent"]), row["metric"]
            if agent == "surface":  # a mixed fleet's surface leader: its own metrics, never pooled with the REMUS'
                metric = f"surface_{metric}"
            results.append({**base, "agent": agent, "dof": row["dof"], "metric": metric, "value": row["value"]})
    except ShoalError as exc:  # a diverging run or filter: recorded, the study goes on
        status, message = "diverged", str(exc)
    run = {**base, "label": sc.scheme, "status": status, "t_diverged": None, "message": message,
           "wall_s": time.perf_counter() - t0, "engine": sc.resolved_engine,
           "engine_reason": ENGINE_REASON}  # fmt: skip
    return results, [run]


def run_path_chunk(sc: PathFollowingScenario, draws: Sequence[PathDraw], n_threads: int | None = None) -> Rows:
    """The rows of the ``draws`` of ``sc`` (:class:`~shoal.study.sweep.SweepBackend`'s work: ``n_threads`` is unused,
    a path-following run is single-threaded)."""
    results: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    for d in draws:
        res, run = run_path_draw(sc, d)
        results += res
        runs += run
    return results, runs


def _draws(plan: PathSweepPlan, todo: list[PathDraw], backend: SweepBackend | None) -> Iterator[Rows]:
    """The rows of each draw of ``todo`` as it finishes: in this process, one after the other, or on ``backend``'s
    processes (a draw a chunk)."""
    if backend is None:
        for d in todo:
            yield run_path_draw(plan.scenario, d)
        return
    yield from backend.run([[d] for d in todo])


def run_path_sweep(
    plan: PathSweepPlan, out: Path, *, workers: int = 1, progress: Callable[[int, int, int], None] | None = None
) -> SweepReport:
    """Run (or resume) the draws of ``plan`` into the store ``out``; one part per finished draw.

    ``progress(finished, total, failed so far)`` after each draw.  On ``KeyboardInterrupt`` every
    finished draw is already in the store; the interrupt propagates (the worker processes are stopped).
    A draw whose worker process died is in the report's ``lost`` (run again to retry it).
    """
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    store = SweepStore.create_or_resume(Path(out), plan.manifest(), describe_difference)
    done = store.finished_run_ids()
    todo = [d for d in plan.draws if d.run_id not in done]
    n_done, failed, total = len(done), 0, len(plan.draws)
    if progress is not None:
        progress(n_done, total, 0)
    n = min(workers, max(1, len(todo)))  # the formation sweeps' process backend: a lost draw is named, not raised
    backend = SweepBackend("process", n, None, work=partial(run_path_chunk, plan.scenario)) if n > 1 else None
    interrupted = False
    try:
        for results, runs in _draws(plan, todo, backend):
            store.write_chunk(results, runs)
            n_done += 1
            failed += sum(r["status"] != "ok" for r in runs)
            if progress is not None:
                progress(n_done, total, failed)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        if backend is not None:
            backend.close(interrupted)
    lost = backend.failures if backend is not None else []
    executed = len(todo) - len(lost)
    return SweepReport(store.path, total, len(done), executed, store.status_counts(), lost, chunk_size=1)
