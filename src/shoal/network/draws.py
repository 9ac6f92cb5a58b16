"""Counter-based random draws of the network: a pure function of (seed, stream, link, packet).

A network draw (does packet k on link l get lost? how much jitter does it take?) must be
the same whichever engine runs the simulation, however a sweep cuts its runs into chunks,
and whatever order the links are visited in.  A sequential generator cannot promise that;
a counter-based one can: every uniform number is the SplitMix64 hash of its coordinates.
The arithmetic is plain 64-bit integer arithmetic, so a compiled engine computes the same
bits (SplitMix64: Steele, Lea and Flood, "Fast splittable pseudorandom number generators",
OOPSLA 2014; the finaliser is the one of Java's SplittableRandom).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shoal.models.draws import STREAM_BURST, STREAM_JITTER, STREAM_LOSS, link_prefix
from shoal.models.link import unit_draw

__all__ = ["STREAM_BURST", "STREAM_JITTER", "STREAM_LOSS", "link_prefix", "uniform"]

U64 = NDArray[np.uint64]

# The independent streams of draws and link_prefix (the hash of seed, stream and link): shoal.models.draws.


def uniform(seed: int, stream: int, link_key: NDArray[np.int64], packet: NDArray[np.int64]) -> NDArray[np.float64]:
    """Uniform numbers in [0, 1), one per (link, packet) pair (broadcast together).

    Parameters
    ----------
    seed
        The network's seed (any non-negative integer below 2**63).
    stream
        Which kind of draw (``STREAM_LOSS``, ``STREAM_JITTER``, ``STREAM_BURST``).
    link_key
        A stable number of the link, e.g. ``receiver * (N + 1) + sender`` with 1-based ids.
    packet
        The packet's number on its link (0, 1, ...).

    Examples
    --------
    >>> import numpy as np
    >>> a = uniform(7, STREAM_LOSS, np.array([3, 4]), np.array([0, 0]))
    >>> b = uniform(7, STREAM_LOSS, np.array([4, 3]), np.array([0, 0]))
    >>> bool(a[0] == b[1] and a[1] == b[0]) and bool(np.all((a >= 0) & (a < 1)))
    True
    """
    z = link_prefix(seed, stream, link_key)
    with np.errstate(over="ignore"):
        return np.asarray(unit_draw(z, np.asarray(packet, dtype=np.int64)), dtype=np.float64)
