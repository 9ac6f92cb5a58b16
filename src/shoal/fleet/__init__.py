"""One process per vehicle over a real middleware (Eclipse Zenoh): message schema and transport.

The schema (:mod:`shoal.fleet.schema`) needs only numpy; the transport
(:mod:`shoal.fleet.transport`) needs the ``fleet`` extra (``pip install "shoal[fleet]"``).
"""
