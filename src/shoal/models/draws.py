"""The seeded draws of a run, made up front on plain numbers: the current's, the sensors' and the network's.

Every stream is a function of the scenario's seed and a fixed spawn key, never a global
generator, so both engines (and any chunking of a run) read the same numbers:

* the Gauss-Markov current (Fossen 2011, eq. 10.9; :mod:`shoal.environment.currents`):
  ``SeedSequence(seed, spawn_key=(STREAM_CURRENT,))`` and the saturated exact-discretisation
  step, sampled on the step grid (:func:`gauss_markov_series`);
* the sensors (:mod:`shoal.sensing.sensors`): counter-based SplitMix64 hashes of
  (seed, :data:`STREAM_SENSING`, agent and column, step), as the network's: every draw is keyed
  by the event it belongs to (which sensor's which draw, which vehicle, which step), so a
  longer run repeats a shorter one over their common time and a vehicle's draws do not
  depend on the size of the fleet (:func:`sensor_noise`, :func:`sensor_key`); the 6-DOF sensors
  (:mod:`shoal.sensing.sensors6`) hash the same way on :data:`STREAM_SENSING6`
  (:func:`keyed_uniform`, :func:`keyed_normal`);
* the network (:mod:`shoal.network.draws`): counter-based SplitMix64 hashes of
  (seed, stream, link, packet); :func:`link_prefix` hashes the first three, the last round is
  :func:`shoal.models.link.unit_draw` (in the kernels' own 64-bit arithmetic).

The domain modules re-export these names; the compiled engines call them on the values of
the blocks' kernel records.  Numpy functions on whole tables, not inlined into kernels.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from shoal.models.link import SPLITMIX_GAMMA, splitmix_mix, splitmix_next, unit_draw

FloatArray = NDArray[np.float64]
U64 = NDArray[np.uint64]

#: Spawn key of the current's stream of draws.
STREAM_CURRENT = 11
#: Spawn key of the sensors' streams.
STREAM_SENSING = 12
#: Spawn key of the 6-DOF sensors' streams (:mod:`shoal.sensing.sensors6`).
STREAM_SENSING6 = 13

#: Columns of the sensors' standard normal draws (n_steps, N, N_NORMAL): fix, outlier, compass, its bias walk,
#: gyro, DVL, the gyro bias' walk.
N_POS_X, N_POS_Y, N_OUT_X, N_OUT_Y, N_HEADING, N_BIAS, N_RATE, N_DVL_U, N_DVL_V, N_RATE_BIAS = range(10)
N_NORMAL = 10
#: Columns of the sensors' uniform draws (n_steps, N, 3).
U_DROPOUT, U_OUTLIER, U_LOCK = range(3)

#: Independent streams of the network's draws.
STREAM_LOSS = 1
STREAM_JITTER = 2
STREAM_BURST = 3
#: Keyed stream of the 3-D Gauss-Markov current of the 6-DOF vehicles (:mod:`shoal.models.current3d`).
STREAM_CURRENT_3D = 14


# ---------------------------------------------------------------- the current
def gauss_markov_noise(seed: int, n_steps: int) -> FloatArray:
    """Seeded standard normal draws ``(n_steps, 2)`` of the Gauss-Markov current (``n_steps >= 0``)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(STREAM_CURRENT,))))
    return rng.standard_normal((n_steps, 2))


def gauss_markov_series(
    mean: FloatArray, sigma: FloatArray, mu: FloatArray, lower: FloatArray, upper: FloatArray,
    seed: int, dt: float, n_steps: int,
) -> FloatArray:  # fmt: skip
    """The saturated Gauss-Markov process run ``n_steps`` steps of ``dt`` from its means: (n_steps + 1, 2).

    ``mean``, ``sigma``, ``mu``, ``lower``, ``upper``: (2,) for (speed, direction), as
    :meth:`~shoal.environment.currents.GaussMarkovParams.as_arrays` gives them; column 0 the
    speed, 1 the direction.  The step ``x' = clip(m + a (x - m) + s n, lower, upper)`` with
    ``a = exp(-mu dt)`` and ``s = sigma sqrt(1 - a^2)`` (``sigma sqrt(dt)`` for ``mu = 0``), on
    Python floats with its constants computed once (the arithmetic of
    :func:`~shoal.environment.currents.gauss_markov_step`, in the same order).
    """
    noise = gauss_markov_noise(seed, n_steps)
    out = np.empty((n_steps + 1, 2))
    out[0] = mean
    a = np.exp(-mu * dt)
    spread = np.where(mu > 0.0, sigma * np.sqrt(np.maximum(0.0, 1.0 - a * a)), sigma * np.sqrt(dt))
    for j in range(2):
        m, aj, sj, lo, hi = float(mean[j]), float(a[j]), float(spread[j]), float(lower[j]), float(upper[j])
        x = float(out[0, j])
        col = out[:, j]
        nz = noise[:, j].tolist()
        for k in range(n_steps):
            x = min(max(m + aj * (x - m) + sj * nz[k], lo), hi)
            col[k + 1] = x
    return out


def gauss_markov_series_many(
    mean: FloatArray, sigma: FloatArray, mu: FloatArray, lower: FloatArray, upper: FloatArray,
    seeds: Sequence[int], dt: float, n_steps: int,
) -> FloatArray:  # fmt: skip
    """:func:`gauss_markov_series` of ``B`` processes at once: ``mean`` .. ``upper`` (B, 2), one seed each; (B, n_steps + 1, 2).

    The same numbers to the bit: the step's arithmetic in the same order, elementwise over the B
    processes and the two components (one numpy pass per step instead of one Python loop per
    process: a batch's series in the time of a few).
    """
    mean, sigma, mu = (np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in (mean, sigma, mu))
    lower, upper = (np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in (lower, upper))
    noise = np.stack([gauss_markov_noise(int(s), n_steps) for s in seeds])  # (B, n_steps, 2)
    out = np.empty((mean.shape[0], n_steps + 1, 2))
    out[:, 0] = mean
    a = np.exp(-mu * dt)
    spread = np.where(mu > 0.0, sigma * np.sqrt(np.maximum(0.0, 1.0 - a * a)), sigma * np.sqrt(dt))
    x = mean.copy()
    for k in range(n_steps):
        x = np.minimum(np.maximum(mean + a * (x - mean) + spread * noise[:, k], lower), upper)
        out[:, k + 1] = x
    return out


# ---------------------------------------------------------------- the sensors
#: Draw columns reserved per vehicle in the sensors' keys (room for further sensors' draws).
SENSOR_KEY_COLUMNS = 64
#: First key column of the uniform draws (normal draw ``j`` uses key columns ``2 j`` and ``2 j + 1``, j < 16).
_UNIFORM_KEY = 32


def sensor_key(agent: int, column: int) -> int:
    """The key of one kind of draw of one vehicle's sensors: ``agent * SENSOR_KEY_COLUMNS + column``."""
    return int(agent) * SENSOR_KEY_COLUMNS + int(column)


def sensor_uniform(seed: int, agent: int, column: int, steps: NDArray[np.int64]) -> FloatArray:
    """Uniform numbers in [0, 1) of draw ``column`` of vehicle ``agent`` at the given steps (counter-based)."""
    z = link_prefix(seed, STREAM_SENSING, np.asarray([sensor_key(agent, column)], dtype=np.int64))
    with np.errstate(over="ignore"):
        return np.asarray(unit_draw(z, np.asarray(steps, dtype=np.int64)), dtype=np.float64)


def sensor_noise(seed: int, n_steps: int, n_agents: int) -> tuple[FloatArray, FloatArray]:
    """Every sensor's randomness for ``n_steps`` steps of ``n_agents`` vehicles: normal (n_steps, N, 10), uniform (.., 3).

    Entry ``[k, i, j]`` is a function of ``(seed, i, j, k)`` only: a uniform draw is the
    SplitMix64 hash of (seed, :data:`STREAM_SENSING`, :func:`sensor_key` ``(i, 32 + j)``, k);
    a normal draw is the Box-Muller transform ``sqrt(-2 ln(1 - u1)) cos(2 pi u2)`` of the
    uniform draws of columns ``2 j`` and ``2 j + 1``.
    """
    normal = np.empty((n_steps, n_agents, N_NORMAL))
    uniform = np.empty((n_steps, n_agents, 3))
    steps = np.arange(n_steps, dtype=np.int64)
    for i in range(n_agents):
        for j in range(N_NORMAL):
            u1 = sensor_uniform(seed, i, 2 * j, steps)
            u2 = sensor_uniform(seed, i, 2 * j + 1, steps)
            normal[:, i, j] = np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)
        for j in range(3):
            uniform[:, i, j] = sensor_uniform(seed, i, _UNIFORM_KEY + j, steps)
    return normal, uniform


def keyed_uniform(seed: int, stream: int, key: int, steps: NDArray[np.int64]) -> FloatArray:
    """Uniform numbers in [0, 1) of draw ``key`` of ``stream`` at the given steps: the hash of (seed, stream, key, step)."""
    z = link_prefix(seed, stream, np.asarray([key], dtype=np.int64))
    with np.errstate(over="ignore"):
        return np.asarray(unit_draw(z, np.asarray(steps, dtype=np.int64)), dtype=np.float64)


def keyed_normal(seed: int, stream: int, key_a: int, key_b: int, steps: NDArray[np.int64]) -> FloatArray:
    """Standard normal numbers: Box-Muller on the uniform draws of keys ``key_a`` and ``key_b`` of ``stream``.

    The transform of :func:`sensor_noise` (``sqrt(-2 ln(1 - u1)) cos(2 pi u2)``), on any stream.
    """
    u1 = keyed_uniform(seed, stream, key_a, steps)
    u2 = keyed_uniform(seed, stream, key_b, steps)
    out: FloatArray = np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)
    return out


# ---------------------------------------------------------------- the network
def link_prefix(seed: int, stream: int, link_key: NDArray[np.int64]) -> U64:
    """The state of the hash after (seed, stream, link): :func:`shoal.models.link.unit_draw` finishes it with the packet.

    A compiled engine takes these words (one per link and stream) and computes the last
    round in its own 64-bit arithmetic.
    """
    with np.errstate(over="ignore"):
        s = np.asarray([seed], dtype=np.uint64) * SPLITMIX_GAMMA + np.uint64(stream)
        z = splitmix_mix(s + SPLITMIX_GAMMA)
        return splitmix_next(z, np.asarray(link_key, dtype=np.int64))
