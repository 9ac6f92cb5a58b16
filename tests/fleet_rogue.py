"""A process that publishes garbage on a fleet's keys (used by tests/test_fleet.py).

``python tests/fleet_rogue.py SPEC SECONDS``: for SECONDS it puts, on agent 2's state and
relay keys and on the clock's key, frames of the wrong schema version, bad magic, NaN
values, another fleet's id, a sender the receivers do not expect on that key and the
wrong number of values.
"""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path

import numpy as np

from shoal.fleet.schema import Kind, encode, fleet_hash
from shoal.fleet.spec import read_spec
from shoal.fleet.transport import FleetSession


def garbage(fleet: int, sender: int, n_x: int) -> list[bytes]:
    """One frame of each kind of garbage."""
    good = encode(Kind.STATE, fleet, sender, 1, 0.01, np.ones(n_x))
    version = bytearray(good)
    struct.pack_into("<H", version, 4, 7)
    return [
        bytes(version),
        b"JUNK" + good[4:],
        encode(Kind.STATE, fleet, sender, 1, 0.01, np.full(n_x, np.nan)),
        encode(Kind.STATE, fleet_hash("another-fleet"), sender, 1, 0.01, np.ones(n_x)),
        encode(Kind.STATE, fleet, 7, 1, 0.01, np.ones(n_x)),
        encode(Kind.STATE, fleet, sender, 1, 0.01, np.ones(n_x + 2)),
        b"\x00" * 11,
    ]


def main() -> int:
    spec = read_spec(Path(sys.argv[1]))
    seconds = float(sys.argv[2])
    eps = [spec.endpoint(p) for p in range(len(spec.ports))]
    n_x = 6 + int(spec.problem.controller.n_states)
    sessions = [FleetSession(spec.fleet_id, who, [], eps) for who in (2, 0)]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for s in sessions:
            for frame in garbage(s.fleet, s.me, n_x):
                for topic in ("state", "relay", "clock", "done"):
                    s.publish(topic, frame)
        time.sleep(0.005)
    for s in sessions:
        s.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
