"""Which engine runs which bundled scenario, pinned: an engine that stops supporting a run fails here, never skips.

The engine comparisons (``test_golden.py``, ``test_engines_bundled.py``) compare every run a compiled engine
supports and skip the others; this table says how many runs of each bundled scenario each compiled engine
supports today, so a change that quietly drops one (a new feature the kernel refuses, a translation that
stops matching) is a failure naming the run and the engine's reason.  A change that extends support
updates the table (the message says so).
"""

from __future__ import annotations

import pytest

from shoal.scenarios.loader import bundled_names, load_scenario
from shoal.sim.engines import blocks, simd_driver
from shoal.study.runner import all_runs

#: scenario -> (runs, runs the compiled scalar engine supports, runs the SIMD kernel supports)
SUPPORT = {
    "comm/delay": (25, 25, 3),
    "comm/delay-leader-onboard": (25, 25, 3),
    "comm/loss": (20, 20, 12),  # the packet network in the SIMD lanes: the DSC consensus and decentralized schemes
    "comm/tdma": (10, 10, 6),
    "env/current": (12, 12, 12),  # currents in the SIMD lanes (constant, shear, Gauss-Markov; known or not)
    "env/sensor-and-actuator-faults": (15, 15, 0),
    "env/sensor-faults": (9, 9, 0),
    "env/sensor-faults-fdi": (6, 6, 0),
    "examples/custom-fleet": (2, 0, 0),  # a user-defined (expression) uncertainty: numpy only
    "examples/monte-carlo": (2, 2, 2),
    "examples/single-auv-ftc": (2, 2, 2),
    "examples/user-block": (2, 2, 1),  # a user block (generated kernel) beside a built-in scheme
    "thesis/3.7.1": (2, 2, 1),
    "thesis/3.7.2": (3, 3, 3),
    "thesis/3.7.3": (4, 4, 1),
    "thesis/3.7.4.1": (10, 10, 10),
    "thesis/3.7.4.1-literal": (10, 10, 10),
    "thesis/3.7.4.2": (6, 6, 6),
    "thesis/3.7.4.2-literal": (6, 6, 6),
    "thesis/3.7.4.3": (6, 6, 6),
    "thesis/3.7.4.4": (6, 6, 6),
    "thesis/4.3.1": (6, 6, 6),
    "thesis/4.3.2": (3, 3, 3),
    "thesis/4.3.3.1": (12, 12, 12),
    "thesis/4.3.3.2": (4, 4, 4),
    "thesis/4.3.3.3": (12, 12, 12),
    "thesis/4.3.3.4": (10, 10, 10),
}


def test_every_bundled_scenario_is_in_the_table() -> None:
    assert sorted(SUPPORT) == sorted(bundled_names()), "add the new bundled scenario to SUPPORT"


@pytest.mark.parametrize("name", sorted(SUPPORT))
def test_the_engines_support_what_they_supported(name: str) -> None:
    runs = all_runs(load_scenario(name))
    numba_why = [blocks.unsupported_reason(r.problem, r.integrator) for r in runs]
    simd_why = [simd_driver.unsupported_reason_many([r.problem], r.integrator) for r in runs]
    got = (len(runs), sum(w is None for w in numba_why), sum(w is None for w in simd_why))
    if got != SUPPORT[name]:
        refused = [f"{r.label} [{r.case}]: numba: {a}; simd: {b}" for r, a, b in zip(runs, numba_why, simd_why, strict=True)]
        pytest.fail(
            f"{name}: (runs, numba, simd) = {got}, the table says {SUPPORT[name]}; an engine that stops supporting a "
            "run is a regression (if support grew, update SUPPORT). Per run:\n" + "\n".join(refused)
        )
