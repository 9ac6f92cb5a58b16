"""The acoustic link of :mod:`shoal.network`, componentwise: delay, quantization, weight, history, hold, loss.

Every function takes scalars or arrays of the same shape (one entry per link, or per
link and component) and returns the same: the numpy engine
(:class:`shoal.network.channel.Network`) calls them on arrays over the links, the
compiled kernel (:mod:`shoal.sim.engines.scalar_network`) on the scalars of one link, inlined
(:mod:`shoal.models.compiled`).  The engines keep only what is theirs: the ring buffers,
which links and slots a call visits, and the choice between the branches below (masks
in numpy, ``if`` in the kernel).  Arguments documented as scalars (a sample count, the
time since the last step) are one number in both engines.

* Delay: ``delay + packet_bits / bit_rate + jitter U + distance / sound_speed``
  (:func:`travel_time`, :func:`packet_delay`).
* Quantization over ``[-span, span]`` in steps of ``2 span / 2**bits`` (:func:`quantize`).
* The link's weight: range cutoff and proximity graph (:func:`weight_in_range`), the
  schedule of graphs (:func:`schedule_entry`), staleness (:func:`is_fresh`).
* The continuous-delay history: the read position in the step samples
  (:func:`history_span`, :func:`history_stencil`), the cubic Lagrange weights and value
  (:func:`cubic_weights`, :func:`cubic_value`), the linear ones (few samples, and
  towards the current value after the last step: :func:`ahead_fraction`, :func:`blend`).
* The hold of a packet (``zoh`` / ``extrapolate``, :func:`held_value`).
* Loss from a uniform draw: Bernoulli (:func:`is_lost`), the Gilbert-Elliott state
  (:func:`gilbert_elliott_bad`), the range ramp (:func:`range_loss`); the draw itself is the
  last SplitMix64 round of :mod:`shoal.network.draws` (:func:`unit_draw`).
* Broadcast schedules and TDMA: whether a sender fires and its next send time
  (:func:`is_due`, :func:`next_send`).
"""

from __future__ import annotations

from typing import Any

from shoal.models.ops import float64, floor, maximum, minimum, rint, sqrt, uint64

#: Tolerance on schedule comparisons (s): a send or arrival time within this of a step time counts there.
TIME_EPS = 1e-9

#: Loss models (``LinkParams.loss_model``) as the link tables store them.
LOSS_BERNOULLI = 0
LOSS_GILBERT_ELLIOTT = 1
LOSS_RANGE = 2

#: SplitMix64's increment (the golden ratio in 64 bits).
SPLITMIX_GAMMA = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)
_S11 = uint64(11)
_S27 = uint64(27)
_S30 = uint64(30)
_S31 = uint64(31)
_TO_UNIT = 1.1102230246251565e-16  # 2 ** -53


# ---------------------------------------------------------------- geometry and delay
def distance(x0: Any, y0: Any, x1: Any, y1: Any) -> Any:
    """Horizontal distance between the sender at (x0, y0) and the receiver at (x1, y1) (m)."""
    dx = x0 - x1
    dy = y0 - y1
    return sqrt(dx * dx + dy * dy)


def distance_3d(x0: Any, y0: Any, z0: Any, x1: Any, y1: Any, z1: Any) -> Any:
    """Distance between the sender at (x0, y0, z0) and the receiver at (x1, y1, z1) (m): the range of 6-DOF vehicles,
    whose depth counts."""
    dx = x0 - x1
    dy = y0 - y1
    dz = z0 - z1
    return sqrt(dx * dx + dy * dy + dz * dz)


def travel_time(dist: Any, sound_speed: Any) -> Any:
    """``dist / sound_speed``, 0 where the sound speed is 0 (no range-dependent delay)."""
    off = sound_speed <= 0.0
    return dist / (sound_speed + off) * (1.0 - off)


def packet_delay(delay: Any, packet_duration: Any, jitter: Any, travel: Any) -> Any:
    """A packet's delay: fixed delay, packet duration, jitter draw (s) and travel time, added in this order."""
    return ((delay + packet_duration) + jitter) + travel


def capped_delay(d: Any, max_delay: Any) -> Any:
    """The continuous delay, at most ``max_delay`` (the history holds no older sample)."""
    return minimum(d, max_delay)


# ---------------------------------------------------------------- payload
def quantize(v: Any, step: Any, span: Any) -> Any:
    """``v`` on the grid of ``step`` (> 0; the caller skips links without quantization), clipped to ``[-span, span]``."""
    return minimum(maximum(rint(v / step) * step, -span), span)


# ---------------------------------------------------------------- weight of a link
def weight_in_range(w: Any, is_agent_link: Any, dist: Any, proximity_range: Any, cutoff: Any) -> Any:
    """The graph weight ``w`` of a link, 0 beyond the hard range ``cutoff`` or, for a link between
    two vehicles (``is_agent_link`` 1, not the leader's 0), beyond ``proximity_range`` (inf: off)."""
    keep = (1.0 - is_agent_link * (dist > proximity_range)) * (1.0 - (dist > cutoff))
    return w * keep


def schedule_entry(t_starts: Any, n_entries: Any, tau: Any) -> Any:
    """Which graph of a schedule (start times ``t_starts[:n_entries]``, ascending) is in force at ``tau`` (scalar)."""
    k = -1
    for j in range(n_entries):
        if t_starts[j] <= tau + TIME_EPS:
            k += 1
    return max(k, 0)


def is_fresh(age: Any, stale_after: Any) -> Any:
    """Whether a value held for ``age`` s still counts (``stale_after`` inf: always)."""
    return age <= stale_after + TIME_EPS


# ---------------------------------------------------------------- continuous delay: the step history
def history_span(count: Any, capacity: Any) -> tuple[Any, Any]:
    """(k, a) of a ring buffer of ``capacity`` step samples after ``count`` records (scalars).

    ``k``: the latest sample (time ``t0 + k h``); ``a``: the oldest usable node, -1 while the
    buffer has not wrapped (node -1 is the constant initial history, sample 0).
    """
    first = max(0, count - capacity)
    return count - 1, (-1 if first == 0 else first)


def history_stencil(t_d: Any, t0: Any, h: Any, k: Any, a: Any) -> tuple[Any, Any, Any, Any]:
    """Where the value at the past time ``t_d`` lies in the step samples ``a..k`` (``k``, ``a`` scalars).

    Returns ``(p, floor(p), lo, x)``: the position ``p`` in samples (clipped to ``[0, k]``), its
    floor (``p == floor(p)``: the sample itself), and the stencil: its first node ``lo`` (a float)
    and the abscissa ``x = p - lo``, cubic through ``lo..lo+3`` when four nodes exist
    (``k - a + 1 >= 4``, :func:`cubic_weights`), else linear through ``lo, min(lo + 1, k)``.
    """
    p = minimum(maximum((t_d - t0) / h, 0.0), 1.0 * k)
    fp = floor(p)
    if k - a + 1 >= 4:
        lo = minimum(maximum(fp - 1.0, 1.0 * a), k - 3.0)
    else:
        lo = minimum(maximum(fp, 1.0 * max(a, 0)), 1.0 * max(k - 1, 0))
    return p, fp, lo, p - lo


def cubic_weights(x: Any) -> tuple[Any, Any, Any, Any]:
    """Lagrange weights of the cubic through the nodes 0, 1, 2, 3, at abscissa ``x`` (error O(h^4))."""
    return (
        -(x - 1.0) * (x - 2.0) * (x - 3.0) / 6.0,
        x * (x - 2.0) * (x - 3.0) / 2.0,
        -x * (x - 1.0) * (x - 3.0) / 2.0,
        x * (x - 1.0) * (x - 2.0) / 6.0,
    )


def cubic_value(w0: Any, w1: Any, w2: Any, w3: Any, y0: Any, y1: Any, y2: Any, y3: Any) -> Any:
    """The cubic's value from its weights and the four samples, summed in node order."""
    return ((w0 * y0 + w1 * y1) + w2 * y2) + w3 * y3


def blend(s: Any, y0: Any, y1: Any) -> Any:
    """``(1 - s) y0 + s y1``: the linear interpolation at fraction ``s`` (few samples, or after the last step)."""
    return (1.0 - s) * y0 + s * y1


def ahead_fraction(t_d: Any, t_last: Any, span: Any) -> Any:
    """Fraction of the way from the last step (``t_last``) to the stage time (``span`` after it, scalar)
    of a past time ``t_d`` after the last step: the value moves linearly towards the current one."""
    if span > 0:
        return (t_d - t_last) / span
    return 1.0 + 0.0 * t_d


# ---------------------------------------------------------------- hold
def held_value(value: Any, rate: Any, age: Any, extrapolate: Any) -> Any:
    """A held packet's value ``age`` s after it was sent: as it is (``extrapolate`` 0, zero-order
    hold) or moved on by its rate (``extrapolate`` 1)."""
    return value + (rate * age) * extrapolate


# ---------------------------------------------------------------- loss
def splitmix_mix(z: Any) -> Any:
    """SplitMix64's finaliser of a 64-bit word (uint64; bijective; wraps around)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def splitmix_next(z: Any, counter: Any) -> Any:
    """The hash state after absorbing ``counter`` (int64) into ``z`` (uint64): ``mix(z + counter * SPLITMIX_GAMMA)``."""
    return splitmix_mix(z + uint64(counter) * SPLITMIX_GAMMA)


def unit_draw(prefix: Any, packet: Any) -> Any:
    """The uniform number in [0, 1) of packet ``packet`` of a link whose SplitMix64 hash of
    (seed, stream, link) is ``prefix`` (uint64): the last round of :func:`shoal.network.draws.uniform`."""
    z = splitmix_mix(prefix + uint64(packet) * SPLITMIX_GAMMA + SPLITMIX_GAMMA)
    return float64(z >> _S11) * _TO_UNIT


def gilbert_elliott_bad(was_bad: Any, v: Any, p_gb: Any, p_bg: Any) -> Any:
    """The Gilbert-Elliott chain's next state (1 bad, 0 good) from the draw ``v``: a bad link
    stays bad unless ``v < p_bg``, a good one turns bad if ``v < p_gb``; the bad state loses every packet."""
    return was_bad * (v >= p_bg) + (1 - was_bad) * (v < p_gb)


def range_loss(loss: Any, dist: Any, range_reliable: Any, range_max: Any) -> Any:
    """Loss probability rising linearly from ``loss`` at ``range_reliable`` to 1 at ``range_max``."""
    frac = minimum(maximum((dist - range_reliable) / (range_max - range_reliable), 0.0), 1.0)
    return loss + (1.0 - loss) * frac


def is_lost(u: Any, p_loss: Any, dist: Any, cutoff: Any) -> Any:
    """Whether a packet is lost: its draw ``u`` falls below the loss probability, or it is sent beyond the hard range."""
    return (u < p_loss) | (dist > cutoff)


# ---------------------------------------------------------------- schedules
def is_due(t_event: Any, t: Any) -> Any:
    """Whether an event at ``t_event`` (a sender's next send time, a packet's arrival) is due by the time ``t``."""
    return t_event <= t + TIME_EPS


def next_send(t_next: Any, t: Any, interval: Any) -> Any:
    """The first send time after the step time ``t`` of a schedule of period ``interval`` (> 0) now at ``t_next`` (scalars)."""
    while t_next <= t + TIME_EPS:
        t_next += interval
    return t_next
