"""Turning pydantic validation errors into one-paragraph :class:`ScenarioError` messages."""

from __future__ import annotations

import difflib
import typing
from collections.abc import Iterable
from typing import Any

from pydantic import BaseModel, ValidationError

from shoal.errors import ScenarioError

#: At most this many problems of one file are spelled out in one message (the rest are counted).
MAX_PROBLEMS = 5
#: How alike a misspelt name must be to a known one to be suggested (:func:`difflib.get_close_matches`).
SUGGESTION_CUTOFF = 0.6


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'lambda1'?)"`` for the known name closest to ``name``, or ``""`` if none is close.

    Examples
    --------
    >>> did_you_mean("lamda1", ["lambda1", "lambda2", "epsilon"])
    " (did you mean 'lambda1'?)"
    >>> did_you_mean("zzz", ["lambda1"])
    ''
    """
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=SUGGESTION_CUTOFF)
    return f" (did you mean {close[0]!r}?)" if close else ""


def schema_model(annotation: Any) -> type[BaseModel] | None:
    """The one pydantic model inside ``annotation`` (``X``, ``X | None``, ``list[X]``, ``dict[str, X]``), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is dict:
        args = args[1:]
    models = {m for a in args if (m := schema_model(a)) is not None}
    return models.pop() if len(models) == 1 else None


#: pydantic's tags of the plain members of a union (``float | list[float]``): no scenario key has these names.
_PLAIN_TAGS = ("float", "int", "str", "bool", "none")


def _is_tag(part: Any) -> bool:
    """A pydantic tag of a union member (``list[...]``, ``literal[...]``, ``float``), not a key."""
    return isinstance(part, str) and ("[" in part or part.startswith(("literal", "function-")) or part in _PLAIN_TAGS)


def fields_at(model: type[BaseModel] | None, loc: tuple[Any, ...]) -> list[str]:
    """The keys allowed in the table at ``loc`` (a pydantic error location) of ``model``; [] where unknown."""
    node: type[BaseModel] | None = model
    skip_key = False  # the next string part is a free key of a dict[str, Model] table
    for part in loc:
        if node is None:
            return []
        if isinstance(part, int) or _is_tag(part):
            continue
        if skip_key:
            skip_key = False
            continue
        field = node.model_fields.get(str(part))
        if field is None:
            return []
        skip_key = typing.get_origin(field.annotation) is dict or any(
            typing.get_origin(a) is dict for a in typing.get_args(field.annotation)
        )
        node = schema_model(field.annotation)
    return [] if node is None or skip_key else list(node.model_fields)


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if _is_tag(part):
            continue  # pydantic's tag of a union member, not a key
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _reason(err: Any, model: type[BaseModel] | None, brief: bool = False) -> str:
    """What one pydantic error says, in the scenario's words (``brief``: without the fix for the common cases)."""
    if err["type"] == "extra_forbidden":
        loc = tuple(err["loc"])
        hint = did_you_mean(str(loc[-1]), fields_at(model, loc[:-1])) if loc else ""
        fix = "" if brief else "; remove it or check docs/scenarios.md for the allowed keys"
        return f"unknown key{hint or ' (misspelt?)'}{fix}"
    if err["type"] == "missing":
        return "required key is missing" + ("" if brief else "; add it")
    msg = str(err["msg"])
    given = err.get("input")
    if given is not None and not isinstance(given, dict):
        text = repr(given)
        msg += f" (got {text if len(text) <= 200 else text[:197] + '...'})"
    return msg


def validation_to_error(
    exc: ValidationError, source: str, prefix: str = "", model: type[BaseModel] | None = None
) -> ScenarioError:
    """Turn pydantic's errors into one :class:`ScenarioError` naming the first key and listing the others.

    ``model`` is the model that was validated (its keys are suggested for a misspelt one);
    at most :data:`MAX_PROBLEMS` problems are spelled out, the rest counted.
    """
    errs = exc.errors()
    first = errs[0]

    def full(err: Any) -> str:
        key = _loc(tuple(err["loc"]))
        if not prefix:
            return key
        sep = " " if prefix.endswith(":") else "."
        return f"{prefix}{sep}{key}" if key else prefix.rstrip(":")

    msg = _reason(first, model)
    # the other members of a union (e.g. a list or "zero") fail at a key above the first: not more problems
    first_key = _loc(tuple(first["loc"]))
    others = [e for e in errs[1:] if not first_key.startswith(_loc(tuple(e["loc"])))]
    shown = [f"{full(e) or '(top level)'}: {_reason(e, model, brief=True)}" for e in others[: MAX_PROBLEMS - 1]]
    if shown:
        msg += "; also " + "; ".join(shown)
    if len(others) > len(shown):
        msg += f" (and {len(others) - len(shown)} more problem(s))"
    return ScenarioError(msg, source=source, key=full(first) or None)
