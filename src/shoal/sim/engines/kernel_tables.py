"""The scalar kernels' mode flags and the indices into their parameter vectors and fault tables.

One place for the numbers that :mod:`shoal.sim.engines.scalar_translate` writes into a run's
:class:`~shoal.sim.engines.scalar_records.Laws` and
:class:`~shoal.sim.engines.scalar_records.Actuators` and that the compiled code reads back: the
scalar kernel itself, :mod:`shoal.sim.engines.scalar_network`,
:mod:`shoal.sim.engines.scalar_onboard`, the generated block kernels of
:mod:`shoal.sim.engines.codegen` and the SIMD kernel's controller flags
(:mod:`shoal.sim.engines.simd`).  It imports nothing of the engines, so every one of them can
import it (the scalar kernel imports the other two: they cannot import these from it).

* mode flags: ``CTRL_*`` (the controller), ``SECOND_*`` (the consensus generator's second
  derivative), ``NORM_*`` (its norm), ``UNC_*`` (the uncertainty), ``FRAME_*`` (its frame),
  ``FTC_*`` (the fault-tolerant compensation), ``ACT_*`` (the actuator stage and its frame),
  ``FAULT_*`` (an actuator fault's kind); ``_SECOND``, ``_NORM``, ``_FRAME``, ``_FAULT_KIND``
  and ``_ACT_FRAME`` map the scenario's / dataclasses' strings to them;
* ``_I_*`` and ``_F_*``: the positions in the int (``ipar``, ``_N_IPAR`` long) and float
  (``fpar``, ``_N_FPAR`` long) parameter vectors of :class:`~shoal.sim.engines.scalar_records.Laws`;
* ``_FI_*`` and ``_FF_*``: the columns of the per-fault int (``_N_FINT``) and float
  (``_N_FFL``) tables of :class:`~shoal.sim.engines.scalar_records.Actuators`;
* ``_N_GRAPH_SLOTS``: the graph slots of :class:`~shoal.sim.engines.scalar_records.Graphs`.

numba reads these module globals as compile-time constants (the same machine code as the
literals); :mod:`shoal.sim.engines.kernel_cache` and :func:`shoal.sim.engines.codegen.fingerprint`
hash this file, so a changed number is never run from a stale compiled kernel.
"""

from __future__ import annotations

from shoal.models.fossen3 import DOF

# ---------------------------------------------------------------- mode flags
CTRL_DECENTRALIZED = 0
CTRL_CONSENSUS = 1
CTRL_STATE_CONSENSUS = 2
CTRL_MODEL_DEPENDENT = 3

SECOND_ANALYTIC = 0
SECOND_FILTER = 1
SECOND_ZERO = 2

NORM_VECTOR = 0
NORM_COMPONENT = 1

UNC_NONE = 0
UNC_THESIS = 1

FRAME_EARTH_ACCELERATION = 0
FRAME_BODY_FORCE = 1

_SECOND = {"analytic": SECOND_ANALYTIC, "filter": SECOND_FILTER, "zero": SECOND_ZERO}
_NORM = {"vector": NORM_VECTOR, "component": NORM_COMPONENT}
_FRAME = {"earth_acceleration": FRAME_EARTH_ACCELERATION, "body_force": FRAME_BODY_FORCE}

FTC_NONE = 0
FTC_PER_AGENT = 1
FTC_STACKED = 2

ACT_NONE = 0
ACT_BODY = 1
ACT_EARTH = 2

FAULT_LOE = 0
FAULT_FLOAT = 1
FAULT_LOCK = 2
FAULT_HARD_OVER = 3

_FAULT_KIND = {"loe": FAULT_LOE, "float": FAULT_FLOAT, "lock": FAULT_LOCK, "hard_over": FAULT_HARD_OVER}
_ACT_FRAME = {"body": ACT_BODY, "earth": ACT_EARTH}

# ---------------------------------------------------------------- parameter vectors and tables
# indices into the int parameter vector (_I_BOUND, _I_UNC, _I_HASQ_C, _I_HASQ_P are informational: the kernel
# evaluates the thesis bound / uncertainty with its scale, 0 for none, and always the quadratic damping)
_I_CTRL, _I_SECOND, _I_NORM, _I_DAMPCOMP, _I_BOUND, _I_UNC, _I_FRAME, _I_HASQ_C, _I_HASQ_P = range(9)
_I_FTC, _I_ACT, _I_LIMITS = 9, 10, 11
_N_IPAR = 12
# indices into the float parameter vector
_F_EPS, _F_XI1, _F_XI2, _F_SMOOTH, _F_GAMMA, _F_ALPHA1, _F_ALPHA2, _F_BOUND_SCALE, _F_UNC_SCALE = range(9)
_F_DELTA1, _F_DELTA2 = 9, 10
_N_FPAR = 11
# columns of the per-fault int table: agent (0-based), kind, hard-over to the upper limit, actuator mask (DOF)
_FI_AGENT, _FI_KIND, _FI_MAX, _FI_ACT = 0, 1, 2, 3
_N_FINT = _FI_ACT + DOF
# columns of the per-fault float table: onset, LOE effectiveness 1 - severity
_FF_ONSET, _FF_EFF = 0, 1
_N_FFL = 2
# graph slots of the controllers (Graphs): the consensus graph / graph_a, graph_b, graph_c
_N_GRAPH_SLOTS = 3
