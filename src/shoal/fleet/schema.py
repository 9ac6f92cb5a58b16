"""The fleet message schema, version 1: what a vehicle process publishes and what a receiver accepts.

Every message is one binary frame, little-endian, 48 bytes of header then the values::

    offset size type    field
    0      4    bytes   magic "SHOL"
    4      2    uint16  schema version (1)
    6      1    uint8   kind (0 state, 1 clock tick, 2 step done, 3 hello, 4 relay)
    7      1    uint8   stage (integrator stage of a state message, 0.. ; 0 otherwise)
    8      8    uint64  fleet hash (first 8 bytes of SHA-256 of the fleet id, UTF-8)
    16     2    uint16  sender (0 the virtual leader or the clock, 1..N the vehicles)
    18     2    uint16  number of float64 values n
    20     4    uint32  reserved (0)
    24     8    uint64  step number
    32     8    float64 time of the values (s, simulation time)
    40     8    float64 send time (s, the sender's wall clock, for latency; shoal's processes always set it)
    48     8 n  float64 values (a state message: the sender's message channels, see the controller)

The key of a message names the fleet and the sender, ``shoal/<fleet-id>/<sender>/<topic>``
(topics ``state``, ``relay``, ``clock``, ``done``, ``hello``), so a receiver subscribes only to the senders its
graph names.  A receiver accepts a frame only if it decodes whole: the magic, a version it
knows, a known kind, the fleet hash of its own fleet, a sender it expects on that key, the
number of values it expects, finite times and values.  Anything else raises
:class:`MessageRejected`, which the transport logs and counts; it never reaches a controller.
"""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ShoalError

FloatArray = NDArray[np.float64]

MAGIC = b"SHOL"
SCHEMA_VERSION = 1
_HEADER = struct.Struct("<4sHBBQHHIQdd")
HEADER_SIZE = _HEADER.size  # 48
MAX_VALUES = 4096


class Kind(IntEnum):
    """What a frame carries."""

    STATE = 0
    CLOCK = 1
    DONE = 2
    HELLO = 3
    RELAY = 4


class MessageRejected(ShoalError, ValueError):
    """A received frame is not a valid message for this receiver (the reason says why)."""


def fleet_hash(fleet_id: str) -> int:
    """The 64-bit fleet hash carried by every frame.

    Examples
    --------
    >>> fleet_hash("demo") == fleet_hash("demo") != fleet_hash("demo2")
    True
    """
    return int.from_bytes(hashlib.sha256(fleet_id.encode("utf-8")).digest()[:8], "little")


@dataclass(frozen=True)
class Message:
    """A decoded frame."""

    kind: Kind
    fleet: int
    sender: int
    step: int
    stage: int
    t: float
    send_time: float
    values: FloatArray


def encode(
    kind: Kind,
    fleet: int,
    sender: int,
    step: int,
    t: float,
    values: FloatArray | None = None,
    *,
    stage: int = 0,
    send_time: float | None = None,
) -> bytes:
    """One frame (see the module docstring)."""
    v = np.zeros(0) if values is None else np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    if v.size > MAX_VALUES:
        raise ValueError(f"a message carries at most {MAX_VALUES} values, got {v.size}")
    head = _HEADER.pack(
        MAGIC, SCHEMA_VERSION, int(kind), int(stage), int(fleet), int(sender), v.size, 0, int(step), float(t),
        float(t if send_time is None else send_time),
    )  # fmt: skip
    return head + v.tobytes()


def decode(
    frame: bytes,
    *,
    fleet: int,
    expected_senders: frozenset[int] | None = None,
    n_values: int | None = None,
) -> Message:
    """Decode and validate a frame for a receiver of ``fleet``.

    Parameters
    ----------
    frame
        The received bytes.
    fleet
        The receiver's fleet hash; a frame of another fleet is rejected.
    expected_senders
        The senders this receiver listens to (None: any).
    n_values
        The number of values a state message must carry (None: any).

    Raises
    ------
    MessageRejected
        With the reason (truncated, bad magic, unknown version or kind, another fleet,
        unexpected sender, wrong number of values, non-finite time or value).
    """
    if len(frame) < HEADER_SIZE:
        raise MessageRejected(f"truncated frame ({len(frame)} bytes, a header has {HEADER_SIZE})")
    magic, version, kind, stage, fl, sender, n, _, step, t, send = _HEADER.unpack_from(frame)
    if magic != MAGIC:
        raise MessageRejected(f"not a shoal message (magic {magic!r})")
    if version != SCHEMA_VERSION:
        raise MessageRejected(f"schema version {version}; this receiver reads version {SCHEMA_VERSION}")
    if kind not in Kind._value2member_map_:
        raise MessageRejected(f"unknown message kind {kind}")
    if fl != fleet:
        raise MessageRejected("a message of another fleet (fleet hash differs)")
    if expected_senders is not None and sender not in expected_senders:
        raise MessageRejected(f"sender {sender} is not one this receiver listens to")
    if len(frame) != HEADER_SIZE + 8 * n:
        raise MessageRejected(f"frame of {len(frame)} bytes does not hold the {n} values it announces")
    if kind == Kind.STATE and n_values is not None and n != n_values:
        raise MessageRejected(f"{n} values where the schema of this fleet has {n_values}")
    if not (math.isfinite(t) and math.isfinite(send)):
        raise MessageRejected("non-finite time")
    values = np.frombuffer(frame, dtype="<f8", count=n, offset=HEADER_SIZE).astype(np.float64)
    if not np.all(np.isfinite(values)):
        raise MessageRejected("non-finite value (NaN or inf)")
    return Message(Kind(kind), fl, sender, step, stage, t, send, values)


def key(fleet_id: str, sender: int | str, topic: str) -> str:
    """The key expression of a sender's topic: ``shoal/<fleet-id>/<sender>/<topic>``.

    Examples
    --------
    >>> key("demo", 3, "state")
    'shoal/demo/3/state'
    """
    if not fleet_id or any(c in fleet_id for c in "/*$?#"):
        raise ValueError(f"fleet id {fleet_id!r} must be non-empty without '/', '*', '$', '?' or '#'")
    return f"shoal/{fleet_id}/{sender}/{topic}"
