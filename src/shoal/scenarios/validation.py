"""Turning pydantic validation errors into one-paragraph :class:`ScenarioError` messages."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from shoal.errors import ScenarioError


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, str) and ("[" in part or part.startswith(("literal", "function-"))):
            continue  # pydantic's tag of a union member, not a key
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def validation_to_error(exc: ValidationError, source: str, prefix: str = "") -> ScenarioError:
    """Turn the first pydantic error into a one-paragraph :class:`ScenarioError`."""
    errs = exc.errors()
    first = errs[0]
    key = _loc(tuple(first["loc"]))
    if prefix:
        sep = " " if prefix.endswith(":") else "."
        key = f"{prefix}{sep}{key}" if key else prefix.rstrip(":")
    msg = str(first["msg"])
    if first["type"] == "extra_forbidden":
        msg = "unknown key (misspelt?); remove it or check docs/scenarios.md for the allowed keys"
    elif first["type"] == "missing":
        msg = "required key is missing; add it"
    else:
        given = first.get("input")
        if given is not None and not isinstance(given, dict):
            msg += f" (got {given!r})"
    # the other members of a union (e.g. a list or "zero") fail at a key above the first: not more problems
    first_key = _loc(tuple(first["loc"]))
    others = [e for e in errs[1:] if not first_key.startswith(_loc(tuple(e["loc"])))]
    more = f" (and {len(others)} more problem(s))" if others else ""
    return ScenarioError(msg + more, source=source, key=key or None)
