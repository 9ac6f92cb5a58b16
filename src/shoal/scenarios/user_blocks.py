"""User controllers named by a scenario file: ``[[schemes]] block = "FILE.py:Class"`` or ``"pkg.module:Class"``.

Loading such a scenario runs the user's code (the module is imported, the class
instantiated); nothing is imported unless a ``block`` key names it.

A file block is imported under a module name unique to its resolved path and
content (``shoal_user_block_<stem>_<hash>``) and registered in ``sys.modules``
under that name: the generated kernel module of the compiled engine
(:mod:`shoal.sim.engines.codegen`) imports the block's ``step``, ``send`` and
parameter class by module name and qualname, so the module must be importable
by name in the process that runs it.  Editing the file gives a new name (and a
new kernel), never a stale module; no generic name (the file's stem) is taken.

The class is instantiated by its dataclass field names (or ``__init__``
parameter names): the names of :data:`CONTEXT_FIELDS` are filled from the
scenario, the rest from the entry's ``params``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import inspect
import re
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from shoal.errors import ScenarioError

#: Prefix of the module names file blocks are imported under.
MODULE_PREFIX = "shoal_user_block_"

#: The fields a block class may declare that are filled from the scenario (not from ``params``).
CONTEXT_FIELDS: dict[str, str] = {
    "fleet": "the fleet model (FleetModel) of [fleet]",
    "sigma": "the formation offsets (N, 3) of [formation]",
    "graph": "the communication graph (CommGraph) of [graph] or the entry's graph",
    "reference": "the virtual leader (Reference) of [reference]",
    "uncertainty": "the uncertainty bound model of [uncertainty]",
    "scheme": "the entry's id",
}

#: What an instance must have to run as a controller (the controller protocol, shoal.control.base.Controller).
PROTOCOL = ("initial_state", "control", "scheme", "n_states")

#: Held while a file block is looked up and imported: two threads loading one scenario get one module.
_IMPORT_LOCK = threading.Lock()

_ID = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")
_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class BlockRef:
    """A parsed ``block`` value: a file (``is_file``) or a module, and the class name."""

    target: str
    cls: str
    is_file: bool


def valid_id(value: str) -> bool:
    """True if ``value`` may be the id of a block scheme (a letter or ``_``, then letters, digits, ``_``, ``-``)."""
    return bool(_ID.match(value))


def parse_ref(value: str) -> BlockRef:
    """Split ``"FILE.py:Class"`` / ``"pkg.module:Class"``; a malformed value is a ``ValueError`` saying the form."""
    target, sep, cls = value.rpartition(":")
    form = "give 'FILE.py:Class' (a file next to the scenario) or 'package.module:Class'"
    if not sep or not target or not cls.isidentifier():
        raise ValueError(f"block {value!r} is not of the form FILE.py:Class or package.module:Class; {form}")
    if target.endswith(".py"):
        return BlockRef(target, cls, True)
    if not _MODULE.match(target):
        raise ValueError(f"block {value!r}: {target!r} is neither a .py file nor a module name; {form}")
    return BlockRef(target, cls, False)


def scenario_folder(source: str) -> Path | None:
    """The folder of the scenario ``source`` (a file, or a bundled name); None when it has none."""
    path = Path(source)
    if path.is_file():
        return path.resolve().parent
    from importlib import resources

    from shoal.scenarios.loader import BUNDLED_PACKAGE

    group, _, name = source.partition("/")
    if not name or path.suffix:
        return None
    try:
        res = resources.files(BUNDLED_PACKAGE).joinpath(group)
        return Path(str(res)) if res.joinpath(f"{name}.toml").is_file() else None
    except (ModuleNotFoundError, OSError, ValueError):  # pragma: no cover - a broken install
        return None


def resolve_files(raw: dict[str, Any], source: str) -> dict[str, Any]:
    """``raw`` with every relative ``schemes[k].block`` file made absolute (relative to the scenario's folder).

    Done when the file is read, so that sweeps, tolerance studies and ``--set``, which validate the
    mapping again under another origin, import the same file.  Imports nothing.
    """
    schemes = raw.get("schemes")
    folder = scenario_folder(source)
    if folder is None or not isinstance(schemes, list):
        return raw
    entries = []
    for entry in schemes:
        value = entry.get("block") if isinstance(entry, dict) else None
        if isinstance(value, str):
            target, sep, cls = value.rpartition(":")
            if sep and target.endswith(".py") and not Path(target).is_absolute():
                entry = {**entry, "block": f"{(folder / target).resolve()}:{cls}"}
        entries.append(entry)
    return {**raw, "schemes": entries}


def _fail(msg: str, source: str, key: str) -> ScenarioError:
    return ScenarioError(msg, source=source, key=key)


def _why(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".rstrip(": ").replace("\n", " ")


def _import_file(path: Path, source: str, key: str) -> ModuleType:
    """Import the file ``path`` under its unique name (once per process), registered in ``sys.modules``."""
    data = path.read_bytes()
    digest = hashlib.sha256(str(path).encode() + b"\0" + data).hexdigest()[:16]
    stem = re.sub(r"\W", "_", path.stem)[:40]
    name = f"{MODULE_PREFIX}{stem}_{digest}"
    with _IMPORT_LOCK:
        mod = sys.modules.get(name)
        return mod if mod is not None else _exec_file(name, path, source, key)


def _exec_file(name: str, path: Path, source: str, key: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover - a .py file always has a loader
        raise _fail(f"cannot import {path.name}", source, key)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # before executing it: dataclasses and the kernel look the module up by name
    try:
        spec.loader.exec_module(mod)
    except (Exception, SystemExit) as exc:
        del sys.modules[name]
        raise _fail(f"importing {path.name} failed: {_why(exc)}; fix the file", source, key) from None
    return mod


def _module(ref: BlockRef, source: str, key: str) -> ModuleType:
    if ref.is_file:
        path = Path(ref.target)
        if not path.is_absolute():
            folder = scenario_folder(source)
            path = (folder / path) if folder is not None else path
        path = path.resolve()
        if not path.is_file():
            raise _fail(
                f"no such block file {str(path)!r}; give the path of a .py file relative to the scenario file's folder",
                source,
                key,
            )
        return _import_file(path, source, key)
    try:
        return importlib.import_module(ref.target)
    except (Exception, SystemExit) as exc:
        raise _fail(
            f"cannot import module {ref.target!r}: {_why(exc)}; install it or put it on PYTHONPATH", source, key
        ) from None


def load_class(value: str, source: str, key: str) -> type:
    """The class a ``block`` value names, its module imported (this runs the user's code)."""
    try:
        ref = parse_ref(value)
    except ValueError as exc:
        raise _fail(str(exc), source, key) from None
    mod = _module(ref, source, key)
    cls = getattr(mod, ref.cls, None)
    if not inspect.isclass(cls):
        where = Path(ref.target).name if ref.is_file else ref.target
        classes = sorted(n for n, v in vars(mod).items() if inspect.isclass(v) and v.__module__ == mod.__name__)
        have = f"its classes are {', '.join(classes)}" if classes else "it defines no class"
        what = "is not a class" if cls is not None else "not found"
        raise _fail(f"{ref.cls!r} {what} in {where}; {have}", source, key)
    return cls


def _fields(cls: type) -> dict[str, bool]:
    """The constructor's keyword names of ``cls`` and whether each is required."""
    if dataclasses.is_dataclass(cls):
        return {
            f.name: f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            for f in dataclasses.fields(cls)
            if f.init
        }
    params = list(inspect.signature(cls).parameters.values())
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return {p.name: p.default is inspect.Parameter.empty for p in params if p.kind in kinds}


def _value(v: Any) -> Any:
    """A TOML value as a block parameter: a (nested) list of numbers becomes a float array, the rest stays."""
    if isinstance(v, list) and v:
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            return v
        return arr if arr.dtype == np.float64 else v
    return v


def construct(cls: type, params: Mapping[str, Any], context: Mapping[str, Any], source: str, prefix: str) -> Any:
    """An instance of ``cls``: its fields named in :data:`CONTEXT_FIELDS` from ``context``, the rest from ``params``.

    ``prefix`` is the entry's key (``schemes[K]``); errors name ``{prefix}.params.NAME`` or ``{prefix}.block``.
    """
    _check_protocol(cls, cls.__name__, source, prefix, PROTOCOL[:2])  # the methods first: before any params
    try:
        fields = _fields(cls)
    except (TypeError, ValueError):
        why = f"cannot read the parameters of {cls.__name__}; give it a dataclass or an __init__"
        raise _fail(why, source, f"{prefix}.block") from None
    own = [n for n in fields if n not in CONTEXT_FIELDS]
    for name in params:
        if name in CONTEXT_FIELDS and name in fields:
            why = f"{name} is filled from the scenario ({CONTEXT_FIELDS[name]}); remove it from params"
            raise _fail(why, source, f"{prefix}.params.{name}")
        if name not in fields:
            valid = f"its parameters are {', '.join(own)}" if own else "it takes no parameters"
            raise _fail(f"{cls.__name__} has no parameter {name!r}; {valid}", source, f"{prefix}.params.{name}")
    missing = [n for n, req in fields.items() if req and n not in params and n not in CONTEXT_FIELDS]
    if missing:
        why = f"{cls.__name__} needs {missing[0]}; give it in params = {{ {missing[0]} = ... }}"
        raise _fail(why, source, f"{prefix}.params.{missing[0]}")
    kwargs = {n: context[n] for n in fields if n in CONTEXT_FIELDS}
    kwargs.update({n: _value(v) for n, v in params.items()})
    try:
        obj = cls(**kwargs)
    except Exception as exc:
        raise _fail(f"{cls.__name__}(...) failed: {_why(exc)}; fix params or the class", source, f"{prefix}.params") from None
    _check_protocol(obj, cls.__name__, source, prefix, PROTOCOL)
    return obj


def _check_protocol(obj: Any, name: str, source: str, prefix: str, names: tuple[str, ...]) -> None:
    lacks = [n for n in names if not hasattr(obj, n) or (n in PROTOCOL[:2] and not callable(getattr(obj, n)))]
    if lacks:
        raise _fail(
            f"{name} is not a controller: it has no {lacks[0]} (a controller has {', '.join(PROTOCOL)}; docs/blocks.md)",
            source,
            f"{prefix}.block",
        )


def check_runs(ctrl: Any, eta0: Any, nu0: Any, lp: Any, lv: Any, la: Any, source: str, key: str) -> None:
    """Evaluate ``initial_state`` and ``control`` once at t = 0, so that a block that raises fails at load time.

    Errors name ``key`` (the entry's ``block``) with the exception's type and message.
    """
    n = eta0.shape[0]
    name = type(ctrl).__name__
    try:
        xc = np.asarray(ctrl.initial_state(eta0, nu0, lp, lv), dtype=float)
        if xc.shape != (n, int(ctrl.n_states)):
            raise ValueError(f"initial_state returned shape {xc.shape}, expected ({n}, {int(ctrl.n_states)})")
        out = ctrl.control(eta0, nu0, xc, lp, lv, la, 0.0)
        tau = np.asarray(getattr(out, "tau", None), dtype=float)
        if tau.shape != (n, 3):
            raise ValueError(f"control returned tau of shape {tau.shape}, expected ({n}, 3)")
    except Exception as exc:
        raise _fail(f"{name} fails at t = 0: {_why(exc)}; fix the block or its params", source, key) from None
