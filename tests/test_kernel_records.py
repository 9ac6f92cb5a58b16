"""The compiled scalar kernels take a few named records, compile once per structure, and give the same numbers.

``_k_run``, ``_k_batch`` and the generated block kernel take named tuples (``Stepper``,
``LeaderSamples``, ``Laws``, ``Model``, ``Reports``, ``Actuators``, ``Records``): numba types a
record by its fields, so problems of another size, controller, gain or fault list run on the
kernel compiled for the first one (a new signature would be a recompilation every call of a
new problem).  The batch kernel builds each problem's records from the stacked ones; its
numbers must equal the single-run kernel's to the bit.
"""

from __future__ import annotations

import dataclasses
import inspect
import re

import numpy as np
import pytest

from shoal.control import ConsensusDSC, ConsensusGains, DSCGains
from shoal.control.fault_tolerant import FaultTolerantDSC
from shoal.control.model_dependent import ModelDependentTracking
from shoal.control.schemes import DecentralizedDSC
from shoal.faults import ActuatorFault, ActuatorLimits, FaultyActuators, FDIModel, FDIReport
from shoal.formation.offsets import thesis_formation
from shoal.formation.reference import Reference
from shoal.graphs import ring
from shoal.models.fossen3 import DOF
from shoal.sim import FleetPlant, FleetProblem, rk4
from shoal.vehicles import FleetModel, ThesisUncertainty, get_vehicle

pytest.importorskip("numba")

from shoal.sim.batch import simulate_batch
from shoal.sim.engines import codegen, kernel_cache, layout, scalar, scalar_kernel

FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader")
REF = Reference.from_text("10*sin(t/8)", "t/3", "pi/6")
#: The most arguments a kernel may take (the records, the network and on-board tables, a few numbers).
MAX_ARGS = 12


def _problem(n: int, kind: str, seed: int, faults: bool = False) -> FleetProblem:
    fleet = FleetModel(tuple(get_vehicle(("thesis-model-1", "thesis-model-2", "cybership2")[k % 3]) for k in range(n)))
    sigma = np.array(thesis_formation(n).offsets)
    unc = ThesisUncertainty(scale=0.5 + 0.1 * seed)
    gains = DSCGains.uniform(1.8 + 0.1 * seed, 2.9, 10.0, n)
    if kind == "consensus":
        ctrl: object = ConsensusDSC(fleet, gains, unc, ring(n), ConsensusGains(2.0, 4.0, 0.1), sigma, scheme="semi_desired")
    elif kind == "decentralized":
        beta, alpha = thesis_formation(n).polar(np.pi / 6)
        ctrl = DecentralizedDSC(fleet, gains, unc, beta, alpha)
    else:
        g = ring(n)
        ctrl = ModelDependentTracking(fleet, g, g, g, sigma)
    prob = FleetProblem(FleetPlant(fleet, unc), ctrl, REF, sigma + np.random.default_rng(seed).normal(size=(n, DOF)),  # type: ignore[arg-type]
                        np.zeros((n, DOF)), 1.5, sigma)  # fmt: skip
    if not faults:
        return prob
    limits = ActuatorLimits(np.tile([-60.0, -40.0, -15.0], (n, 1)), np.tile([60.0, 40.0, 15.0], (n, 1)))
    faults = (ActuatorFault(1, (0, 1), "loe", 0.5, 0.6), ActuatorFault(2, (2,), "lock", 0.7, 0.0))
    acts = FaultyActuators(n, faults, "body", limits)
    ftc = FaultTolerantDSC(prob.controller, FDIModel(n, (FDIReport(1, 0.9, (0.6, 0.6, 0.6)),)))  # type: ignore[arg-type]
    return dataclasses.replace(prob, controller=ftc, actuator=acts)


PROBLEMS = (
    _problem(6, "consensus", 0),
    _problem(4, "decentralized", 1, faults=True),
    _problem(5, "model_dependent", 2),
    _problem(7, "consensus", 3, faults=True),
)


def _ideal(signatures: list[tuple[object, ...]]) -> list[tuple[object, ...]]:
    """The signatures of the ideal loop: no network, nothing on board (the last two arguments None)."""
    return [s for s in signatures if str(s[-1]) == "none" and str(s[-2]) == "none"]


def test_the_kernels_take_a_few_named_records() -> None:
    for fn in (scalar._k_run, scalar._k_batch):
        py = getattr(fn, "py_func", fn)
        assert len(inspect.signature(py).parameters) <= MAX_ARGS, py.__name__
    # the generated block evaluation takes scalar._k_control's arguments (the loop is _k_run's own source)
    law = re.search(r"\ndef _k_control\(([^)]*)\)", codegen._CONTROL)
    assert law is not None
    assert law.group(1).split(", ") == list(
        inspect.signature(getattr(scalar._k_control, "py_func", scalar._k_control)).parameters
    )
    for rec in (scalar.Stepper, scalar.LeaderSamples, scalar.Laws, scalar.Model, scalar.Actuators, scalar.Records):
        assert len(rec._fields) <= MAX_ARGS, rec.__name__
    assert (layout.COL_NU, layout.COL_XC) == (DOF, 2 * DOF)


def test_the_scalar_module_reaches_the_kernel_functions_where_they_are_compiled() -> None:
    # numba compiles each kernel function in its own module's namespace (scalar_kernel); scalar forwards to it,
    # the generated block kernels import the time loop's names from it and its cache fingerprint is its own
    for name in (*scalar_kernel._JITTED, "_k_batch"):
        assert getattr(scalar, name) is getattr(scalar_kernel, name), name
    with pytest.raises(AttributeError, match="has no attribute '_k_nope'"):
        scalar._k_nope  # noqa: B018
    assert codegen.KERNEL_MODULE == scalar_kernel.__name__ == kernel_cache.DEFAULT_KERNELS[0][0]
    assert f"from {scalar_kernel.__name__} import " in codegen._HEADER.format(block="b", modules=(), imports="", loop_names="x")
    assert scalar.Laws is scalar_kernel.Laws and scalar.simulate_fast.__module__ == scalar.__name__


def test_problems_of_another_size_and_controller_reuse_the_compiled_kernel() -> None:
    kernel = scalar._build_kernel()
    first = scalar.simulate_fast(PROBLEMS[0], rk4(0.01), 5, 1e6)
    assert first is not None and first.status == "ok"
    after_first = set(kernel.signatures)
    assert len(_ideal(kernel.signatures)) == 1
    for p in PROBLEMS[1:]:
        r = scalar.simulate_fast(p, rk4(0.01), 5, 1e6)
        assert r is not None and r.status == "ok"
    assert set(kernel.signatures) == after_first, "a problem of the same structure compiled the kernel again"


def test_the_batch_kernel_builds_each_problems_records_and_equals_the_scalar_kernel_to_the_bit() -> None:
    got = simulate_batch(PROBLEMS, rk4(0.01), record_every=5, throughput=False)
    batch = scalar._build_batch_kernel()
    compiled = set(batch.signatures)
    again = simulate_batch(PROBLEMS[::-1], rk4(0.01), record_every=5, throughput=False)
    assert set(batch.signatures) == compiled and len(compiled) == 1
    for p, a, b in zip(PROBLEMS, got, again[::-1], strict=True):
        one = scalar.simulate_fast(p, rk4(0.01), 5, 1e6)
        assert one is not None
        for f in FIELDS:
            assert np.array_equal(getattr(one, f), getattr(a, f)), f
            assert np.array_equal(getattr(a, f), getattr(b, f)), f
        assert a.run_metadata == one.run_metadata
