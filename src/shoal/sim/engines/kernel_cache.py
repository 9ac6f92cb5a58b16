"""numba's on-disk cache of the compiled kernels: is it warm, and is it still valid.

numba keys a cached kernel on its own source file only; the :mod:`shoal.models`
functions inlined into it are not seen.  :func:`drop_if_models_changed` keeps a
fingerprint of the model sources next to the cache and deletes the cached kernels
of a module when the fingerprint changes, so an edited model function is never run
from a stale compiled copy.  The fingerprint of a kernel module also covers the other
modules its kernels call or read (:data:`CALLED_MODULES`: the records the scalar
kernel builds, the constants, the network and on-board kernels).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: The default kernels: (module, entry function) of the scalar and SIMD engines.
DEFAULT_KERNELS = (("shoal.sim.engines.scalar_kernel", "_k_run"), ("shoal.sim.engines.simd", "_k_many"))

#: Kernel modules whose compiled functions, constants or records the kernels of a module use (compiled into its cache).
CALLED_MODULES: dict[str, tuple[str, ...]] = {
    "shoal.sim.engines.scalar_kernel": (
        "shoal.sim.engines.layout",
        "shoal.sim.engines.kernel_tables",
        "shoal.sim.engines.scalar_records",
        "shoal.sim.engines.scalar_network",
        "shoal.sim.engines.scalar_onboard",
    ),
    "shoal.sim.engines.simd": (
        "shoal.sim.engines.layout",
        "shoal.sim.engines.kernel_tables",
        "shoal.sim.engines.simd_network",
        "shoal.sim.engines.scalar_network",
    ),
    "shoal.sim.engines.scalar_steps": (
        "shoal.sim.engines.scalar_kernel",
        "shoal.sim.engines.scalar_records",
        "shoal.sim.engines.layout",
        "shoal.sim.engines.kernel_tables",
        "shoal.sim.engines.scalar_network",
        "shoal.sim.engines.scalar_onboard",
    ),
    # the path-following guidance and autopilots, compiled apart (not model modules: the guidance checks paths with numpy)
    "shoal.sim.engines.remus_control": ("shoal.models.guidance", "shoal.models.autopilots"),
    "shoal.sim.engines.remus_plant": ("shoal.models.remus_fdi",),
    # the 6-DOF sensors and navigation filter (compiled apart), the plant's model row (inlined into the prediction)
    "shoal.sim.engines.remus_navigation": (
        "shoal.models.navigation6",
        "shoal.models.sensors6",
        "shoal.sim.engines.remus_plant",
    ),
    # the network functions the scalar kernel and the path-following exchange call (compiled apart, cached apart)
    "shoal.sim.engines.scalar_network": ("shoal.sim.engines.layout", "shoal.sim.engines.kernel_tables"),
    "shoal.sim.engines.remus_network": (
        "shoal.sim.engines.scalar_network",
        "shoal.sim.engines.layout",
        "shoal.sim.engines.kernel_tables",
    ),
}


def _fingerprint(fn: Callable[..., Any]) -> str:
    from shoal.models.compiled import MODEL_MODULES, source_fingerprint

    return source_fingerprint((*MODEL_MODULES, *CALLED_MODULES.get(str(getattr(fn, "__module__", "")), ())))


def _cache_file(fn: Callable[..., Any]) -> Any:
    from numba.core.caching import FunctionCache

    return FunctionCache(fn)._cache_file


def kernels_cached() -> bool:
    """True if numba's disk cache holds the default kernels (the next run loads, not compiles, them).

    False when numba is not installed.  Imports numba (about 0.3 s), compiles nothing.
    """
    if importlib.util.find_spec("numba") is None:
        return False
    from importlib import import_module

    for module, name in DEFAULT_KERNELS:
        mod = import_module(module)
        fn = getattr(mod, name)
        fn = getattr(fn, "py_func", fn)
        if stamp_stale(fn):
            return False
        if not Path(_cache_file(fn)._index_path).exists():
            return False
    return True


def _stamp_path(fn: Callable[..., Any]) -> Path:
    cf = _cache_file(fn)
    return Path(cf._cache_path) / f"{Path(cf._index_name).name.split('.')[0]}.shoal-models.stamp"


def stamp_stale(fn: Callable[..., Any]) -> bool:
    """True if the model sources changed since the cached kernels of ``fn``'s module were compiled."""
    path = _stamp_path(fn)
    return not path.exists() or path.read_text().strip() != _fingerprint(fn)


def drop_if_models_changed(fn: Callable[..., Any]) -> None:
    """Delete the cached kernels of ``fn``'s module if the model sources changed; record the fingerprint."""
    if not stamp_stale(fn):
        return
    cf = _cache_file(fn)
    cache_dir = Path(cf._cache_path)
    stem = Path(cf._index_name).name.split(".")[0]  # the module's name, e.g. "scalar_kernel"
    for f in cache_dir.glob(f"{stem}.*.nb[ic]"):
        try:
            f.unlink()
        except OSError:  # pragma: no cover - another process removed it
            pass
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        _stamp_path(fn).write_text(_fingerprint(fn))
    except OSError:  # pragma: no cover - read-only cache dir: numba does not cache there either
        pass


def on_disk(fn: Callable[..., Any]) -> bool:
    """Whether numba's disk cache holds the kernel ``fn`` (a plain function, not yet compiled) for this source and the
    sources it calls (:func:`stamp_stale`): the next build loads it in a fraction of a second.  Reads the cache's
    index, compiles nothing; True if numba's internals moved (rather than announce a wait that may not come)."""
    try:
        return not stamp_stale(fn) and bool(_cache_file(fn)._load_index())
    except Exception:
        return True
