"""One process per vehicle over a real middleware (Eclipse Zenoh): ``shoal fleet`` (docs/fleet.md).

Modules, bottom up: :mod:`~shoal.fleet.schema` (the versioned frames; numpy only),
:mod:`~shoal.fleet.transport` (Zenoh sessions on loopback), :mod:`~shoal.fleet.peer`
(mailbox, liveliness), :mod:`~shoal.fleet.spec` (what a process reads, the logs it writes),
:mod:`~shoal.fleet.dropout` (a lost vehicle's links at weight 0, who is cut off from the
leader), :mod:`~shoal.fleet.agent` (one agent's closed loop), :mod:`~shoal.fleet.vehicle` and
:mod:`~shoal.fleet.leader` (the processes), :mod:`~shoal.fleet.launch` (start, supervise,
assemble a :class:`~shoal.io.outcome.RunOutcome`), :mod:`~shoal.fleet.outputs` (links.csv,
fleet_events.csv).  Everything that touches Zenoh needs the ``fleet`` extra
(``pip install "shoal[fleet]"``).
"""
