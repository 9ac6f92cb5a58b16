"""The forked output helper of ``shoal run`` writes what the calling process writes, and falls back on failure."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from shoal.plots.context import CaseContext
from shoal.report import background
from shoal.report.background import PARTS, OutputHelper
from shoal.scenarios.loader import load_scenario
from shoal.study.runner import all_runs, run_built
from shoal.study.sweep import set_values


@pytest.fixture(scope="module")
def finished() -> tuple[list, list, object, list]:
    loaded = load_scenario("thesis/3.7.2")
    loaded, _ = set_values(loaded.raw, loaded.source, {"simulation.t_final": 1.0, "metrics.steady_window": 0.5}, option="--set")
    runs = all_runs(loaded)
    outcomes = [run_built(r, lambda f: None) for r in runs]
    contexts = [("", CaseContext.from_runs(runs))]
    return runs, outcomes, runs[0].metrics, contexts


def _write(tmp: Path, finished: tuple, *, enabled: bool) -> Path:
    from shoal.io.outputs import write_csv
    from shoal.study.tables import METRICS_COLUMNS, RUNS_COLUMNS, metrics_rows, run_rows

    _, outcomes, spec, contexts = finished
    tmp.mkdir()
    helper = OutputHelper(tmp, enabled=enabled)
    write_csv(tmp / "metrics.csv", metrics_rows(outcomes), METRICS_COLUMNS)
    write_csv(tmp / "runs.csv", run_rows(outcomes), RUNS_COLUMNS)
    helper.finish(["timeseries", "figures"], outcomes, spec, contexts)
    assert not helper.forked  # finished and closed
    return tmp


def _same_outputs(a: Path, b: Path) -> None:
    with xr.open_dataset(a / "timeseries.nc", engine="scipy") as da, xr.open_dataset(b / "timeseries.nc", engine="scipy") as db:
        xr.testing.assert_identical(da.load(), db.load())
        assert da["eta"].attrs["units"] and np.isfinite(da["eta"].values).any()
    assert sorted(p.name for p in (a / "figures").iterdir()) == sorted(p.name for p in (b / "figures").iterdir())
    assert len(list((a / "figures").glob("*.png"))) >= 5


def test_helper_writes_what_the_calling_process_writes(tmp_path: Path, finished: tuple, monkeypatch: pytest.MonkeyPatch) -> None:
    parent = os.getpid()
    real = background.write_parts
    here_calls: list[object] = []

    def recorded(*args: object, **kwargs: object) -> None:
        if os.getpid() == parent:
            here_calls.append(args[1])
        real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(background, "write_parts", recorded)
    forked = _write(tmp_path / "forked", finished, enabled=True)
    probe = OutputHelper(tmp_path, enabled=True)
    if probe.forked:  # fork and two cores: the helper did it all
        assert here_calls == []
    probe.close()
    monkeypatch.setattr(background, "write_parts", real)
    here = _write(tmp_path / "here", finished, enabled=False)
    _same_outputs(forked, here)


def test_a_failing_helper_is_replaced_by_the_calling_process(
    tmp_path: Path, finished: tuple, monkeypatch: pytest.MonkeyPatch
) -> None:
    parent = os.getpid()
    real = background.write_parts

    def fails_in_the_helper(*args: object, **kwargs: object) -> None:
        if os.getpid() != parent:
            raise RuntimeError("helper broke")
        real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(background, "write_parts", fails_in_the_helper)
    broken = _write(tmp_path / "broken", finished, enabled=True)
    monkeypatch.setattr(background, "write_parts", real)
    here = _write(tmp_path / "here", finished, enabled=False)
    _same_outputs(broken, here)


def test_closing_an_unused_helper_writes_nothing(tmp_path: Path) -> None:
    helper = OutputHelper(tmp_path, enabled=True)
    helper.close()
    helper.close()  # twice is harmless
    assert list(tmp_path.iterdir()) == []
    assert PARTS == ("timeseries", "figures", "report")


def test_the_helper_exits_when_its_caller_is_gone(tmp_path: Path) -> None:
    """A caller that dies without close() (killed) closes its end of the pipe: the helper must see EOF
    and exit, not wait for ever on its own inherited copy of that end."""
    helper = OutputHelper(tmp_path, enabled=True, parts=["timeseries"])
    if not helper.forked:
        pytest.skip("no fork or a single core: no helper process")
    proc, conn = helper._proc, helper._conn
    conn.close()  # what the kernel does for a killed caller: no message, the fd closed
    proc.join(timeout=30)
    alive = proc.is_alive()
    if alive:
        proc.terminate()
        proc.join()
    helper._proc = helper._conn = None
    assert not alive
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_time_series_write_is_done_again(tmp_path: Path, finished: tuple, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C while the helper writes timeseries.nc (beside the figure workers): the figures stop, but the
    time series of the finished runs is still written before the interruption goes on."""
    import shoal.io.outputs

    _, outcomes, spec, contexts = finished
    real = shoal.io.outputs.write_timeseries
    calls: list[int] = []

    def interrupted_once(path: Path, outs: list) -> None:
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt
        real(path, outs)

    monkeypatch.setattr(shoal.io.outputs, "write_timeseries", interrupted_once)
    with pytest.raises(KeyboardInterrupt):
        background.write_parts(tmp_path, ["timeseries", "figures"], outcomes, spec, contexts)
    assert len(calls) == 2
    with xr.open_dataset(tmp_path / "timeseries.nc", engine="scipy") as ds:
        assert ds.sizes["run"] == len(outcomes)


def _sleeping_figure_workers(
    out_dir: Path, parts: list, outcomes: list, spec: object, contexts: list, done: object = None
) -> None:
    """Stands in for the helper's write_parts: two figure workers that never finish."""
    import time

    from shoal.plots.parallel import run_jobs

    def job() -> None:
        (out_dir / f"worker-{os.getpid()}").write_text("")
        time.sleep(120)

    run_jobs([job, job], workers=2)


def test_stopping_a_busy_helper_stops_its_figure_workers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """close() on a helper still drawing terminates it; its figure workers must not draw on, orphaned."""
    import pickle
    import time

    monkeypatch.setattr(background, "write_parts", _sleeping_figure_workers)
    helper = OutputHelper(tmp_path, enabled=True, parts=["timeseries"])
    if not helper.forked:
        pytest.skip("no fork or a single core: no helper process")
    helper._sent = True
    helper._conn.send_bytes(pickle.dumps((["figures"], [], None, []), protocol=5))
    deadline = time.monotonic() + 30
    while len(list(tmp_path.glob("worker-*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    pids = [int(p.name.split("-")[1]) for p in tmp_path.glob("worker-*")]
    assert len(pids) == 2
    helper.close()
    time.sleep(0.5)
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        alive.append(pid)
        os.kill(pid, 15)  # the workers this test started
    assert not alive
