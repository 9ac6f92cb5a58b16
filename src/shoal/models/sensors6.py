"""A 6-DOF vehicle's sensors, sensor faults and sensor FDI test as pure functions of plain numbers, for every engine.

What :mod:`shoal.sensing.sensors6` (:func:`~shoal.sensing.sensors6.sense6`), :mod:`shoal.sensing.faults6`
(:func:`~shoal.sensing.faults6.apply_faults6`) and :mod:`shoal.sensing.sensor_fdi6`
(:func:`~shoal.sensing.sensor_fdi6.fdi6_step`) compute, written once: the numpy path calls these functions in plain
Python (on tuples and numpy arrays, one component at a time, as it always did), and the compiled path-following
engine calls the same source compiled by numba (:mod:`shoal.sim.engines.remus_navigation`).  The checked,
user-facing parameters stay in :mod:`shoal.sensing`; here they are numbers:

* the suite as one row (:data:`N_SUITE` numbers at the ``S_*`` offsets, :attr:`SensorSuite6.numbers`);
* the sensors' state as five numbers (the true heading bias, the three gyro biases, the DVL's lock as 1.0 / 0.0);
* a sensor fault as one row of the fault table (the ``F6_*`` columns) and its sensor's slots as one row of
  :func:`fault_slots`'s table;
* a sensor FDI as its window sums, counts and innovation sums per sensor (:class:`~shoal.sensing.sensor_fdi6.Fdi6State`'s
  arrays).

The draws of a step are the keyed normal and uniform rows of :func:`shoal.sensing.sensors6.draw6` (the ``N6_*`` and
``U6_*`` columns); the measurement vector has the ``M6_*`` slots.
"""

from __future__ import annotations

import math
from typing import Any

from shoal.models.navigation import wrap
from shoal.models.sensors import K_DROPOUT, K_STUCK, fault_active, faulted

#: Normal draws of one step (columns of :attr:`shoal.sensing.sensors6.Draws6.normal`).
(N6_DEPTH, N6_ROLL, N6_PITCH, N6_YAW, N6_YAW_BIAS, N6_P, N6_Q, N6_R, N6_BP, N6_BQ, N6_BR,
 N6_DVL_U, N6_DVL_V, N6_DVL_W, N6_FIX_X, N6_FIX_Y, N6_OUT_X, N6_OUT_Y, N6_RANGE) = range(19)  # fmt: skip
N6_NORMAL = 19
#: Uniform draws of one step (columns of :attr:`shoal.sensing.sensors6.Draws6.uniform`).
U6_FIX_DROPOUT, U6_FIX_OUTLIER, U6_LOCK, U6_RANGE_DROPOUT = range(4)
N6_UNIFORM = 4

#: Slots of the measurement vector: depth, roll, pitch, yaw, gyro p q r, DVL u v w, fix x y, range, and the flags
#: (1.0 / 0.0) of each sensor's arrival.
(M6_Z, M6_ROLL, M6_PITCH, M6_YAW, M6_P, M6_Q, M6_R, M6_U, M6_V, M6_W, M6_X, M6_Y, M6_RANGE,
 M6_Z_OK, M6_ATT_OK, M6_RATE_OK, M6_VEL_OK, M6_FIX_OK, M6_RANGE_OK) = range(19)  # fmt: skip
N6_SLOTS = 19
#: The white-noise draw of each value slot (for outlier bursts of sensor faults), -1 for flags.
SLOT_NOISE = (N6_DEPTH, N6_ROLL, N6_PITCH, N6_YAW, N6_P, N6_Q, N6_R, N6_DVL_U, N6_DVL_V, N6_DVL_W, N6_FIX_X,
              N6_FIX_Y, N6_RANGE, -1, -1, -1, -1, -1, -1)  # fmt: skip

#: Offsets in the suite's row: the depth sensor's offset and noise; the AHRS' roll-pitch, heading and gyro noise and
#: its two bias walks; the DVL's noise, lock-loss rate and mean loss duration; the fixes' period (steps), dropout and
#: outlier probabilities, noise and outlier noise; the ranges' switch (1.0: a beacon), period, dropout, noise and the
#: beacon's position.
(S_DEPTH_BIAS, S_DEPTH_SIGMA, S_ROLL_PITCH_SIGMA, S_HEADING_SIGMA, S_RATE_SIGMA, S_RATE_WALK, S_HEADING_WALK,
 S_DVL_SIGMA, S_DVL_LOSS_RATE, S_DVL_LOSS_DURATION, S_FIX_PERIOD, S_FIX_DROPOUT, S_FIX_OUTLIER, S_FIX_SIGMA,
 S_FIX_OUTLIER_SIGMA, S_RANGE, S_RANGE_PERIOD, S_RANGE_DROPOUT, S_RANGE_SIGMA, S_BEACON_X, S_BEACON_Y,
 S_BEACON_Z) = range(22)  # fmt: skip
N_SUITE = 22

#: Columns of the fault table: agent (0-based), sensor (a row of :func:`fault_slots`'s table), kind, onset, end,
#: magnitude, the held values of a stuck sensor (3) and whether they are set.
F6_AGENT, F6_SENSOR, F6_KIND, F6_ONSET, F6_END, F6_MAG, F6_HELD, F6_HAS = 0, 1, 2, 3, 4, 5, 6, 9
N6_FAULT_COLUMNS = 10
#: Columns of a sensor's row in the slots table: how many value slots, the slots (3, -1 where fewer), its arrival flag.
SL_COUNT, SL_SLOT, SL_OK = 0, 1, 4
N_SLOT_COLUMNS = 5


def measure(sp: Any, st: Any, eta: Any, nu: Any, k: Any, dt: Any, n: Any, u: Any, m: Any) -> None:
    """The fault-free measurement of step ``k`` into ``m`` (:data:`N6_SLOTS`, zeros on entry) from the truth ``eta``,
    ``nu`` and the step's draws ``n`` (19), ``u`` (4), with the sensors' state ``st`` (5), which then advances by one
    step (the biases' walks, the DVL's lock) in place."""
    m[M6_Z] = eta[2] + sp[S_DEPTH_BIAS] + sp[S_DEPTH_SIGMA] * n[N6_DEPTH]
    m[M6_ROLL] = eta[3] + sp[S_ROLL_PITCH_SIGMA] * n[N6_ROLL]
    m[M6_PITCH] = eta[4] + sp[S_ROLL_PITCH_SIGMA] * n[N6_PITCH]
    m[M6_YAW] = wrap(eta[5] + st[0] + sp[S_HEADING_SIGMA] * n[N6_YAW])
    for i in range(3):
        m[M6_P + i] = nu[3 + i] + st[1 + i] + sp[S_RATE_SIGMA] * n[N6_P + i]
        m[M6_U + i] = nu[i] + sp[S_DVL_SIGMA] * n[N6_DVL_U + i]
    m[M6_Z_OK] = m[M6_ATT_OK] = m[M6_RATE_OK] = 1.0
    lock = st[4] != 0.0
    m[M6_VEL_OK] = 1.0 if lock else 0.0
    if k % sp[S_FIX_PERIOD] == 0 and u[U6_FIX_DROPOUT] >= sp[S_FIX_DROPOUT]:
        outlier = 1.0 if u[U6_FIX_OUTLIER] < sp[S_FIX_OUTLIER] else 0.0
        m[M6_X] = eta[0] + sp[S_FIX_SIGMA] * n[N6_FIX_X] + outlier * sp[S_FIX_OUTLIER_SIGMA] * n[N6_OUT_X]
        m[M6_Y] = eta[1] + sp[S_FIX_SIGMA] * n[N6_FIX_Y] + outlier * sp[S_FIX_OUTLIER_SIGMA] * n[N6_OUT_Y]
        m[M6_FIX_OK] = 1.0
    if sp[S_RANGE] != 0.0 and k % sp[S_RANGE_PERIOD] == 0 and u[U6_RANGE_DROPOUT] >= sp[S_RANGE_DROPOUT]:
        d2 = (eta[0] - sp[S_BEACON_X]) ** 2 + (eta[1] - sp[S_BEACON_Y]) ** 2 + (eta[2] - sp[S_BEACON_Z]) ** 2
        m[M6_RANGE] = math.sqrt(d2) + sp[S_RANGE_SIGMA] * n[N6_RANGE]
        m[M6_RANGE_OK] = 1.0
    lock = (u[U6_LOCK] >= sp[S_DVL_LOSS_RATE] * dt) if lock else (u[U6_LOCK] < dt / sp[S_DVL_LOSS_DURATION])
    sq = math.sqrt(dt)
    walk_g = sp[S_RATE_WALK] * sq
    for i in range(3):
        st[1 + i] = st[1 + i] + walk_g * n[N6_BP + i]
    st[0] = st[0] + sp[S_HEADING_WALK] * sq * n[N6_YAW_BIAS]
    st[4] = 1.0 if lock else 0.0


def apply_faults(table: Any, slots: Any, agent: Any, t: Any, m: Any, n: Any) -> None:
    """Apply the rows of the fault ``table`` of vehicle ``agent`` (0-based) at time ``t`` to the measurement ``m`` in
    place (:func:`shoal.sensing.faults6.apply_faults6`); ``slots``: each sensor's row (:data:`N_SLOT_COLUMNS`), ``n``:
    the step's normal draws (an outlier burst's noise).  Before its onset a stuck fault records the sensor's last
    reading that arrived (in its row)."""
    for f in range(table.shape[0]):
        row = table[f]
        if row[F6_AGENT] != agent:
            continue
        sl = slots[int(row[F6_SENSOR])]
        count, ok = int(sl[SL_COUNT]), int(sl[SL_OK])
        kind = row[F6_KIND]
        if not fault_active(t, row[F6_ONSET], row[F6_END]):
            if kind == K_STUCK and t < row[F6_ONSET] and m[ok] != 0.0:
                for c in range(count):
                    row[F6_HELD + c] = m[int(sl[SL_SLOT + c])]
                row[F6_HAS] = 1.0
            continue
        if kind == K_DROPOUT:
            m[ok] = 0.0
            continue
        if kind == K_STUCK and row[F6_HAS] == 0.0:
            for c in range(count):
                row[F6_HELD + c] = m[int(sl[SL_SLOT + c])]
            row[F6_HAS] = 1.0
        elapsed = t - row[F6_ONSET]
        yaw = False
        for c in range(count):
            slot = int(sl[SL_SLOT + c])
            m[slot] = faulted(m[slot], kind, elapsed, row[F6_MAG], row[F6_HELD + c], n[SLOT_NOISE[slot]])
            yaw = yaw or slot == M6_YAW
        if yaw:
            m[M6_YAW] = wrap(m[M6_YAW])


def fdi_window(
    nis_sum: Any, count: Any, y_sum: Any, fired_at: Any, estimate: Any, window_start: Any, samples: Any, threshold: Any,
    t: Any, used: Any, nis: Any, inno: Any, fired: Any,
) -> Any:  # fmt: skip
    """Add this step's used measurements (``used``, ``nis``, ``inno`` (6, 3) per sensor of the filter) to their window
    tests in place (:func:`shoal.sensing.sensor_fdi6.fdi6_step`, from its warm-up on); ``fired`` (6) marks the
    sensors whose test fired at ``t``; returns how many fired."""
    out = 0
    for s in range(nis_sum.shape[0]):
        fired[s] = False
        if not used[s] or not math.isnan(fired_at[s]):
            continue
        if count[s] == 0.0:
            window_start[s] = t
        nis_sum[s] += nis[s]
        count[s] += 1.0
        for c in range(3):
            y_sum[s, c] += inno[s, c]
        if count[s] < samples[s]:
            continue
        if nis_sum[s] > threshold[s]:
            fired_at[s] = t
            for c in range(3):
                estimate[s, c] = y_sum[s, c] / count[s]
            fired[s] = True
            out += 1
        nis_sum[s] = count[s] = 0.0
        for c in range(3):
            y_sum[s, c] = 0.0
    return out
