"""The compiled kernels are built once per process, whichever threads ask for them at once."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from shoal.sim.engines.build_once import BuildOnce


def test_concurrent_first_calls_build_once_and_share_the_value() -> None:
    calls: list[int] = []
    inside = threading.Event()

    def build() -> object:
        calls.append(1)
        inside.set()
        time.sleep(0.05)  # the other threads arrive while the build runs
        return object()

    once: BuildOnce[object] = BuildOnce(build)
    with ThreadPoolExecutor(max_workers=8) as pool:
        values = list(pool.map(lambda _: once.get(), range(16)))
    assert len(calls) == 1 and inside.is_set() and once.built
    assert all(v is values[0] for v in values)


def test_a_failed_build_is_retried() -> None:
    attempts: list[int] = []

    def build() -> int:
        attempts.append(1)
        if len(attempts) == 1:
            raise RuntimeError("first build fails")
        return 7

    once: BuildOnce[int] = BuildOnce(build)
    with pytest.raises(RuntimeError, match="first build fails"):
        once.get()
    assert not once.built and once.get() == 7 and len(attempts) == 2


def test_the_scalar_and_batch_kernels_from_several_threads_are_one_object_each() -> None:
    pytest.importorskip("numba")
    from shoal.sim.engines import scalar

    barrier = threading.Barrier(4)

    def get(k: int) -> object:
        barrier.wait()
        return scalar._build_kernel() if k % 2 == 0 else scalar._build_batch_kernel()

    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(get, range(4)))
    assert got[0] is got[2] is scalar._build_kernel()
    assert got[1] is got[3] is scalar._build_batch_kernel()
    assert got[0] is scalar._k_run  # the module's names are the compiled dispatchers
