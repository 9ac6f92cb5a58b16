"""Publish and receive fleet messages over Eclipse Zenoh (the ``fleet`` extra).

Sessions are Zenoh peers. By default, and in every test, multicast and gossip scouting are
off and every endpoint is explicit ``tcp/127.0.0.1:<port>``: the fleet never leaves the
loopback interface unless a user configures endpoints on other hosts (docs/fleet.md says
how, with TLS and access control).  A receiver subscribes only to the keys of the senders
its graph names and hands a callback only frames that decode whole
(:func:`shoal.fleet.schema.decode`); rejected frames are logged once per reason and
sender, and counted.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from shoal.fleet.schema import Message, MessageRejected, decode, fleet_hash, key

LOG = logging.getLogger("shoal.fleet")


def free_ports(n: int) -> list[int]:
    """``n`` distinct free TCP ports on 127.0.0.1 (bound and released; good for a start-up)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


def loopback_config(listen: Sequence[str], connect: Sequence[str] = ()) -> Any:
    """A Zenoh peer configuration with scouting off and explicit endpoints."""
    import zenoh

    for ep in [*listen, *connect]:
        if not ep.startswith(("tcp/127.", "tcp/localhost:", "tcp/[::1]:")):
            raise ValueError(f"endpoint {ep!r} is not a loopback address; give tcp/127.0.0.1:<port>")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return cfg


@dataclass
class Inbox:
    """Validated messages per (sender, topic), the newest kept; rejections counted by reason."""

    latest: dict[tuple[int, str], Message] = field(default_factory=dict)
    rejected: Counter[str] = field(default_factory=Counter)
    lock: threading.Lock = field(default_factory=threading.Lock)
    changed: threading.Condition = field(init=False)

    def __post_init__(self) -> None:
        self.changed = threading.Condition(self.lock)


class FleetSession:
    """One process's Zenoh session for a fleet: publishers of its own topics, subscriptions to its neighbours'.

    Parameters
    ----------
    fleet_id
        Namespace of every key (``shoal/<fleet-id>/...``) and, hashed, of every frame.
    me
        This process's sender number (0 leader or clock, 1..N vehicles).
    listen, connect
        Zenoh endpoints (loopback only, see :func:`loopback_config`).
    """

    def __init__(self, fleet_id: str, me: int, listen: Sequence[str], connect: Sequence[str] = ()) -> None:
        import zenoh

        self.fleet_id = fleet_id
        self.fleet = fleet_hash(fleet_id)
        self.me = me
        self.session = zenoh.open(loopback_config(listen, connect))
        self.inbox = Inbox()
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self._warned: set[tuple[int | str, str]] = set()

    def publish(self, topic: str, frame: bytes) -> None:
        """Put a frame on this process's own key of ``topic``."""
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self.session.declare_publisher(key(self.fleet_id, self.me, topic))
            self._publishers[topic] = pub
        pub.put(frame)

    def subscribe(
        self,
        senders: Iterable[int],
        topic: str,
        *,
        n_values: int | None = None,
        on_message: Callable[[Message], None] | None = None,
    ) -> None:
        """Listen to ``topic`` of each of ``senders``; valid frames go to ``on_message`` if given, else to the inbox."""
        for s in senders:
            expected = frozenset({s})

            def handler(sample: Any, s: int = s, expected: frozenset[int] = expected) -> None:
                frame = bytes(sample.payload.to_bytes())
                try:
                    msg = decode(frame, fleet=self.fleet, expected_senders=expected, n_values=n_values)
                except MessageRejected as exc:
                    self._reject(s, str(exc))
                    return
                if on_message is not None:
                    on_message(msg)  # it may reject the message for its topic (kind, length)
                    return
                with self.inbox.changed:
                    self.inbox.latest[(s, topic)] = msg
                    self.inbox.changed.notify_all()

            self._subscribers.append(self.session.declare_subscriber(key(self.fleet_id, s, topic), handler))

    def reject(self, sender: int | str, reason: str) -> None:
        """Count and (once per sender and reason) log a rejected frame."""
        self._reject(sender, reason)

    def _reject(self, sender: int | str, reason: str) -> None:
        with self.inbox.lock:
            self.inbox.rejected[reason.split(" (")[0]] += 1
        if (sender, reason) not in self._warned:
            self._warned.add((sender, reason))
            LOG.warning(
                "fleet %s, receiver %s: rejected a message on sender %s's key: %s", self.fleet_id, self.me, sender, reason
            )

    def wait_for(self, predicate: Callable[[dict[tuple[int, str], Message]], bool], timeout: float) -> bool:
        """Block until ``predicate(inbox.latest)`` holds or ``timeout`` seconds pass; True if it holds."""
        with self.inbox.changed:
            return self.inbox.changed.wait_for(lambda: predicate(self.inbox.latest), timeout=timeout)

    def close(self) -> None:
        """Undeclare everything and close the session."""
        for sub in self._subscribers:
            sub.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        self.session.close()

    def __enter__(self) -> FleetSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
