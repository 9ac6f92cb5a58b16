"""Stepped runs on the SIMD kernel: its lane-layout state kept between calls, a window of steps per call.

:func:`prepare` lays out a group of problems the SIMD kernel runs (one structure,
:func:`shoal.sim.engines.simd_driver._group_key`) as :func:`~shoal.sim.engines.simd_driver.simulate_many`
does, and keeps the kernel's state ``S`` (rows of :data:`~shoal.sim.engines.simd.LW` lanes, per chunk)
and which lanes are alive in a :class:`SimdSteps`, plain arrays that copy and pickle.  :func:`window`
advances steps ``k_first .. k_last - 1`` of every problem of the group in one kernel call
(:func:`shoal.sim.engines.simd._k_window`, the same chunk kernel as whole runs), with a body-frame
thrust added to the controllers' command (``tau_residual``, at every Runge-Kutta stage, as the scalar
kernel adds it) or none, and returns the signals at the window's last step, per problem.

A run stepped in any number of windows gives the numbers of one whole SIMD run, to the bit (the
kernel's recording pass at a window's end computes what the first stage of the next step computes
again); against the scalar and numpy engines they agree as the SIMD engine does (about 1e-12).
A problem that diverges stops (its lanes continue on zeros, as in a whole run): its state is then
not kept, and its signals at the divergence are NaN.

A networked group keeps its packet network's lane arrays (:class:`~shoal.sim.engines.simd_network.LaneNetwork`:
the rings, holds, schedules and statistics) in the :class:`SimdSteps` too, advanced in place by every
window like ``S``: the network evaluated again at a window's end (the recording pass) commits nothing
new (the step time is the one it committed) and sends nothing, so a stepped networked run is the whole
run to the bit as well.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models.fossen3 import DOF
from shoal.sim.engines import scalar_steps
from shoal.sim.engines.kernel_tables import CTRL_CONSENSUS
from shoal.sim.engines.layout import COL_XC
from shoal.sim.engines.simd import _SIG, _W, _X, _XI, _XN, LW, NPAR, NS, build_window
from shoal.sim.engines.simd_driver import (
    KERNEL_LOCK,
    SIGNALS,
    GroupKey,
    _group_key,
    _group_leader,
    _group_tables,
    _Layout,
    _threads,
    group_fields,
    group_layout,
    no_network,
)
from shoal.sim.engines.simd_network import LaneNetwork
from shoal.sim.integrators import ExplicitRK
from shoal.sim.problem import FleetProblem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["MIN_AGENT_STEPS_PER_THREAD", "SimdSteps", "StepKey", "Window", "groups", "prepare", "state", "window"]

#: A window is shared among threads only where each gets at least this many agent-steps (the SIMD
#: kernel does ~25 M agent-steps/s per core; handing a chunk range to a pool thread costs ~20-50 us).
MIN_AGENT_STEPS_PER_THREAD = 4_000
#: A stepped group: the kernel's group key and the divergence threshold its problems share.
StepKey = tuple[GroupKey, float]


@dataclass
class SimdSteps:
    """The SIMD kernel's stepped state of one group of problems (plain data: copies and pickles).

    ``key`` the group's structure, ``lay`` its layout (a faulty group's fault array ``lay.F`` holds the
    lock-in-place values, captured in place by :func:`window`); ``S`` (chunks, rows x NS x LW) the kernel
    state and ``alive`` (chunks, rows x LW) its live lanes, both advanced in place by :func:`window`;
    ``lead`` the step times, step, stage nodes, reference slots and leader samples of
    :func:`~shoal.sim.engines.simd_driver._group_leader`; ``src_b``, ``src_i`` (chunks, rows, LW) the
    problem (in group order, -1 none) and agent every lane holds (shadows included); ``at`` (3, B, N)
    the chunk, row and lane of every problem's agents; ``net`` a networked group's packet network
    (advanced in place by :func:`window`), None without one.
    """

    key: GroupKey
    n_steps: int
    threshold: float
    lay: _Layout
    lead: tuple[Any, ...]
    nx: int
    S: FloatArray
    alive: IntArray
    src_b: IntArray
    src_i: IntArray
    at: IntArray
    bases: dict[int, IntArray]
    net: LaneNetwork | None = None
    #: ``(dst, src)`` of :func:`_residual_index`, made by the first window with a thrust from outside
    res_index: IntArray | None = None


@dataclass(frozen=True)
class Window:
    """What one :func:`window` gives: the signals of every problem at its last step (:data:`SIGNALS` and
    ``t``, ``leader``) and where each diverged in it (``k_div`` (B,), -1 not)."""

    t: FloatArray
    signals: dict[str, FloatArray]
    leader: FloatArray
    k_div: IntArray


def groups(problems: Sequence[FleetProblem], idx: Sequence[int], integ: ExplicitRK) -> dict[StepKey, list[int]]:
    """The problems ``idx`` of ``problems`` (supported by the SIMD kernel) by group: one kernel call each."""
    out: dict[StepKey, list[int]] = {}
    memo: dict[Any, Any] = {}
    for k in idx:
        p = problems[k]
        n_steps = round((p.t_final - p.t0) / integ.dt)
        key = (_group_key(p, n_steps, memo, float(integ.dt)), float(p.divergence_threshold))
        out.setdefault(key, []).append(k)
    return out


def prepare(problems: Sequence[FleetProblem], idx: list[int], integ: ExplicitRK, key: StepKey) -> SimdSteps | None:
    """The stepped state of the problems ``idx`` of one group (``key`` from :func:`groups`) at their start
    time, laid out as :func:`~shoal.sim.engines.simd_driver.simulate_many` lays them out; None if a
    controller's initial state does not fit the kernel."""
    gkey, threshold = key[0], float(key[1])
    n, n_steps, t0, ctrl = gkey.n, gkey.n_steps, gkey.t0, gkey.ctrl
    times, h, cmap, rix, leaders = _group_leader(problems, idx, integ, t0, n_steps)
    n_xc = DOF if ctrl == CTRL_CONSENSUS else 0
    nx = COL_XC + n_xc
    memo: dict[Any, Any] = {}
    tables = _group_tables(problems, idx, n, n_xc, leaders[3], leaders[4], rix, memo)
    if tables is None:
        return None
    lay, net = group_layout(problems, idx, gkey, tables, rix, nx, integ, times, memo)
    src_b, src_i = _lane_sources(lay, n)
    at = _agent_places(lay, n)
    S = _initial_state(lay, nx, ctrl == CTRL_CONSENSUS)
    alive = np.ones((lay.n_chunks, max(lay.rows) * LW), dtype=np.int64)
    return SimdSteps(gkey, n_steps, threshold, lay, (times, h, cmap, rix, *leaders), nx, S, alive, src_b, src_i, at, {},
                     net)  # fmt: skip


def _lane_sources(lay: _Layout, n: int) -> tuple[IntArray, IntArray]:
    """(problem in group order, agent) that every lane of every chunk holds, -1 for rows past a chunk's."""
    nc, R = lay.n_chunks, max(lay.rows)
    src_b = np.full((nc, R, LW), -1, dtype=np.int64)
    src_i = np.zeros((nc, R, LW), dtype=np.int64)
    for c, g in enumerate(lay.groups):
        if lay.mode == "lanes":
            src_b[c, :n] = [g[min(b, len(g) - 1)] for b in range(LW)]
            src_i[c, :n] = np.arange(n)[:, None]
            continue
        rp = lay.rows[c] // len(g)
        agent = np.minimum(np.arange(rp * LW), n - 1).reshape(rp, LW)
        for j, b in enumerate(g):
            src_b[c, j * rp : (j + 1) * rp] = b
            src_i[c, j * rp : (j + 1) * rp] = agent
    return src_b, src_i


def _agent_places(lay: _Layout, n: int) -> IntArray:
    """(3, B, N): the chunk, row and lane of agent i of problem b (group order), no shadows."""
    B = len(lay.where)
    out = np.zeros((3, B, n), dtype=np.int64)
    agents = np.arange(n)
    for b, (c, r0, lane) in enumerate(lay.where):
        out[0, b] = c
        if lay.mode == "lanes":
            out[1, b], out[2, b] = agents, lane
        else:
            out[1, b], out[2, b] = r0 + agents // LW, agents % LW
    return out


def _initial_state(lay: _Layout, nx: int, consensus: bool) -> FloatArray:
    """The kernel state at the start: every chunk's X, stage input and accumulator its initial state,
    what the neighbours see w = z1 - sigma (consensus), every other field 0 (as ``_k_many`` starts; a
    faulty group's held values are in its fault array ``lay.F``, which the windows update)."""
    nc, R = lay.n_chunks, max(lay.rows)
    S = np.zeros((nc, R * NS * LW))
    for c in range(nc):
        r = int(lay.nrows[c])
        s3 = S[c, : r * NS * LW].reshape(r, NS, LW)
        x0 = lay.X0[c, : r * nx * LW].reshape(r, nx, LW)
        for f in (_X, _XI, _XN):
            s3[:, f : f + nx] = x0
        if consensus:
            par = lay.PAR[c, : r * NPAR * LW].reshape(r, NPAR, LW)
            s3[:, _W : _W + DOF] = s3[:, _XI + COL_XC : _XI + COL_XC + DOF] - par[:, _SIG : _SIG + DOF]
    return S


def state(run: SimdSteps) -> FloatArray:
    """The closed-loop state of every problem (B, N, nx) (zeros for one that diverged)."""
    nc = run.lay.n_chunks
    s4 = run.S.reshape(nc, -1, NS, LW)
    c, r, lane = (run.at[j][:, :, None] for j in range(3))
    return np.asarray(s4[c, r, _X + np.arange(run.nx)[None, None, :], lane])


def _residual(run: SimdSteps, res: FloatArray) -> FloatArray:
    """The residual (B, N, DOF) in the kernel's lane layout (chunks, rows x DOF x LW), shadows included: one gather
    through the lanes' indices (:func:`_residual_index`, kept in ``run.res_index``)."""
    nc, R = run.src_b.shape[0], run.src_b.shape[1]
    if run.res_index is None:
        run.res_index = _residual_index(run, int(res.shape[1]))
    dst, src = run.res_index[0], run.res_index[1]
    out = np.zeros(nc * R * DOF * LW)
    out[dst] = np.ascontiguousarray(res, dtype=float).reshape(-1)[src]
    return out.reshape(nc, R * DOF * LW)


def _residual_index(run: SimdSteps, n: int) -> IntArray:
    """``(dst, src)`` (2, M): the flat lane-layout position of every (lane, DOF) that holds an agent, and the flat
    position in a (B, N, DOF) residual of what it holds."""
    nc, R = run.src_b.shape[0], run.src_b.shape[1]
    c, r, lane = np.nonzero(run.src_b >= 0)
    m = np.arange(DOF)
    dst = (((c * R + r) * DOF)[:, None] + m[None, :]) * LW + lane[:, None]
    src = ((run.src_b[c, r, lane] * n + run.src_i[c, r, lane]) * DOF)[:, None] + m[None, :]
    assert dst.size == 0 or int(dst.max()) < nc * R * DOF * LW
    return np.stack([dst.reshape(-1), src.reshape(-1)]).astype(np.int64)


def _bases(run: SimdSteps, block: int) -> IntArray:
    """The record offsets of every lane for records of ``block`` numbers per problem (memoised by size)."""
    if block not in run.bases:
        run.bases[block] = run.lay.record_bases(block)
    return run.bases[block]


def window(run: SimdSteps, k_first: int, k_last: int, res: FloatArray | None, mode: int = 2) -> Window:
    """Steps ``k_first .. k_last - 1`` (``k_first = -1``, ``k_last = 0``: the initial record only) of every
    live problem of ``run`` with the body thrust ``res`` (B, N, DOF) from outside (None: none): ``mode``
    2 adds it to the controllers' command (``tau_residual``), 1 replaces their command (``tau``); the
    signals at ``k_last`` (NaN for a problem that diverged in the window)."""
    kernel = build_window()
    lay = run.lay
    times, h, cmap, rix, P, V, A, LP, LV, LA = run.lead
    n, ctrl, second, vec, same, faulty = run.key.n, run.key.ctrl, run.key.second, run.key.vec, run.key.same, run.key.faulty
    B, nc, R = len(lay.where), lay.n_chunks, max(lay.rows)
    n_rec = max(1, k_last - k_first)
    rsig = group_fields(np.arange(len(SIGNALS), dtype=np.int64), faulty)
    nsig = len(rsig)
    block = nsig * n_rec * n * DOF
    REC = np.empty((B + 1) * block)
    RT = np.empty((nc, n_rec))
    out_rec = np.zeros((nc, R * LW), dtype=np.int64)
    out_div = np.full((nc, R * LW), -1, dtype=np.int64)
    RES = np.zeros((nc, 1)) if res is None else _residual(run, res)
    has_res = 0 if res is None else (1 if mode == 2 else 2)
    qs, qc = (run.net.shared, run.net.per_chunk) if run.net is not None else no_network()
    has_net = int(run.net is not None)
    args = (run.S, run.alive, int(k_first), int(k_last), RES, has_res, lay.nrows, lay.pid, lay.lrow, lay.rix, lay.n_lr,
            lay.ptr, lay.nbr, lay.lapv, lay.eptr, lay.erow, lay.elane, lay.ewt, cmap, P, V, A, LP, LV, LA, times, h,
            run.threshold, int(ctrl), int(second), int(vec), int(same), lay.PAR, run.nx, REC, RT, _bases(run, block),
            rsig, n_rec * n * DOF, n * DOF, out_rec, out_div, LW, lay.F, int(faulty), qs, qc, has_net, lay.CUS, lay.cix,
            lay.has_cur)  # fmt: skip
    work = int(run.alive.sum()) * max(1, k_last - k_first)
    with KERNEL_LOCK:
        _run(kernel, nc, work, args)
    recs = REC[: B * block].reshape(B, nsig, n_rec, n, DOF)[:, :, n_rec - 1]
    signals = {SIGNALS[int(f)]: np.array(recs[:, j]) for j, f in enumerate(rsig)}
    if "tau_applied" not in signals:  # a healthy group delivers what it commands
        signals["tau_applied"] = signals["tau"].copy()
    c0, q0 = run.at[0][:, 0], run.at[1][:, 0] * LW + run.at[2][:, 0]
    k_div = out_div[c0, q0]
    gone = k_div >= 0
    for arr in signals.values():
        arr[gone] = np.nan
    kk = max(k_last, 0)
    t = np.full(B, times[kk])
    leader = np.array(LP[rix, kk])
    return Window(t, signals, leader, np.asarray(k_div))


def _run(kernel: Any, n_chunks: int, work: int, args: tuple[Any, ...]) -> None:
    """The kernel on chunks ``0 .. n_chunks - 1``, in contiguous ranges shared among numba's threads (the
    process's persistent pool of :mod:`~shoal.sim.engines.scalar_steps`) where each gets enough work:
    one kernel call per thread (a call's unboxing costs ~30 us; a chunk's numbers do not depend on it)."""
    nt = max(1, min(_threads(), n_chunks, work // MIN_AGENT_STEPS_PER_THREAD))
    if nt == 1:
        kernel(0, n_chunks, *args)
        return
    cuts = np.linspace(0, n_chunks, nt + 1).round().astype(int)
    pool = scalar_steps._WORKERS.get().pool(nt - 1)
    others = [pool.submit(kernel, int(cuts[j]), int(cuts[j + 1]), *args) for j in range(1, nt)]
    kernel(0, int(cuts[1]), *args)
    for f in others:
        f.result()
