"""Walk and rewrite trees of frozen dataclasses (controllers wrapping controllers wrapping graphs).

Controllers are frozen dataclasses whose fields may hold other dataclasses (a fault-tolerant
law wraps a healthy one) and, somewhere below, the communication graphs or the FDI model.
The network block, the fleet's lost-link masking and the on-board FDI each replace one kind
of leaf without knowing the controller's type; these two functions are that walk, once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields, is_dataclass, replace
from typing import Any, TypeVar

__all__ = ["instances_in", "rewrite_leaves"]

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
