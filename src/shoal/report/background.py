"""Write ``timeseries.nc``, the figures and ``report.html`` of ``shoal run`` in a forked helper process.

The helper is forked before the simulations start.  While the runs are
simulated (and numba loads its kernels) it imports matplotlib and the
report's modules, about half a second of CPU that would otherwise come after the last run;
then it receives the finished runs through a pipe (pickled, a few
milliseconds) and draws the figures (in up to one forked process per core,
:mod:`shoal.plots.parallel`), writing the NetCDF file and the report's text
while they are drawn; the report is written once the figures it embeds are.
What it writes is exactly what the same calls write in the calling process.

Where ``fork`` is not available or only one core is free, :meth:`OutputHelper.finish`
does the work in the calling process.  A part the helper did not finish
(it failed or died) is done again in the calling process, so the caller sees
the real exception.  Nothing here prints.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import pickle
import signal
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from shoal.plots.parallel import available_cores

if TYPE_CHECKING:  # pragma: no cover
    from shoal.io.outcome import RunOutcome
    from shoal.metrics.definitions import MetricSpec
    from shoal.plots.context import CaseContext

#: The parts the helper writes, in order.
PARTS: Final = ("timeseries", "figures", "report")

#: ``(case label, context)`` of each case, in the order the figures are drawn.
CaseContexts = Sequence[tuple[str, "CaseContext | None"]]


def write_parts(
    out_dir: Path,
    parts: Sequence[str],
    outcomes: Sequence[RunOutcome],
    spec: MetricSpec,
    contexts: CaseContexts,
    done: Callable[[str], None] | None = None,
) -> None:
    """Write ``parts`` (of :data:`PARTS`) of ``out_dir`` for ``outcomes``, calling ``done(part)`` after each.

    With figures, the time series and the report (but its figures) are written
    while the figure workers draw (:func:`shoal.plots.parallel.run_jobs`'s
    ``beside``); the report embeds the figures once they are all written.
    """
    finish_report: list[Callable[[], object]] = []
    ran: list[str] = []

    def timeseries() -> None:
        from shoal.io.outputs import write_timeseries

        write_timeseries(out_dir / "timeseries.nc", outcomes)
        ran.append("timeseries")  # only once written: one interrupted while writing is written again below
        if done is not None:
            done("timeseries")

    def beside() -> None:
        ran.append("beside")
        if "timeseries" in parts:
            timeseries()
        if "report" in parts:
            from shoal.report.writer import start_report

            finish_report.append(start_report(out_dir))

    if "figures" in parts:
        from shoal.plots.figures import plot_case

        try:
            for case, context in contexts:
                group = [o for o in outcomes if o.case == case]
                plot_case(group, spec, out_dir / "figures", case, context=context, beside=None if ran else beside)
        except BaseException:  # interrupted or failed before the time series: it is still written
            if "timeseries" in parts and "timeseries" not in ran:
                timeseries()
            raise
        if not ran:  # no case to draw
            beside()
        if done is not None:
            done("figures")
    else:
        beside()
    if "report" in parts:
        finish_report[0]()
        if done is not None:
            done("report")


def _warm_imports(parts: Sequence[str]) -> None:
    """Import what the parts need (matplotlib and the report's modules) before the data comes.

    A tiny figure drawn to memory also runs the imports matplotlib makes only
    on first use (its fonts, Pillow), so the figure workers forked later
    inherit them.  ``timeseries.nc`` needs numpy only (:mod:`shoal.io.netcdf3`).
    """
    import io

    import shoal.io.outputs

    if "report" in parts:
        import shoal.report.writer
    if "figures" in parts or "report" in parts:  # the report draws the FDI/saturation figures figures/ lacks
        import matplotlib.figure

        import shoal.plots.figures  # noqa: F401

        fig = matplotlib.figure.Figure(figsize=(1, 1))
        fig.add_subplot().set_title("warm-up")
        fig.savefig(io.BytesIO(), format="png", dpi=20)


class _Stopped(BaseException):
    """Raised in the helper (and the figure workers it forks) by ``SIGTERM``: :meth:`OutputHelper.close`."""


def _stop(signum: int, frame: object) -> None:
    raise _Stopped


def _helper(conn: Any, out_dir: Path, parts: Sequence[str], caller_end: Any = None) -> None:
    """The helper process: warm the imports, wait for the runs, write the parts, say which are done.

    ``caller_end`` is the caller's end of the pipe, inherited through ``fork``: closed first, so that
    the helper sees the end of the pipe (and exits) when the caller dies without :meth:`OutputHelper.close`
    (killed, ``SIGTERM``) instead of waiting for ever on a pipe it holds open itself.  ``SIGTERM``
    (:meth:`OutputHelper.close` stopping a busy helper) raises here, so that the figure workers are
    stopped too (:func:`shoal.plots.parallel.run_jobs` terminates them on the way out; they inherit
    the handler and remove their temporary files) instead of drawing on after the command ended.

    After the imports the collector's generations are frozen: the objects of the imported modules
    are never scanned again (about a tenth of the figures' CPU time was cyclic collection passes
    over them), and the figure workers forked later inherit that.
    """
    signal.signal(signal.SIGTERM, _stop)
    if caller_end is not None:
        caller_end.close()
    try:
        _warm_imports(parts)
        gc.freeze()
        message = conn.recv_bytes()
        if not message:  # the caller gave up (interrupted, or an error before the outputs)
            os._exit(0)
        parts, outcomes, spec, contexts = pickle.loads(message)
        write_parts(out_dir, parts, outcomes, spec, contexts, done=lambda part: conn.send_bytes(part.encode()))
    except BaseException:  # reported by the missing "done" messages; the caller writes the rest itself
        os._exit(1)
    os._exit(0)  # skip the caller's atexit handlers and buffered output


class OutputHelper:
    """A forked process that writes the outputs of finished runs; see the module docstring.

    Parameters
    ----------
    out_dir
        The run directory.
    parts
        The parts it will probably write (:data:`PARTS`); it imports only what they need.
    enabled
        Fork the helper (when ``fork`` exists and two cores are free); False: :meth:`finish`
        writes in the calling process.
    """

    def __init__(self, out_dir: Path, *, enabled: bool = True, parts: Sequence[str] = PARTS) -> None:
        self.out_dir = out_dir
        self._proc: Any = None
        self._conn: Any = None
        self._sent = False
        if enabled and available_cores() >= 2 and "fork" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("fork")
            mine, theirs = ctx.Pipe(duplex=True)
            # not a daemon: daemons may not fork, and the helper forks the figure workers (close() stops it)
            self._proc = ctx.Process(target=_helper, args=(theirs, out_dir, tuple(parts), mine), daemon=False)
            self._proc.start()
            theirs.close()
            self._conn = mine

    @property
    def forked(self) -> bool:
        """Whether a helper process is running."""
        return self._proc is not None

    def finish(self, parts: Sequence[str], outcomes: Sequence[RunOutcome], spec: MetricSpec, contexts: CaseContexts) -> None:
        """Write ``parts`` of the run directory (through the helper where there is one); return when done."""
        if self._proc is None or not parts:
            self.close()
            write_parts(self.out_dir, parts, outcomes, spec, contexts)
            return
        done: set[str] = set()
        try:
            self._sent = True
            self._conn.send_bytes(pickle.dumps((list(parts), list(outcomes), spec, list(contexts)), protocol=5))
            while len(done) < len(parts):
                done.add(self._conn.recv_bytes().decode())
        except (EOFError, OSError):  # the helper failed: what it did not finish is written below
            pass
        finally:
            self.close()
        rest = [p for p in parts if p not in done]
        if rest:
            write_parts(self.out_dir, rest, outcomes, spec, contexts)

    def close(self) -> None:
        """Stop the helper (if it still runs); it writes nothing more."""
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if proc is None:
            return
        try:
            conn.send_bytes(b"")
        except OSError:
            pass
        conn.close()
        proc.join(timeout=0.5 if self._sent else 0.0)  # a helper given no work is stopped at once
        if proc.is_alive():
            proc.terminate()
            proc.join()
