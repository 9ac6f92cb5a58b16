"""Read, validate and expand scenario files.

``load_scenario("thesis/3.7.2")`` reads a bundled scenario,
``load_scenario("my.toml")`` a file.  Errors become :class:`ScenarioError`
naming the file, the dotted key and the fix.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from shoal.errors import ScenarioError
from shoal.scenarios.schema import CaseEntry, ScenarioSpec
from shoal.scenarios.validation import validation_to_error

BUNDLED_PACKAGE = "shoal.scenarios.data"


@dataclass(frozen=True)
class CaseSpec:
    """One case of a scenario: its label and fully resolved spec."""

    label: str
    description: str
    spec: ScenarioSpec


@dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario and its expanded cases."""

    source: str
    raw: dict[str, Any]
    spec: ScenarioSpec
    cases: tuple[CaseSpec, ...]

    @property
    def name(self) -> str:
        """Scenario name."""
        return self.spec.scenario.name


def bundled_names() -> list[str]:
    """Names of the bundled scenarios, e.g. ``thesis/3.7.2``."""
    root = resources.files(BUNDLED_PACKAGE)
    names: list[str] = []
    for group in sorted(root.iterdir(), key=lambda p: p.name):
        if group.is_dir() and not group.name.startswith("_"):
            for f in sorted(group.iterdir(), key=lambda p: p.name):
                if f.name.endswith(".toml"):
                    names.append(f"{group.name}/{f.name[:-5]}")
    return sorted(names, key=_natural_key)


def _natural_key(name: str) -> list[Any]:
    import re

    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def _read_text(source: str) -> tuple[str, str]:
    path = Path(source)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(
                "no such scenario file; give the path of an existing .toml file, or a bundled name (see `shoal list`)",
                source=source,
            )
        return path.read_text(encoding="utf-8"), str(path)
    group, _, name = source.partition("/")
    res = resources.files(BUNDLED_PACKAGE).joinpath(group, f"{name}.toml")
    if not name or not res.is_file():
        raise ScenarioError(
            f"unknown scenario {source!r}; give a .toml path or one of the bundled names (see `shoal list`)",
            source=source,
        )
    return res.read_text(encoding="utf-8"), source


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text, turning syntax errors into :class:`ScenarioError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}; fix the syntax at that line", source=source) from None


def set_dotted(data: dict[str, Any], dotted: str, value: Any, *, source: str, where: str) -> None:
    """Set ``data[a][b][c] = value`` for ``dotted = 'a.b.c'`` (creating tables)."""
    parts = dotted.split(".")
    if not all(parts):
        raise ScenarioError(f"malformed dotted key {dotted!r}; use e.g. 'controller.lambda1'", source=source, key=where)
    node = data
    for p in parts[:-1]:
        nxt = node.get(p)
        if nxt is None:
            nxt = {}
            node[p] = nxt
        if not isinstance(nxt, dict):
            raise ScenarioError(f"{p!r} is not a table, cannot set {dotted!r}", source=source, key=where)
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def validate(raw: dict[str, Any], source: str, prefix: str = "") -> ScenarioSpec:
    """Validate a raw mapping as a :class:`ScenarioSpec`."""
    try:
        return ScenarioSpec.model_validate(raw)
    except ValidationError as exc:
        raise validation_to_error(exc, source, prefix) from None


def expand_cases(raw: dict[str, Any], source: str) -> tuple[CaseSpec, ...]:
    """Apply every ``[[cases]]`` entry's dotted overrides to the base scenario."""
    base = {k: v for k, v in raw.items() if k != "cases"}
    entries = raw.get("cases") or []
    if not entries:
        return (CaseSpec("", "", validate(base, source)),)
    out: list[CaseSpec] = []
    for k, entry in enumerate(entries):
        try:
            case = CaseEntry.model_validate(entry)
        except ValidationError as exc:
            raise validation_to_error(exc, source, f"cases[{k}]") from None
        data = copy.deepcopy(base)
        for dotted, value in case.set.items():
            set_dotted(data, dotted, value, source=source, where=f"cases[{k}].set.{dotted}")
        try:
            spec = ScenarioSpec.model_validate(data)
        except ValidationError as exc:
            raise validation_to_error(exc, source, f"cases[{k}] (label {case.label!r}) sets a bad value:") from None
        out.append(CaseSpec(case.label, case.description, spec))
    labels = [c.label for c in out]
    if len(set(labels)) != len(labels):
        raise ScenarioError("case labels must be unique", source=source, key="cases")
    return tuple(out)


def load_raw(raw: dict[str, Any], source: str = "<scenario>") -> LoadedScenario:
    """Validate an already-parsed scenario mapping (also used by sweeps)."""
    spec = validate(raw, source)
    cases = expand_cases(raw, source)
    from shoal.scenarios.build import check_buildable
    from shoal.scenarios.preflight import check_memory

    check_memory([(c.label, c.spec) for c in cases], source)
    for case in cases:
        check_buildable(case.spec, source, case.label)
    return LoadedScenario(source, raw, spec, cases)


def load_scenario(source: str | Path) -> LoadedScenario:
    """Load a scenario file or bundled scenario by name and validate every case."""
    text, origin = _read_text(str(source))
    raw = parse_toml(text, origin)
    return load_raw(raw, origin)
