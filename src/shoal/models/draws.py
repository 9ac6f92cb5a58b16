"""The seeded draws of a run, made up front on plain numbers: the current's, the sensors' and the network's.

Every stream is a function of the scenario's seed and a fixed spawn key, never a global
generator, so both engines (and any chunking of a run) read the same numbers:

* the Gauss-Markov current (Fossen 2011, eq. 10.9; :mod:`shoal.environment.currents`):
  ``SeedSequence(seed, spawn_key=(STREAM_CURRENT,))`` and the saturated exact-discretisation
  step, sampled on the step grid (:func:`gauss_markov_series`);
* the sensors (:mod:`shoal.sensing.sensors`): one stream per vehicle,
  ``SeedSequence(seed, spawn_key=(STREAM_SENSING, agent))`` (:func:`sensor_noise`);
* the network (:mod:`shoal.network.draws`): counter-based SplitMix64 hashes of
  (seed, stream, link, packet); :func:`link_prefix` hashes the first three, the last round is
  :func:`shoal.models.link.unit_draw` (in the kernels' own 64-bit arithmetic).

The domain modules re-export these names; the compiled engines call them on the values of
the blocks' kernel records.  Numpy functions on whole tables, not inlined into kernels.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shoal.models.link import SPLITMIX_GAMMA, splitmix_mix, splitmix_next

FloatArray = NDArray[np.float64]
U64 = NDArray[np.uint64]

#: Spawn key of the current's stream of draws.
STREAM_CURRENT = 11
#: Spawn key of the sensors' streams.
STREAM_SENSING = 12

#: Columns of the sensors' standard normal draws (n_steps, N, 9).
N_POS_X, N_POS_Y, N_OUT_X, N_OUT_Y, N_HEADING, N_BIAS, N_RATE, N_DVL_U, N_DVL_V = range(9)
#: Columns of the sensors' uniform draws (n_steps, N, 3).
U_DROPOUT, U_OUTLIER, U_LOCK = range(3)

#: Independent streams of the network's draws.
STREAM_LOSS = 1
STREAM_JITTER = 2
STREAM_BURST = 3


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


# ---------------------------------------------------------------- the sensors
def sensor_noise(seed: int, n_steps: int, n_agents: int) -> tuple[FloatArray, FloatArray]:
    """Every sensor's randomness for ``n_steps`` steps of ``n_agents`` vehicles: normal (n_steps, N, 9), uniform (.., 3)."""
    normal = np.empty((n_steps, n_agents, 9))
    uniform = np.empty((n_steps, n_agents, 3))
    for i in range(n_agents):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(STREAM_SENSING, i))))
        normal[:, i, :] = rng.standard_normal((n_steps, 9))
        uniform[:, i, :] = rng.random((n_steps, 3))
    return normal, uniform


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
