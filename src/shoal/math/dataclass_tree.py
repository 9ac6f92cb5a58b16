"""Walk and rewrite trees of frozen dataclasses (controllers wrapping controllers wrapping graphs).

Controllers are frozen dataclasses whose fields may hold other dataclasses (a fault-tolerant
law wraps a healthy one) and, somewhere below, the communication graphs or the FDI model.
The network block, the fleet's lost-link masking and the on-board FDI each replace one kind
of leaf without knowing the controller's type; these two functions are that walk, once.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Mapping
from dataclasses import fields, is_dataclass, replace
from typing import Any, TypeVar

__all__ = ["instances_in", "parse_path", "replace_path", "replace_paths", "rewrite_leaves"]

T = TypeVar("T")


def _is_instance(obj: Any) -> bool:
    return is_dataclass(obj) and not isinstance(obj, type)


def rewrite_leaves(obj: Any, leaf: Callable[[str, Any], Any | None]) -> Any:
    """A copy of ``obj`` with every init field for which ``leaf(name, value)`` is not None replaced by it.

    Fields holding dataclasses are rewritten recursively; ``obj`` itself (the same object)
    is returned where nothing changes, so an untouched controller is never copied.

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Inner:
    ...     gain: float
    >>> @dataclass(frozen=True)
    ... class Outer:
    ...     inner: Inner
    ...     gain: float
    >>> rewrite_leaves(Outer(Inner(1.0), 2.0), lambda name, v: 10 * v if name == "gain" else None)
    Outer(inner=Inner(gain=10.0), gain=20.0)
    """
    if not _is_instance(obj):
        return obj
    changes: dict[str, Any] = {}
    for f in fields(obj):
        if not f.init:
            continue
        value = getattr(obj, f.name)
        new = leaf(f.name, value)
        if new is None and _is_instance(value):
            inner = rewrite_leaves(value, leaf)
            new = inner if inner is not value else None
        if new is not None:
            changes[f.name] = new
    return replace(obj, **changes) if changes else obj


def instances_in(obj: Any, cls: type[T], max_depth: int = 4) -> list[T]:
    """Every ``cls`` instance held by ``obj`` or its dataclass fields, to ``max_depth`` levels, each once, in field order."""
    out: list[T] = []
    seen: set[int] = set()

    def visit(node: Any, depth: int) -> None:
        if id(node) in seen or depth > max_depth:
            return
        seen.add(id(node))
        if isinstance(node, cls):
            out.append(node)
            return
        if _is_instance(node):
            for f in fields(node):
                visit(getattr(node, f.name, None), depth + 1)

    visit(obj, 0)
    return out


_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def parse_path(path: str) -> list[str | int]:
    """The steps of a dotted path with indices: ``"actuator.faults[0].onset"`` -> ``["actuator", "faults", 0, "onset"]``.

    Raises :class:`ValueError` naming the path where it is not of that form.

    Examples
    --------
    >>> parse_path("controller.gains.lambda1")
    ['controller', 'gains', 'lambda1']
    >>> parse_path("actuator.faults[1].severity")
    ['actuator', 'faults', 1, 'severity']
    """
    steps: list[str | int] = []
    pos = 0
    text = path.strip()
    while pos < len(text):
        if steps and text[pos] == ".":
            pos += 1
        m = _STEP.match(text, pos)
        if m is None or (m.group(1) is not None and steps and text[pos - 1] != "."):
            raise ValueError(f"{path!r} is not a dotted path (names and [index], e.g. 'actuator.faults[0].onset')")
        steps.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not steps or not isinstance(steps[0], str):
        raise ValueError(f"{path!r} is not a dotted path (names and [index], e.g. 'actuator.faults[0].onset')")
    return steps


def _where(done: list[str | int]) -> str:
    out = ""
    for s in done:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out or "the problem"


def _set(obj: Any, steps: list[str | int], value: Any, done: list[str | int], path: str) -> Any:
    if not steps:
        return value
    head, rest = steps[0], steps[1:]
    here = _where(done)
    if isinstance(head, int):
        if not isinstance(obj, (tuple, list)):
            raise ValueError(f"{path}: {here} is not a list (it is a {type(obj).__name__}); drop the [{head}]")
        if not -len(obj) <= head < len(obj):
            raise ValueError(f"{path}: {here} has {len(obj)} entries (indices 0..{len(obj) - 1}), not [{head}]")
        items = list(obj)
        items[head] = _set(items[head], rest, value, [*done, head], path)
        return type(obj)(items) if isinstance(obj, tuple) else items
    if obj is None:
        raise ValueError(f"{path}: {here} is not set in this problem (None), so it has no field {head!r}")
    if not _is_instance(obj):
        raise ValueError(f"{path}: {here} is a {type(obj).__name__}, which has no field {head!r}")
    names = [f.name for f in fields(obj) if f.init]
    if head not in names:
        close = difflib.get_close_matches(head, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"{path}: {here} ({type(obj).__name__}) has no field {head!r}{hint}; its fields: {', '.join(names)}")
    new = _set(getattr(obj, head), rest, value, [*done, head], path)
    return replace(obj, **{head: new})


def replace_path(obj: T, path: str, value: Any) -> T:
    """A copy of ``obj`` (a tree of frozen dataclasses, tuples and lists) with the field at ``path`` set to ``value``.

    Every dataclass on the way is rebuilt with :func:`dataclasses.replace`, so its own checks
    (``__post_init__``) see the new value.  Raises :class:`ValueError` naming the path and the
    step that does not exist (with the fields that do).

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Fault:
    ...     onset: float
    >>> @dataclass(frozen=True)
    ... class Stage:
    ...     faults: tuple[Fault, ...]
    >>> replace_path(Stage((Fault(1.0), Fault(2.0))), "faults[1].onset", 5.0)
    Stage(faults=(Fault(onset=1.0), Fault(onset=5.0)))
    """
    result: T = _set(obj, parse_path(path), value, [], path)
    return result


def replace_paths(obj: T, values: Mapping[str, Any]) -> T:
    """:func:`replace_path` for every ``path: value`` of ``values``, in order."""
    for path, value in values.items():
        obj = replace_path(obj, path, value)
    return obj
