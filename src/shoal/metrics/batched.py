"""The metrics of :mod:`shoal.metrics.definitions` for many runs at once.

:func:`batched_metrics` stacks the recorded signals of runs that share their
time grid and fleet size into ``(runs, time, agents, dof)`` arrays and
evaluates every metric with whole-array numpy operations (one reduction per
metric and block of runs instead of a Python loop per run, agent and dof).
The per-run functions of :mod:`shoal.metrics.definitions` stay the
reference: for every run ``batched_metrics(results, spec)[k]`` equals
``compute_metrics(results[k], spec)`` (the same operations in the same order,
so to the bit on the platforms tested; ``tests/test_metrics_batched.py``
allows 1e-12).

Runs whose fault onset or detection time differ (drawn per run, e.g.
``faults[0].onset`` in a Monte-Carlo study) are evaluated together: the
windows ``t >= t_fault`` and ``t >= t_detect`` are per-run masks.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from shoal.math.rotation import body_to_earth
from shoal.metrics.definitions import MetricSpec, agent_detection_times, envelope_window, still_growing
from shoal.sim.result import Result

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Runs stacked per block: bounds the temporary arrays (block x time x agents x 3 doubles each).
DEFAULT_BLOCK = 32


def _time_inside_for_good(t: FloatArray, outside: BoolArray, t_ref: FloatArray, never_outside: FloatArray) -> FloatArray:
    """Stacked :func:`shoal.metrics.definitions._time_inside_for_good`.

    ``outside`` is (R, T, N, 3) on the common time grid ``t`` (T,); per run,
    ``t_ref`` (R,) is the time the result is counted from and
    ``never_outside`` (R,) the value where a column is never outside.  NaN
    where a column is still outside at the last sample.
    """
    n_t = outside.shape[1]
    hit = outside.any(axis=1)
    last = n_t - 1 - np.argmax(outside[:, ::-1], axis=1)
    after = t[np.minimum(last + 1, n_t - 1)] - t_ref[:, None, None]
    value = np.where(hit, after, never_outside[:, None, None])
    return np.where(outside[:, -1], np.nan, value)


def _masked_max(x: FloatArray, mask: BoolArray) -> FloatArray:
    """max over time of ``x`` (R, T, N, 3) where ``mask`` (R, T) holds; NaN where it never holds."""
    picked = np.where(mask[:, :, None, None], x, -np.inf).max(axis=1)
    some: BoolArray = np.asarray(mask.any(axis=1))
    return np.where(some[:, None, None], picked, np.nan)


def settling_deviation(err: FloatArray, spec: MetricSpec) -> FloatArray:
    """The deviation the settling band applies to: ``|e - e(T)|`` (``"final"``) or ``|e|``, from the signed error."""
    return np.abs(err - err[:, -1:]) if spec.settling_reference == "final" else np.abs(err)


def settling_time(t: FloatArray, dev: FloatArray, spec: MetricSpec) -> FloatArray:
    """Stacked :func:`~shoal.metrics.definitions.settling_time` (from the first sample).

    ``dev`` (R, T, N, 3) is :func:`settling_deviation` of the signed error.
    """
    env = None
    if spec.settling_reference == "envelope":
        env = dev[:, _suffix(t, envelope_window(t, spec)[0]) :].max(axis=1)
    return _settling_from(t, dev, spec, dev.max(axis=1), env)


def _settling_from(t: FloatArray, dev: FloatArray, spec: MetricSpec, peak: FloatArray, env: FloatArray | None) -> FloatArray:
    """:func:`settling_time` given ``peak`` = ``dev.max(axis=1)`` and ``env``, the max over the
    envelope window (used by ``"envelope"`` only)."""
    margin = np.maximum(spec.settling_band_relative * peak, spec.settling_band_absolute)
    band = margin if env is None or spec.settling_reference != "envelope" else margin + env
    r = dev.shape[0]
    out = _time_inside_for_good(t, dev > band[:, None], np.full(r, t[0]), np.zeros(r))
    if spec.settling_reference == "envelope":
        # 0 exactly where a column never leaves its band (else t[last + 1] - t[0] > 0): settled from the
        # start only if it is not still growing across the envelope window (definitions.settling_time)
        never = out == 0.0
        start, mid = envelope_window(t, spec)
        i_env, i_mid = _suffix(t, start), _suffix(t, mid)
        if never.any() and i_env < i_mid < t.size:
            growing = still_growing(dev[:, i_env:i_mid].max(axis=1), dev[:, i_mid:].max(axis=1), margin)
            out[never & growing] = np.nan
    return out


def steady_state_error(t: FloatArray, abs_err: FloatArray, spec: MetricSpec) -> FloatArray:
    """Stacked :func:`~shoal.metrics.definitions.steady_state_error`; ``abs_err`` is |e| (R, T, N, 3)."""
    w = t >= t[-1] - spec.steady_window - 1e-12
    ew = abs_err[:, w]
    if spec.steady_statistic == "max":
        return ew.max(axis=1)
    if spec.steady_statistic == "mean":
        return ew.mean(axis=1)
    if spec.steady_statistic == "rms":
        return np.sqrt((ew * ew).mean(axis=1))
    return abs_err[:, -1]


def max_after(t: FloatArray, x: FloatArray, t_from: FloatArray | None = None) -> FloatArray:
    """max over time of ``x`` (R, T, N, 3), per run only for ``t >= t_from[r]`` (NaN if no sample is)."""
    if t_from is None:
        return x.max(axis=1)
    return _masked_max(x, t[None, :] >= t_from[:, None])


def recovery_time(t: FloatArray, abs_err: FloatArray, spec: MetricSpec, t_fault: FloatArray, t_detect: FloatArray) -> FloatArray:
    """Stacked :func:`~shoal.metrics.definitions.recovery_time` with per-run ``t_fault`` and ``t_detect`` (R,)."""
    after_f = t[None, :] >= t_fault[:, None]
    sel = t[None, :] >= t_detect[:, None]
    defined: BoolArray = np.asarray(after_f.any(axis=1) & sel.any(axis=1))
    peak = np.where(after_f[:, :, None, None], abs_err, -np.inf).max(axis=1)
    band = np.maximum(spec.recovery_band_relative * peak, spec.recovery_band_absolute)
    if spec.settling_reference != "zero":
        t_env = np.maximum(t_detect, t[-1] - spec.settling_envelope_fraction * (t[-1] - t[0]))
        band = band + _masked_max(abs_err, t[None, :] >= t_env[:, None])
    outside = (abs_err > band[:, None]) & sel[:, :, None, None]
    out = _time_inside_for_good(t, outside, t_detect, np.zeros(t_detect.shape))
    return np.where(defined[:, None, None], out, np.nan)


def _effort(stack: Sequence[Result], spec: MetricSpec) -> FloatArray:
    """|effort| (R, T, N, 3): each run's signal written into the block once (no stacked copy first)."""
    first = stack[0]
    out = np.empty((len(stack), *first.eta.shape))
    for j, r in enumerate(stack):
        if spec.effort_signal == "tau_earth":
            np.abs(body_to_earth(r.eta[..., 2], r.tau), out=out[j])
        else:
            np.abs(r.tau if spec.effort_signal == "tau_body" else r.u, out=out[j])
    return out


def _error(stack: Sequence[Result], spec: MetricSpec) -> FloatArray:
    """The signed error (R, T, N, 3), with the operations of :meth:`Result.error` in the same order,
    each run's written into the block once (no stacked copy of ``eta`` first)."""
    first = stack[0]
    err = np.empty((len(stack), *first.eta.shape))
    if spec.error_reference == "desired":
        for j, r in enumerate(stack):
            np.subtract(r.eta, r.z1d, out=err[j])
        return err
    point = np.empty(first.eta.shape)
    prev: tuple[FloatArray, FloatArray] | None = None
    for j, r in enumerate(stack):
        if prev is None or not (np.array_equal(prev[0], r.leader) and np.array_equal(prev[1], r.sigma)):
            np.add(r.leader[:, None, :], r.sigma[None, :, :], out=point)  # shared by runs of one reference
            prev = (r.leader, r.sigma)
        np.subtract(r.eta, point, out=err[j])
    return err


def _suffix(t: FloatArray, t_min: float) -> int:
    """First index of the (ascending) grid ``t`` with ``t >= t_min``: ``x[:, i:]`` is ``x[:, t >= t_min]``."""
    return int(np.searchsorted(t, t_min, side="left"))


def _suffix_maxima(x: FloatArray, starts: Sequence[int]) -> list[FloatArray]:
    """max over time of ``x[:, i:]`` (R, T, N, 3) for every ``i`` of ``starts``, in one pass over ``x``.

    The maxima of the pieces between the sorted starts are combined with ``np.maximum``; max is exact,
    so each equals ``x[:, i:].max(axis=1)`` to the bit (NaN propagates in both).
    """
    cuts = sorted(set(starts))
    n_t = x.shape[1]
    pieces = [x[:, a:b].max(axis=1) for a, b in zip(cuts, [*cuts[1:], n_t], strict=True)]
    acc = pieces[-1]
    suffix = {cuts[-1]: acc}
    for a, piece in zip(reversed(cuts[:-1]), reversed(pieces[:-1]), strict=True):
        acc = np.maximum(piece, acc)
        suffix[a] = acc
    return [suffix[i] for i in starts]


def _block_metrics(stack: Sequence[Result], spec: MetricSpec) -> list[dict[str, FloatArray]]:
    """Metrics of runs on one time grid with the same fleet size and fault flags."""
    t = stack[0].t
    err = _error(stack, spec)
    final_dev = settling_deviation(err, spec) if spec.settling_reference == "final" else None
    abs_err = np.abs(err, out=err)
    i_env = _suffix(t, envelope_window(t, spec)[0])
    i_win = _suffix(t, t[-1] - spec.steady_window - 1e-12)
    if final_dev is None and i_win < t.size:
        # settling band, envelope, steady-state max and max error from one pass over |e| (all exact maxima)
        peak, env, steady = _suffix_maxima(abs_err, [0, i_env, i_win])
        settling = _settling_from(t, abs_err, spec, peak, env)
        steady_err = steady if spec.steady_statistic == "max" else steady_state_error(t, abs_err, spec)
        max_err = peak
    else:
        settling = settling_time(t, abs_err if final_dev is None else final_dev, spec)
        steady_err = steady_state_error(t, abs_err, spec)
        max_err = max_after(t, abs_err)
    del final_dev
    u = _effort(stack, spec)
    out: dict[str, FloatArray] = {
        "settling_time": settling,
        "steady_state_error": steady_err,
        "max_error": max_err,
        "max_abs_control_effort": max_after(t, u),
    }
    if stack[0].metadata.get("t_fault") is not None:
        tf = np.array([float(r.metadata["t_fault"]) for r in stack])
        out["max_error_after_fault"] = max_after(t, abs_err, tf)
        if stack[0].metadata.get("t_detect") is not None and stack[0].metadata.get("t_detect_agents") is not None:
            n = abs_err.shape[2]
            tda = np.stack([agent_detection_times(r.metadata, n) for r in stack])  # type: ignore[misc]
            rt = np.full(abs_err.shape[:1] + abs_err.shape[2:], np.nan)
            for i in range(n):
                rt[:, i : i + 1] = recovery_time(t, abs_err[:, :, i : i + 1], spec, tf, tda[:, i])
            out["recovery_time"] = rt
        elif stack[0].metadata.get("t_detect") is not None:
            td = np.array([float(r.metadata["t_detect"]) for r in stack])
            out["recovery_time"] = recovery_time(t, abs_err, spec, tf, td)
        else:
            out["recovery_time"] = np.full(abs_err.shape[:1] + abs_err.shape[2:], np.nan)
        out["max_abs_control_effort_after_fault"] = max_after(t, u, tf)
    return [{k: np.ascontiguousarray(v[j]) for k, v in out.items()} for j in range(len(stack))]


def _group_key(r: Result) -> tuple[int, int, bytes, bool, bool, bool]:
    has_fault = r.metadata.get("t_fault") is not None
    detect = has_fault and r.metadata.get("t_detect") is not None
    per_agent = detect and r.metadata.get("t_detect_agents") is not None
    return (r.t.shape[0], r.n_agents, r.t.tobytes(), has_fault, detect, per_agent)


def batched_metrics(
    results: Sequence[Result], spec: MetricSpec, block: int = DEFAULT_BLOCK, threads: int = 1
) -> list[dict[str, FloatArray]]:
    """:func:`~shoal.metrics.definitions.compute_metrics` of every result, evaluated on stacked arrays.

    Parameters
    ----------
    results
        Any runs (their status is not looked at: a diverged run's metrics are
        those of its recorded samples, as for ``compute_metrics``).  Runs are
        stacked per time grid, fleet size and fault flags.
    spec
        How the metrics are computed, the same for every run.
    block
        At most this many runs are stacked at once (memory: about six arrays
        of ``block x time x agents x 3`` doubles per thread).
    threads
        Blocks evaluated at once in a thread pool (numpy releases the GIL in
        its array loops); the numbers do not depend on it.

    Returns
    -------
    list of dict
        ``out[k]`` is ``compute_metrics(results[k], spec)``: each metric (N, 3),
        in the same order of keys.

    Examples
    --------
    >>> from shoal.metrics.definitions import compute_metrics
    >>> import numpy as np
    >>> t = np.linspace(0.0, 20.0, 201)
    >>> e = np.exp(-t)[:, None, None] * np.ones((1, 2, 3))
    >>> z = np.zeros_like(e)
    >>> r = Result("demo", t, e, z, z, z, z, z, z, np.zeros((201, 3)), np.zeros((2, 3)))
    >>> spec = MetricSpec()
    >>> all(np.array_equal(batched_metrics([r], spec)[0][m], v, equal_nan=True) for m, v in compute_metrics(r, spec).items())
    True
    """
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    out: list[dict[str, FloatArray] | None] = [None] * len(results)
    groups: dict[tuple[int, int, bytes, bool, bool, bool], list[int]] = {}
    for k, r in enumerate(results):
        if r.t.shape[0] == 0:
            raise ValueError(f"result {k} has no recorded samples; its metrics are undefined")
        groups.setdefault(_group_key(r), []).append(k)
    parts = [idx[s : s + block] for idx in groups.values() for s in range(0, len(idx), block)]

    def one(part: list[int]) -> None:
        for k, m in zip(part, _block_metrics([results[j] for j in part], spec), strict=True):
            out[k] = m

    if threads > 1 and len(parts) > 1:
        with ThreadPoolExecutor(max_workers=min(threads, len(parts))) as pool:
            list(pool.map(one, parts))
    else:
        for part in parts:
            one(part)
    return [m for m in out if m is not None]


def team_rms_stacked(values: FloatArray) -> FloatArray:
    """:func:`~shoal.metrics.definitions.team_rms` over agents of stacked values (..., N, 3) -> (..., 3)."""
    v = np.asarray(values, dtype=float)
    sq = v * v
    count = np.sum(np.isfinite(sq), axis=-2)
    total = np.nansum(sq, axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.where(count > 0, total / np.maximum(count, 1), np.nan))
