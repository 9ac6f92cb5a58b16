"""Fleet messages: the versioned schema, and Zenoh transport on loopback that rejects garbage."""

from __future__ import annotations

import logging
import struct
import time

import numpy as np
import pytest

from shoal.fleet.schema import HEADER_SIZE, Kind, MessageRejected, decode, encode, fleet_hash, key

FLEET = fleet_hash("test-fleet")


def test_roundtrip() -> None:
    v = np.array([1.0, -2.5, 3.25])
    m = decode(encode(Kind.STATE, FLEET, 4, 17, 0.17, v, stage=2, send_time=0.18), fleet=FLEET, n_values=3)
    assert (m.kind, m.sender, m.step, m.stage, m.t, m.send_time) == (Kind.STATE, 4, 17, 2, 0.17, 0.18)
    assert np.array_equal(m.values, v)
    assert len(encode(Kind.CLOCK, FLEET, 0, 1, 0.0)) == HEADER_SIZE


def _garbage() -> list[tuple[bytes, str]]:
    good = encode(Kind.STATE, FLEET, 1, 3, 0.03, np.ones(3))
    nan = encode(Kind.STATE, FLEET, 1, 3, 0.03, np.array([1.0, np.nan, 0.0]))
    bad_version = bytearray(good)
    struct.pack_into("<H", bad_version, 4, 99)
    bad_kind = bytearray(good)
    bad_kind[6] = 42
    inf_t = bytearray(good)
    struct.pack_into("<d", inf_t, 32, float("inf"))
    return [
        (good[:20], "truncated"),
        (b"XXXX" + good[4:], "not a shoal message"),
        (bytes(bad_version), "schema version"),
        (bytes(bad_kind), "unknown message kind"),
        (encode(Kind.STATE, fleet_hash("other"), 1, 3, 0.03, np.ones(3)), "another fleet"),
        (encode(Kind.STATE, FLEET, 3, 3, 0.03, np.ones(3)), "sender 3"),
        (encode(Kind.STATE, FLEET, 1, 3, 0.03, np.ones(5)), "5 values"),
        (good + b"\x00", "does not hold"),
        (nan, "non-finite value"),
        (bytes(inf_t), "non-finite time"),
    ]


@pytest.mark.parametrize(("frame", "reason"), _garbage())
def test_garbage_is_rejected_with_its_reason(frame: bytes, reason: str) -> None:
    with pytest.raises(MessageRejected, match=reason):
        decode(frame, fleet=FLEET, expected_senders=frozenset({1}), n_values=3)


def test_keys_are_namespaced_by_fleet() -> None:
    assert key("a", 2, "state") == "shoal/a/2/state"
    with pytest.raises(ValueError):
        key("a/b", 2, "state")


def test_loopback_sessions_deliver_and_reject(caplog: pytest.LogCaptureFixture) -> None:
    pytest.importorskip("zenoh")
    from shoal.fleet.transport import FleetSession, free_ports

    p1, p2 = free_ports(2)
    with (
        FleetSession("test-fleet", 1, [f"tcp/127.0.0.1:{p1}"]) as sender,
        FleetSession("test-fleet", 2, [f"tcp/127.0.0.1:{p2}"], [f"tcp/127.0.0.1:{p1}"]) as receiver,
        FleetSession("test-fleet", 3, [], [f"tcp/127.0.0.1:{p1}"]) as stranger,
    ):
        receiver.subscribe([1], "state", n_values=3)
        time.sleep(0.5)  # let the peers connect and the subscription propagate
        caplog.set_level(logging.WARNING, logger="shoal.fleet")
        for frame, _ in _garbage():
            sender.publish("state", frame)
        stranger.publish("state", encode(Kind.STATE, FLEET, 3, 1, 0.0, np.ones(3)))  # a key nobody listens to
        sender.publish("state", encode(Kind.STATE, FLEET, 1, 7, 0.07, np.array([1.0, 2.0, 3.0])))
        assert receiver.wait_for(lambda latest: (1, "state") in latest, timeout=5.0)
        msg = receiver.inbox.latest[(1, "state")]
        assert msg.step == 7 and np.array_equal(msg.values, [1.0, 2.0, 3.0])
        assert (3, "state") not in receiver.inbox.latest
        assert sum(receiver.inbox.rejected.values()) == len(_garbage())
        assert any("rejected a message" in r.getMessage() for r in caplog.records)


def test_non_loopback_endpoints_are_refused() -> None:
    pytest.importorskip("zenoh")
    from shoal.fleet.transport import loopback_config

    with pytest.raises(ValueError, match="loopback"):
        loopback_config(["tcp/10.0.0.1:7447"])
