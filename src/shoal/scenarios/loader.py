"""Read, validate and expand scenario files.

``load_scenario("thesis/3.7.2")`` reads a bundled scenario,
``load_scenario("my.toml")`` a file.  Errors become :class:`ScenarioError`
naming the file, the dotted key and the fix.

A scenario may ``include = ["overlay.toml", "overlays/reading-2026-12"]``
scenario *overlays*: partial scenarios whose tables are merged over the
scenario's own (see :func:`apply_overlay`); ``load_scenario(..., overlays=...)``
adds more after the file's own includes.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from shoal.errors import ScenarioError
from shoal.scenarios.schema import CaseEntry, ScenarioSpec
from shoal.scenarios.validation import did_you_mean, validation_to_error

BUNDLED_PACKAGE = "shoal.scenarios.data"
#: Folder of the bundled overlays (``include = ["overlays/NAME"]``); not scenarios.
OVERLAY_GROUP = "overlays"
#: Top-level key of a scenario that lists the overlays it includes.
INCLUDE_KEY = "include"
#: Tables an overlay may set (``[overlay]`` holds its description only).
OVERLAY_TABLES = (
    "simulation",
    "uncertainty",
    "graph",
    "formation",
    "reference",
    "controller",
    "metrics",
    "fault_model",
    "fdi",
    "ftc",
    "schemes",
    "current",
    "sensing",
    "overlay",
    "for_scenario",
)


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
        if group.is_dir() and not group.name.startswith("_") and group.name != OVERLAY_GROUP:
            for f in sorted(group.iterdir(), key=lambda p: p.name):
                if f.name.endswith(".toml"):
                    names.append(f"{group.name}/{f.name[:-5]}")
    return sorted(names, key=_natural_key)


def _natural_key(name: str) -> list[Any]:
    import re

    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def read_file_text(path: Path, source: str | None = None) -> str:
    """The text of a scenario (or overlay) file: UTF-8, a leading byte-order mark dropped.

    A file that cannot be read or is not UTF-8 text is a :class:`ScenarioError` naming it.
    """
    where = source or str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ScenarioError(f"cannot read the file: {reason}; check its path and permissions", source=where) from None
    try:
        return data.decode("utf-8-sig")  # "-sig": a byte-order mark (some Windows editors write one) is not TOML
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ScenarioError(
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line} (byte {exc.start}) cannot be decoded; "
            "save the file as UTF-8",
            source=where,
        ) from None


def suggest_scenario(name: str) -> str:
    """``" (did you mean 'thesis/3.7.2'?)"`` for a scenario name close to a bundled one, else ``""``.

    A name without its group matches the bundled scenario of that name (``3.7.2`` -> ``thesis/3.7.2``).

    Examples
    --------
    >>> suggest_scenario("3.7.2")
    " (did you mean 'thesis/3.7.2'?)"
    >>> suggest_scenario("thesis/3.7.22")
    " (did you mean 'thesis/3.7.2'?)"
    """
    from shoal.scenarios.verification import verification_names

    names = [*bundled_names(), *verification_names()]
    stem = name.removesuffix(".toml")
    same = [n for n in names if n.partition("/")[2] == stem.rpartition("/")[2]]
    if len(same) == 1:
        return f" (did you mean {same[0]!r}?)"
    return did_you_mean(stem, names)


def _read_text(source: str) -> tuple[str, str]:
    """The text of ``source`` and the name it goes by: a file if one exists there, else a bundled scenario.

    A directory of the same name (say the output of ``shoal run comm/delay --out comm/delay``) does
    not hide the bundled scenario ``comm/delay``.
    """
    path = Path(source)
    if path.is_file():
        return read_file_text(path), str(path)
    group, _, name = source.partition("/")
    res = resources.files(BUNDLED_PACKAGE).joinpath(group, f"{name}.toml")
    bundled = bool(name) and path.suffix != ".toml" and res.is_file()
    if not bundled and (path.suffix == ".toml" or path.exists()):
        what = "is a directory, not a scenario file" if path.is_dir() else "no such scenario file"
        raise ScenarioError(
            f"{what}{suggest_scenario(source)}; give the path of an existing .toml file, or a bundled name (see `shoal list`)",
            source=source,
        )
    if not bundled:
        from shoal.scenarios.open_loop_section import open_loop_names
        from shoal.scenarios.path_names import path_scenario_names
        from shoal.scenarios.thruster_names import BUNDLED_THRUSTER_FORMATIONS

        kinds = (("open_loop", open_loop_names()), ("path_following", path_scenario_names()),
                 ("thruster_formation", list(BUNDLED_THRUSTER_FORMATIONS)))  # fmt: skip
        for table, names in kinds:
            if source in names:
                raise ScenarioError(OTHER_KINDS[table], source=source, key=table)
        raise ScenarioError(
            f"unknown scenario {source!r}{suggest_scenario(source)}; give a .toml path or one of the bundled names "
            "(see `shoal list`)",
            source=source,
        )
    return res.read_text(encoding="utf-8-sig"), source


_TOO_DEEP = "arrays or tables are nested too deeply to read; a scenario needs a few levels at most"


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text, turning syntax errors (and input no parser should follow) into :class:`ScenarioError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}; fix the syntax at that line", source=source) from None
    except RecursionError:
        raise ScenarioError(_TOO_DEEP, source=source) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ScenarioError(f"not a readable TOML value: {exc}; give numbers of ordinary size", source=source) from None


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


#: The other kinds of scenario, by the table that makes one, and which commands run them: what a formation command
#: says when it is given one (a bundled name or a file).
OTHER_KINDS = {
    "open_loop": "is an open-loop scenario (6-DOF vehicle, commands as expressions of t): run it with `shoal run`, "
    "`shoal show`, `shoal check` or `shoal open-loop`; this command needs a formation scenario ([fleet])",
    "path_following": "is a path-following scenario (a REMUS 100 fleet on a waypoint path): run it with `shoal run`, "
    "`shoal path-follow` or `shoal sweep --monte-carlo N`; this command needs a formation scenario ([fleet])",
    "thruster_formation": "is a formation of 6-DOF thruster vehicles ([thruster_formation]): run it with `shoal run` "
    "or `shoal show`; this command needs a formation scenario ([fleet])",
}


def validate(raw: dict[str, Any], source: str, prefix: str = "") -> ScenarioSpec:
    """Validate a raw mapping as a :class:`ScenarioSpec` (a scenario of :data:`OTHER_KINDS` is refused, naming its
    table)."""
    for table, why in OTHER_KINDS.items():
        if isinstance(raw, dict) and table in raw:
            raise ScenarioError(why, source=source, key=table)
    try:
        return ScenarioSpec.model_validate(raw)
    except ValidationError as exc:
        raise validation_to_error(exc, source, prefix, ScenarioSpec) from None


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
            raise validation_to_error(exc, source, f"cases[{k}]", CaseEntry) from None
        data = copy.deepcopy(base)
        for dotted, value in case.set.items():
            set_dotted(data, dotted, value, source=source, where=f"cases[{k}].set.{dotted}")
        try:
            spec = ScenarioSpec.model_validate(data)
        except ValidationError as exc:
            raise validation_to_error(exc, source, f"cases[{k}] (label {case.label!r}) sets a bad value:", ScenarioSpec) from None
        out.append(CaseSpec(case.label, case.description, spec))
    labels = [c.label for c in out]
    if len(set(labels)) != len(labels):
        raise ScenarioError("case labels must be unique", source=source, key="cases")
    return tuple(out)


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def read_overlay(ref: str, including: str | None = None) -> tuple[dict[str, Any], str]:
    """Read an overlay: a bundled name (``overlays/NAME``) or a ``.toml`` path.

    A relative path is taken relative to the directory of the ``including``
    scenario file (when it is a file), else to the working directory.
    """
    if not ref.endswith(".toml"):
        group, _, name = ref.partition("/")
        res = resources.files(BUNDLED_PACKAGE).joinpath(group, f"{name}.toml")
        if group != OVERLAY_GROUP or not name or not res.is_file():
            raise ScenarioError(
                f"unknown overlay {ref!r}; give a .toml path or a bundled overlay name 'overlays/NAME'",
                source=including or ref,
                key=INCLUDE_KEY,
            )
        text, origin = res.read_text(encoding="utf-8-sig"), ref
    else:
        path = Path(ref)
        if not path.is_absolute() and including is not None and Path(including).is_file():
            path = Path(including).parent / path
        if not path.is_file():
            raise ScenarioError(
                f"no such overlay file {str(path)!r}; give an existing .toml path (relative to the scenario file)",
                source=including or ref,
                key=INCLUDE_KEY,
            )
        text, origin = read_file_text(path), str(path)
    data = parse_toml(text, origin)
    bad = sorted(k for k in data if k not in OVERLAY_TABLES)
    if bad:
        raise ScenarioError(
            f"an overlay may set only {', '.join(OVERLAY_TABLES)}, not {bad[0]!r}; move it to the scenario file",
            source=origin,
            key=bad[0],
        )
    for k, v in data.items():
        if not isinstance(v, dict):
            raise ScenarioError(f"{k!r} must be a table ([{k}])", source=origin, key=k)
    for sname, tables in (data.get("for_scenario") or {}).items():
        bad = sorted(k for k in (tables if isinstance(tables, dict) else {"?": 0}) if k not in OVERLAY_TABLES[:-2])
        if bad:
            raise ScenarioError(
                f"for_scenario.{sname!r} may set only the tables of an overlay, not {bad[0]!r}",
                source=origin,
                key=f"for_scenario.{sname}",
            )
    for sid, table in (data.get("schemes") or {}).items():
        if not isinstance(table, dict):
            raise ScenarioError(
                f"schemes.{sid} must be a table of that scheme's overrides, e.g. [schemes.{sid}.controller]",
                source=origin,
                key=f"schemes.{sid}",
            )
    return data, origin


def apply_overlay(raw: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """``raw`` with an overlay merged over it (a new mapping).

    Each table of the overlay is merged key by key over the scenario's table
    of the same name (nested tables recursively): the overlay replaces the
    scenario's *base* values; ``[[cases]]`` and per-scheme overrides of the
    scenario still apply on top.  ``[schemes.ID]`` tables (e.g.
    ``[schemes.centralized.controller]``) are merged into the ``[[schemes]]``
    entry with that id, so they win over that scheme's own overrides; an id
    the scenario does not run is ignored, which lets one overlay serve every
    scenario.  ``[for_scenario."NAME".TABLE]`` tables apply, after the rest,
    only to the scenario whose ``scenario.name`` is NAME (a reading that runs
    one experiment longer than the others).
    """
    out = copy.deepcopy(raw)
    name = (raw.get("scenario") or {}).get("name") if isinstance(raw.get("scenario"), dict) else None
    specific = (overlay.get("for_scenario") or {}).get(name)
    if isinstance(specific, dict):
        general = {k: v for k, v in overlay.items() if k != "for_scenario"}
        return apply_overlay(apply_overlay(out, general), specific)
    for table, values in overlay.items():
        if table in ("overlay", "for_scenario"):
            continue
        if table == "schemes":
            for entry in out.get("schemes") or []:
                if isinstance(entry, dict) and entry.get("id") in values:
                    entry.update(_merge(entry, values[entry["id"]]))
            continue
        base = out.get(table)
        out[table] = _merge(base, values) if isinstance(base, dict) else copy.deepcopy(values)
    return out


def resolve_includes(raw: dict[str, Any], source: str, overlays: Sequence[str] = ()) -> dict[str, Any]:
    """Merge the scenario's ``include`` overlays, in order, then ``overlays``; drop the key."""
    refs = raw.get(INCLUDE_KEY, [])
    if isinstance(refs, str):
        refs = [refs]
    if not isinstance(refs, list) or not all(isinstance(r, str) for r in refs):
        raise ScenarioError(
            'include must be a list of overlay files or names, e.g. include = ["overlays/reading-2026-12"]',
            source=source,
            key=INCLUDE_KEY,
        )
    out = {k: v for k, v in raw.items() if k != INCLUDE_KEY}
    for ref in [*refs, *overlays]:
        data, _ = read_overlay(ref, source)
        out = apply_overlay(out, data)
    return out


def load_raw(raw: dict[str, Any], source: str = "<scenario>") -> LoadedScenario:
    """Validate an already-parsed scenario mapping (also used by sweeps); resolves its ``include``."""
    try:
        if INCLUDE_KEY in raw:
            raw = resolve_includes(raw, source)
        spec = validate(raw, source)
        cases = expand_cases(raw, source)
    except RecursionError:  # a mapping nested thousands deep (parsed from a file or given in Python)
        raise ScenarioError(_TOO_DEEP, source=source) from None
    from shoal.scenarios.build import check_buildable
    from shoal.scenarios.preflight import check_memory

    check_memory([(c.label, c.spec) for c in cases], source)
    for case in cases:
        check_buildable(case.spec, source, case.label)
    return LoadedScenario(source, raw, spec, cases)


def read_raw(source: str | Path, overlays: Sequence[str] = ()) -> tuple[dict[str, Any], str]:
    """The parsed scenario with its includes and ``overlays`` merged, and its origin."""
    text, origin = _read_text(str(source))
    raw = parse_toml(text, origin)
    from shoal.scenarios.user_blocks import resolve_files  # block files relative to this file's folder (imports nothing)

    try:
        return resolve_files(resolve_includes(raw, origin, overlays), origin), origin
    except RecursionError:
        raise ScenarioError(_TOO_DEEP, source=origin) from None


def load_scenario(source: str | Path, overlays: Sequence[str] = ()) -> LoadedScenario:
    """Load a scenario file or bundled scenario by name and validate every case.

    ``overlays`` (files or bundled overlay names) are merged after the
    scenario's own ``include`` list; ``LoadedScenario.raw`` is the merged
    mapping, so sweeps vary the scenario as it is run.
    """
    raw, origin = read_raw(source, overlays)
    return load_raw(raw, origin)
