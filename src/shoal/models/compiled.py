"""Make the model functions callable from numba-compiled code (imports numba lazily).

:func:`register_models` registers every function of the model modules with
``numba.extending.register_jitable(inline="always")``: the plain Python function is
left as it is (the numpy engine calls it), and a compiled kernel that calls it gets
the function's body inlined at numba-IR level, compiled with the kernel's own flags.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
from importlib import import_module
from pathlib import Path
from types import FunctionType, ModuleType
from typing import Any

#: The modules whose functions compiled engines may call.
MODEL_MODULES = (
    "shoal.models.ops",
    "shoal.models.fossen3",
    "shoal.models.fossen6",
    "shoal.models.uncertainty",
    "shoal.models.dsc",
    "shoal.models.consensus",
    "shoal.models.tracking",
    "shoal.models.faults",
    "shoal.models.link",
    "shoal.models.current",
    "shoal.models.navigation",
    "shoal.models.sensors",
)

_REGISTERED: set[str] = set()


def _functions(module: ModuleType) -> list[Any]:
    return [f for f in vars(module).values() if inspect.isfunction(f) and f.__module__ == module.__name__]


def register_modules(names: tuple[str, ...] | list[str]) -> None:
    """Register the functions of the modules ``names`` for inlining into compiled kernels (idempotent)."""
    from numba.extending import register_jitable

    for name in names:
        if name in _REGISTERED:
            continue
        for fn in _functions(import_module(name)):
            register_jitable(inline="always")(fn)
        _REGISTERED.add(name)


def register_models() -> None:
    """Register every function of :data:`MODEL_MODULES` (idempotent)."""
    register_modules(MODEL_MODULES)


@functools.cache
def separately_compiled(name: str) -> ModuleType:
    """A copy of the model module ``name`` whose every function is its own numba function (compiled once on its
    own, called, not inlined at numba-IR level; LLVM may still inline it), each calling the others' copies.

    For a large model whose functions call one another deep down (:mod:`shoal.models.fossen6`'s REMUS 100: its
    actuator forces, hull forces, Coriolis matrices and kinematics), numba-IR inlining of the whole tree into one
    kernel takes minutes to compile (4.5 min for ``remus_rates`` alone on AMD EPYC); compiled apart it takes
    seconds.  The copies are cached on disk by numba (``cache=True``) and share the originals' code, classes and
    constants; the original module is left as it is (the numpy engine and the inlining engines use it).  One copy
    per module and process: the kernels that call a module share its compiled functions.
    """
    import numba

    module = import_module(name)
    out = ModuleType(f"{name}[compiled apart]")
    shared = dict(vars(module))
    for fn in _functions(module):
        copy = FunctionType(fn.__code__, shared, fn.__name__, fn.__defaults__, fn.__closure__)
        copy.__qualname__, copy.__doc__ = fn.__qualname__, fn.__doc__
        shared[fn.__name__] = numba.njit(cache=True, error_model="numpy", nogil=True)(copy)
    out.__dict__.update(shared)
    return out


def compile_kernels(g: dict[str, Any], apart: dict[str, str], inlined: tuple[str, ...], kernels: tuple[str, ...]) -> None:
    """In an engine module's globals ``g``: bind each alias of ``apart`` to its model module compiled apart
    (:func:`separately_compiled`), then replace the ``inlined`` helpers (inlined at numba-IR level into their callers)
    and the ``kernels`` by their cached numba functions.  What the REMUS 100 kernels' builds share."""
    import numba

    for alias, name in apart.items():
        g[alias] = separately_compiled(name)
    for name in inlined:
        g[name] = numba.njit(cache=True, error_model="numpy", inline="always", nogil=True)(g[name])
    for name in kernels:
        g[name] = numba.njit(cache=True, error_model="numpy", nogil=True)(g[name])


def flat_row(p: tuple[Any, ...]) -> Any:
    """The numbers of a named tuple, nested ones flattened in field order, as one row of floats (a bool as 0 or 1, an
    int as a float): what a kernel is passed in place of the tuple (about 0.3 us a call, a nested named tuple about
    4 us), and rebuilds inside."""
    import numpy as np

    return np.array([float(x) for x in _leaves(p)], dtype=np.float64)


def _leaves(p: Any) -> list[Any]:
    return [y for x in p for y in _leaves(x)] if isinstance(p, tuple) else [p]


def source_fingerprint(names: tuple[str, ...] | list[str] = MODEL_MODULES) -> str:
    """A hash of the source files of the modules ``names`` (numba's cache does not see inlined callees)."""
    h = hashlib.sha256()
    for name in names:
        h.update(Path(str(import_module(name).__file__)).read_bytes())
    return h.hexdigest()[:16]
