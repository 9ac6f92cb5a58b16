"""Draw independent figures in parallel: one forked process per figure.

matplotlib holds the GIL while it builds and rasterises a figure, so threads
do not help; forked processes do, and they start in milliseconds because they
inherit the already imported matplotlib and the data (no pickling).  Where
``fork`` is not available (Windows, macOS' default) or only one core is free,
the figures are drawn one after the other in this process.

A worker that fails exits with status 1 without printing; its figure is then
drawn again in this process, so the caller sees the real exception.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
from collections.abc import Callable, Sequence
from multiprocessing.connection import wait
from typing import Any, Final

#: Never more workers than this (each holds a figure in memory).
MAX_WORKERS: Final = 8


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def default_workers(n_jobs: int) -> int:
    """One worker per job, at most one per available core and at most :data:`MAX_WORKERS`."""
    return max(1, min(n_jobs, available_cores(), MAX_WORKERS))


def _child(job: Callable[[], Any]) -> None:
    gc.disable()  # one figure, then os._exit: cyclic collection passes would only cost time
    try:
        job()
    except BaseException:  # reported through the exit status; the parent draws it again
        os._exit(1)
    os._exit(0)  # skip the parent's atexit handlers and buffered output


def run_jobs(jobs: Sequence[Callable[[], Any]], workers: int | None = None, beside: Callable[[], Any] | None = None) -> None:
    """Run every job (a callable that writes a file) in up to ``workers`` forked processes.

    ``workers=None`` picks :func:`default_workers`; ``workers=1`` runs them here, in order.
    ``beside`` is called here once the first workers have started (other work of this
    process, e.g. another output file, done while they draw); without workers, first.
    """
    n = default_workers(len(jobs)) if workers is None else max(1, workers)
    if n == 1 or len(jobs) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        if beside is not None:
            beside()
        for job in jobs:
            job()
        return
    ctx = multiprocessing.get_context("fork")
    pending = list(jobs)
    running: list[tuple[Any, Callable[[], Any]]] = []
    failed: list[Callable[[], Any]] = []
    try:
        while pending or running:
            while pending and len(running) < n:
                job = pending.pop(0)
                proc = ctx.Process(target=_child, args=(job,), daemon=True)
                proc.start()
                running.append((proc, job))
            if beside is not None:
                beside()
                beside = None
            # the next job starts as soon as any worker is done (not the oldest: jobs differ in length)
            ended = set(wait([proc.sentinel for proc, _ in running]))
            for proc, job in [r for r in running if r[0].sentinel in ended]:
                running.remove((proc, job))
                proc.join()
                if proc.exitcode != 0:
                    failed.append(job)
    finally:
        for proc, _ in running:
            proc.terminate()
            proc.join()
    for job in failed:
        job()
