"""The bundled ``[thruster_formation]`` scenarios by name (their files live with :mod:`shoal.study`, which runs them):
known here so that every command can say what such a name is."""

from __future__ import annotations

__all__ = ["BUNDLED_THRUSTER_FORMATIONS"]

#: Bundled name -> its file in ``shoal/study/data``.
BUNDLED_THRUSTER_FORMATIONS = {
    "bluerov-formation-thruster-fault": "bluerov_formation.toml",
    "bluerov-formation-thruster-fault-acoustic": "bluerov_formation_acoustic.toml",
}
