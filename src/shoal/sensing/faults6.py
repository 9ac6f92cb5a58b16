"""Sensor faults of a 6-DOF vehicle: the 3-DOF kinds (bias, drift, stuck, dropout, outlier) on its own sensors.

A :class:`SensorFault6` has the fields of the 3-DOF :class:`~shoal.sensing.faults.SensorFault`
(the entry form of ``[[sensor_faults]]``: ``agent``, ``sensor``, ``kind``, ``onset``, ``end``,
``magnitude``) and shares its checks (:func:`~shoal.sensing.faults.check_fault_fields`); the
sensors are those of :class:`~shoal.sensing.sensors6.SensorSuite6`:

* ``depth`` (m); ``attitude`` (all three AHRS angles, rad) or one of them: ``roll``, ``pitch``,
  ``yaw``; ``gyro`` (all three rates, rad/s); ``dvl`` (u, v, w, m/s); ``position`` (the fix's
  x and y, m); ``range`` (m; only with a beacon).

Each kind acts on every component of its sensor as in 3-DOF (the componentwise arithmetic of
:func:`shoal.models.sensors.faulted`); a dropout of one AHRS angle drops the AHRS message
(the angles arrive together).  The yaw is wrapped to (-pi, pi] again.  Faults are applied
after the fault-free measurement and draw nothing more.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.models import sensors6 as ms6
from shoal.sensing import sensors6 as s6
from shoal.sensing.faults import KINDS, SensorFault

FloatArray = NDArray[np.float64]

#: Each fault sensor's value slots and arrival flag in the measurement vector, and the suite sensor it belongs to.
SLOTS: dict[str, tuple[tuple[int, ...], int, str]] = {
    "depth": ((s6.M6_Z,), s6.M6_Z_OK, "depth"),
    "attitude": ((s6.M6_ROLL, s6.M6_PITCH, s6.M6_YAW), s6.M6_ATT_OK, "attitude"),
    "roll": ((s6.M6_ROLL,), s6.M6_ATT_OK, "attitude"),
    "pitch": ((s6.M6_PITCH,), s6.M6_ATT_OK, "attitude"),
    "yaw": ((s6.M6_YAW,), s6.M6_ATT_OK, "attitude"),
    "gyro": ((s6.M6_P, s6.M6_Q, s6.M6_R), s6.M6_RATE_OK, "gyro"),
    "dvl": ((s6.M6_U, s6.M6_V, s6.M6_W), s6.M6_VEL_OK, "dvl"),
    "position": ((s6.M6_X, s6.M6_Y), s6.M6_FIX_OK, "position"),
    "range": ((s6.M6_RANGE,), s6.M6_RANGE_OK, "range"),
}
#: The unit of ``magnitude`` per sensor (a drift's is this per second).
UNITS = {"depth": "m", "attitude": "rad", "roll": "rad", "pitch": "rad", "yaw": "rad", "gyro": "rad/s",
         "dvl": "m/s", "position": "m", "range": "m"}  # fmt: skip


@dataclass(frozen=True)
class SensorFault6(SensorFault):
    """One sensor fault of one 6-DOF vehicle (``agent`` 1-based); the kinds of :mod:`shoal.sensing.faults`."""

    @classmethod
    def sensor_names(cls) -> tuple[str, ...]:
        """The sensors of a 6-DOF vehicle (``roll``, ``pitch``, ``yaw`` name one axis of the attitude)."""
        return tuple(SLOTS)

    @property
    def suite_sensor(self) -> str:
        """The sensor of the suite this fault acts on (``attitude`` for ``roll``, ``pitch``, ``yaw``)."""
        return SLOTS[self.sensor][2]


def faults6_from_entries(
    entries: Sequence[Mapping[str, Any]], sensors: Sequence[str], n_agents: int = 1
) -> tuple[SensorFault6, ...]:
    """``[[sensor_faults]]`` entries (mappings) as :class:`SensorFault6`, checked against the vehicle's ``sensors``.

    An unknown key, a bad field, a sensor the vehicle does not have or an agent it does not
    have is refused naming ``sensor_faults[k].<key>``.
    """
    names = ("agent", "sensor", "kind", "onset", "end", "magnitude")
    out = []
    for k, e in enumerate(entries):
        key = f"sensor_faults[{k}]"
        for name in e:
            if name not in names:
                raise ScenarioError(f"unknown key; an entry has {', '.join(names)}", key=f"{key}.{name}")
        try:
            end = e.get("end")
            fault = SensorFault6(int(e.get("agent", 1)), str(e.get("sensor", "")), str(e.get("kind", "")),
                                 float(e.get("onset", 0.0)), float("inf") if end is None else float(end),
                                 float(e.get("magnitude", 0.0)))  # fmt: skip
        except ScenarioError as exc:
            raise ScenarioError(exc.reason, key=f"{key}.{exc.key}") from None
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"must be numbers where numbers are due ({exc})", key=key) from None
        check_sensor_present(fault, sensors, key)
        if fault.agent > n_agents:
            raise ScenarioError(f"agent {fault.agent} does not exist (agents are 1..{n_agents})", key=f"{key}.agent")
        out.append(fault)
    return tuple(out)


def check_sensor_present(fault: SensorFault6, sensors: Sequence[str], key: str = "sensor_faults") -> None:
    """Refuse a fault on a sensor the vehicle does not have (``range`` without a beacon), naming ``<key>.sensor``."""
    if fault.suite_sensor not in sensors:
        raise ScenarioError(f"a {fault.sensor} fault needs the sensor, but the vehicle has only {', '.join(sensors)}",
                            key=f"{key}.sensor")  # fmt: skip


_NAMES = tuple(SLOTS)


def fault_table6(faults: Sequence[SensorFault6]) -> FloatArray:
    """The (n_faults, 10) table of :func:`apply_faults6` (a fresh copy per run: a stuck fault's held values live in it)."""
    table = np.zeros((len(faults), ms6.N6_FAULT_COLUMNS))  # the columns of shoal.models.sensors6, which applies it
    for k, f in enumerate(faults):
        table[k, : ms6.F6_HELD] = (f.agent - 1, _NAMES.index(f.sensor), KINDS[f.kind], f.onset, f.end, f.magnitude)
    return table


def fault_slots() -> FloatArray:
    """Each fault sensor's row (in the order of the table's sensor codes) as
    :func:`shoal.models.sensors6.apply_faults` reads it: how many value slots, the slots, the arrival flag."""
    out = np.full((len(_NAMES), ms6.N_SLOT_COLUMNS), -1.0)
    for i, name in enumerate(_NAMES):
        slots, ok, _ = SLOTS[name]
        out[i, ms6.SL_COUNT] = len(slots)
        out[i, ms6.SL_SLOT : ms6.SL_SLOT + len(slots)] = slots
        out[i, ms6.SL_OK] = ok
    return out


#: :func:`fault_slots` (read-only).
FAULT_SLOTS = fault_slots()
FAULT_SLOTS.flags.writeable = False


def apply_faults6(table: FloatArray, agent: int, t: float, m: FloatArray, n: FloatArray) -> None:
    """Apply the rows of ``table`` of vehicle ``agent`` (0-based) at time ``t`` to the measurement ``m`` in place.

    ``n``: this step's normal draws (:data:`~shoal.sensing.sensors6.N6_NORMAL`), for outlier
    bursts (the component's own white-noise draw).  Before its onset a stuck fault records
    the sensor's last reading that arrived (:func:`shoal.models.sensors6.apply_faults`).
    """
    if table.shape[0]:
        ms6.apply_faults(table, FAULT_SLOTS, agent, t, m, n)
