"""shoal.models: the componentwise physics every engine executes, and the kernel-cache fingerprint."""

from __future__ import annotations

import ast
import inspect
from importlib import import_module
from pathlib import Path

import numpy as np
import pytest

from shoal.math.components import split, stack
from shoal.models import consensus, fossen3
from shoal.models.compiled import MODEL_MODULES, source_fingerprint
from shoal.vehicles import FleetModel, get_vehicle


def test_model_functions_are_inlinable_pure_arithmetic() -> None:
    """No *args (numba cannot inline them), no numpy calls: the same code runs in every engine."""
    for name in MODEL_MODULES:
        tree = ast.parse(inspect.getsource(import_module(name)))
        for node in ast.walk(tree):
            if isinstance(node, ast.Starred):
                raise AssertionError(f"{name}: *args at line {node.lineno}")
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                assert node.value.id not in ("np", "numpy", "math"), f"{name}: {node.value.id}.{node.attr}"


def test_fossen3_matches_the_matrix_forms() -> None:
    rng = np.random.default_rng(3)
    v = get_vehicle("thesis-model-2")
    fleet = FleetModel((v, get_vehicle("cybership2")))
    p = fleet.params
    nu, w = rng.normal(size=(5, 2, 3)), rng.normal(size=(5, 2, 3))
    got = stack(*fossen3.coriolis_times(p, *split(nu), *split(w)))
    for k, veh in enumerate(fleet.vehicles):
        for b in range(5):
            np.testing.assert_allclose(got[b, k], veh.coriolis(nu[b, k]) @ w[b, k], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(
                stack(*fossen3.damping_times(p, *split(nu), *split(w)))[b, k], veh.damping_matrix(nu[b, k]) @ w[b, k], rtol=1e-12
            )
    tau = stack(*fossen3.inverse_dynamics(p, *split(nu), *split(w)))
    np.testing.assert_allclose(stack(*fossen3.body_acceleration(p, *split(nu), *split(tau))), w, rtol=1e-9, atol=1e-9)
    n = split(nu)
    power = np.einsum("...i,...i", nu, stack(*fossen3.coriolis_times(p, *n, *n)))
    np.testing.assert_allclose(power, 0.0, atol=1e-9)  # nu^T C(nu) nu = 0: C does no work


def test_vector_factors_at_zero_and_away() -> None:
    g, h = consensus.vector_factors(0.0, 0.0, 0.0, 0.5)
    assert g == pytest.approx(2.0) and np.isfinite(h)
    e = np.array([0.3, -1.2, 0.4])
    g, h = consensus.vector_factors(*e, 0.5)
    n = np.linalg.norm(e)
    assert g == pytest.approx(1 / (n + 0.5), rel=1e-15)
    assert h == pytest.approx(1 / (n * (n + 0.5) ** 2), rel=1e-14)


def _probe() -> None:  # a function whose numba cache location is this file's __pycache__
    pass


def test_kernel_cache_dropped_when_the_models_change(tmp_path: Path) -> None:
    pytest.importorskip("numba")
    from shoal.sim.engines import kernel_cache

    stamp = kernel_cache._stamp_path(_probe)
    cache_dir = stamp.parent
    cache_dir.mkdir(parents=True, exist_ok=True)
    fake = cache_dir / f"{stamp.name.split('.')[0]}._probe-1.py311.nbi"
    try:
        stamp.write_text("not-the-fingerprint")
        fake.write_bytes(b"")
        assert kernel_cache.stamp_stale(_probe)
        kernel_cache.drop_if_models_changed(_probe)
        assert not fake.exists()
        assert stamp.read_text() == source_fingerprint()
        assert not kernel_cache.stamp_stale(_probe)
        fake.write_bytes(b"")
        kernel_cache.drop_if_models_changed(_probe)  # unchanged models: the cache stays
        assert fake.exists()
    finally:
        fake.unlink(missing_ok=True)
        stamp.unlink(missing_ok=True)


def _engine_imports(module: str) -> set[str]:
    """The kernel modules of shoal.sim.engines that ``module``'s source imports (its machinery left out)."""
    import ast
    from importlib import import_module

    tree = ast.parse(Path(str(import_module(module).__file__)).read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module is not None:
            names = [node.module] if node.module != "shoal.sim.engines" else [f"shoal.sim.engines.{a.name}" for a in node.names]
            out |= {n for n in names if n.startswith("shoal.sim.engines.")}
    return out - {"shoal.sim.engines.kernel_cache", "shoal.sim.engines.build_once"}


@pytest.mark.parametrize(
    ("module", "reads"),
    [("shoal.sim.engines.scalar_kernel", "shoal.sim.engines.kernel_tables"),
     ("shoal.sim.engines.simd", "shoal.sim.engines.kernel_tables"),
     ("shoal.sim.engines.scalar_network", "shoal.sim.engines.kernel_tables"),
     ("shoal.sim.engines.remus_network", "shoal.sim.engines.kernel_tables"),
     ("shoal.sim.engines.remus_navigation", "shoal.sim.engines.remus_plant")],
)  # fmt: skip
def test_kernel_cache_fingerprint_covers_every_kernel_module_read(module: str, reads: str) -> None:
    # numba's cache sees a kernel's own file only: the constants and functions it reads from other kernel
    # modules (layout, kernel_tables, scalar_network, scalar_onboard), directly or through them, must be hashed
    from shoal.sim.engines.kernel_cache import CALLED_MODULES

    seen, todo = set(), [module]
    while todo:
        for m in _engine_imports(todo.pop()) - seen:
            seen.add(m)
            todo.append(m)
    seen.discard(module)
    assert reads in seen  # the walk finds what the module is known to read
    assert seen <= set(CALLED_MODULES[module]), sorted(seen - set(CALLED_MODULES[module]))
