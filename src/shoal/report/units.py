"""The unit of a dotted scenario key, read from the schema's field descriptions (``"End time (s)"``)."""

from __future__ import annotations

import re
import typing
from typing import Any, Final

from pydantic import BaseModel

#: Units a field description may end with, in parentheses; anything else there (``(Table 3.30)``) is no unit.
KNOWN_UNITS: Final = frozenset({"s", "m", "rad", "m/s", "rad/s", "1/s", "N", "N m", "bit/s", "bit", "packets", "kg", "m/s²"})
_TRAILING = re.compile(r"\(([^()]+)\)\s*$")


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (``Model | None``, ``list[Model]``, ...)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models(arg)]


def key_unit(dotted: str) -> str | None:
    """The unit of a dotted scenario key (``network.delay`` -> ``"s"``), or None when the schema names none.

    >>> key_unit("network.delay"), key_unit("faults[0].onset"), key_unit("controller.lambda1")
    ('s', 's', None)
    """
    from shoal.scenarios.schema import ScenarioSpec

    model: type[BaseModel] | None = ScenarioSpec
    field = None
    for part in re.sub(r"\[\d+\]", "", dotted).split("."):
        if model is None:
            return None
        field = model.model_fields.get(part)
        if field is None:
            return None
        found = _models(field.annotation)
        model = found[0] if found else None
    if field is None or not field.description:
        return None
    m = _TRAILING.search(field.description)
    return m.group(1) if m and m.group(1) in KNOWN_UNITS else None
