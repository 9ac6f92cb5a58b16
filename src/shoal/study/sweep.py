"""Parameter sweeps and Monte-Carlo studies over a scenario (``shoal sweep``).

A sweep is a list of *runs*; each run is the whole scenario (every case and
scheme) with some scenario keys set:

* ``--grid key=v1,v2,...`` axes (values are TOML scalars); the runs of a grid
  are the cartesian product of its axes;
* ``--monte-carlo N --seed S``: ``N`` draws from the scenario's
  ``[monte_carlo]`` section (perturbed initial states, drawn parameters).
  Draw ``m`` uses ``np.random.SeedSequence(S).spawn(N)[m]``; its 63-bit run
  seed is stored with its rows and alone reproduces the draw
  (:func:`draw_params`, :func:`perturb_initial`), so any run replays bit for bit
  (:func:`replay_run`).  A grid with Monte-Carlo runs every draw at every grid
  point (common random numbers: draw ``m`` is the same at every grid point).

A grid or drawn value is the value used everywhere: it is set in the base
scenario, after every ``[[cases]]`` override of the same key, and in the
``[[schemes]]`` overrides that set the same key (``controller.*``,
``controller.md.*``, ``ftc.*``, ``graph.*``).  Keys may index lists, e.g.
``faults[0].severity`` or ``schemes[1].controller.lambda1``.

Results go to a :class:`~shoal.study.store.SweepStore` in chunks; running the
same command again resumes it.  A run that raises or diverges is recorded
(status, error message) and the sweep goes on.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import re
import time
import tomllib
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from shoal import __version__
from shoal.errors import ScenarioError, ShoalError
from shoal.scenarios.build import TABLE_3_1_ETA, TABLE_3_1_NU, build_runs
from shoal.scenarios.loader import LoadedScenario, load_raw, set_dotted
from shoal.scenarios.schema import NOT_SWEEPABLE, MonteCarloSpec, ParamDistribution, ScenarioSpec, StatePerturbation
from shoal.scenarios.validation import validation_to_error
from shoal.study.runner import RunOutcome, run_built
from shoal.study.store import SCHEMA_VERSION, STORE_FORMAT, SweepStore
from shoal.study.tables import metrics_rows

FloatArray = NDArray[np.float64]

#: Status of a (run, case, scheme) that raised instead of finishing.
STATUS_ERROR = "error"


class SweepError(ShoalError, ValueError):
    """A sweep request is invalid (bad --grid, unknown key, bad value, no [monte_carlo])."""


# --------------------------------------------------------------------------------------------------------------
# grid syntax and keys
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GridAxis:
    """One ``--grid key=v1,v2,...`` option."""

    key: str
    values: tuple[Any, ...]


_BARE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-+./*() ]*$")
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)$")


def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets and quotes."""
    out, buf, depth, quote = [], [], 0, ""
    for ch in text:
        if quote:
            buf.append(ch)
            if ch == quote:
                quote = ""
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(buf).strip())
            buf = []
            continue
        buf.append(ch)
    out.append("".join(buf).strip())
    return out


def parse_value(token: str, key: str, option: str = "--grid") -> Any:
    """A TOML scalar (``1.8``, ``4``, ``true``, ``"rk4"``, ``[1, 2]``); a bare word is taken as a string."""
    try:
        return tomllib.loads(f"v = {token}")["v"]
    except tomllib.TOMLDecodeError:
        if _BARE.match(token):
            return token
        example = '"rk4","heun"' if option == "--grid" else '"heun"'
        raise SweepError(
            f"{option} {key}: {token!r} is not a TOML value; write numbers as 1.8 or 4, booleans as true, "
            f"and strings in quotes, e.g. {option} 'simulation.integrator={example}'"
        ) from None


def check_key(key: str, option: str) -> None:
    """Reject malformed keys and keys of tables that cannot be swept."""
    parts = key.split(".")
    if not key or not all(parts) or any(not _SEGMENT.match(p) for p in parts):
        raise SweepError(
            f"{option} {key!r}: not a dotted scenario key; write e.g. controller.lambda1, fdi.delay or faults[0].severity"
        )
    top = parts[0].split("[")[0]
    if top in NOT_SWEEPABLE:
        raise SweepError(f"{option} {key!r}: the [{top}] table cannot be swept; sweep the keys it sets instead")
    if top == "schemes" and "[" not in parts[0]:
        raise SweepError(f"{option} {key!r}: give the scheme by index, e.g. schemes[0].controller.lambda1")
    if len(parts) < 2:
        raise SweepError(f"{option} {key!r}: give a key inside a table, e.g. {key}.<key> (see docs/scenarios.md)")


def parse_assignment(text: str, option: str = "--set") -> tuple[str, Any]:
    """Parse one ``key=value`` option (``shoal run --set``): a checked dotted key and one TOML value.

    Examples
    --------
    >>> parse_assignment("controller.consensus_smoothing=0.5")
    ('controller.consensus_smoothing', 0.5)
    >>> parse_assignment('simulation.integrator="heun"')
    ('simulation.integrator', 'heun')
    """
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise SweepError(
            f"{option} {text!r}: expected key=value (e.g. {option} controller.lambda1=4); "
            "quote the option if the value contains spaces"
        )
    check_key(key, option)
    return key, parse_value(rest.strip(), key, option)


def _schema_model(annotation: Any) -> Any:
    """The one pydantic model inside ``annotation`` (``X``, ``X | None``, ``list[X]``), or None."""
    import typing

    from pydantic import BaseModel

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    models = {m for a in typing.get_args(annotation) if (m := _schema_model(a)) is not None}
    return models.pop() if len(models) == 1 and typing.get_origin(annotation) is not dict else None


def unknown_key_message(key: str) -> str | None:
    """Why ``key`` names no scenario key, listing the valid keys of its table; None when it is known.

    Tables whose keys are free (``[vehicles.NAME]``, expressions) are not checked here;
    validation still catches what they cannot hold.

    Examples
    --------
    >>> unknown_key_message("controller.lambda1") is None
    True
    >>> print(unknown_key_message("controller.md.a1"))
    unknown key 'a1' in the controller.md table; its keys are: a, a0, b, b0, c, c0, damping_compensation, initial_estimate
    """
    model: Any = ScenarioSpec
    path: list[str] = []
    for name in (t for t in key_path(key) if isinstance(t, str)):
        fields = model.model_fields
        if name not in fields:
            table = f"the {'.'.join(path)} table" if path else "the scenario"
            valid = ", ".join(sorted(k for k in fields if not (not path and k in NOT_SWEEPABLE)))
            return f"unknown key {name!r} in {table}; its keys are: {valid}"
        path.append(name)
        model = _schema_model(fields[name].annotation)
        if model is None:
            return None
    return None


def set_values(
    raw: dict[str, Any], source: str, values: dict[str, Any], what: str = "", option: str = ""
) -> tuple[LoadedScenario, list[str]]:
    """The scenario ``raw`` with every dotted ``key = value`` set where it takes effect, validated.

    This is the key setting of ``shoal sweep --grid``, ``shoal run --set`` and
    :meth:`shoal.Scenario.with_values` (:func:`apply_values`, then the whole
    scenario is validated).  Errors are :class:`SweepError`: a malformed or
    unknown key (listing the valid keys of its table) is prefixed by ``what``
    if it names the key, else by ``"{option} key=value"``; a value the scenario
    cannot take by ``what`` (default: every ``key=value``).  Returns the validated scenario and notes on
    where keys also took effect (cases, scheme overrides).
    """
    labels = {k: (f"{option} " if option else "") + f"{k}={json.dumps(v, default=str)}" for k, v in values.items()}
    for key in values:
        check_key(key, option or "key")
        why = unknown_key_message(key)
        if why is not None:
            raise SweepError(f"{what if key in what else labels[key]}: {why}")
    what = what or ", ".join(labels.values())
    try:
        data, notes = apply_values(raw, values, source)
        loaded = load_raw(data, source)
    except ScenarioError as exc:
        prefix = f"{what}: " if what else ""
        raise SweepError(prefix + exc.reason + (f" (at {exc.key})" if exc.key and exc.key not in what else "")) from None
    return loaded, notes


def parse_grid(options: Sequence[str]) -> list[GridAxis]:
    """Parse ``--grid`` options (``key=v1,v2,...``)."""
    axes: list[GridAxis] = []
    seen: set[str] = set()
    for opt in options:
        key, sep, rest = opt.partition("=")
        key = key.strip()
        if not sep or not key or not rest.strip():
            raise SweepError(
                f"--grid {opt!r}: expected key=value1,value2,... (e.g. --grid controller.lambda1=1.8,4,12); "
                "quote the option if a value contains spaces"
            )
        check_key(key, "--grid")
        if key in seen:
            raise SweepError(f"--grid {key}: given twice; list all its values in one option, separated by commas")
        seen.add(key)
        tokens = _split_values(rest)
        if any(not t for t in tokens):
            raise SweepError(f"--grid {key}: empty value in {rest!r}; separate values by single commas")
        values = tuple(parse_value(t, key) for t in tokens)
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise SweepError(f"--grid {key}: a value is listed twice in {rest!r}")
        axes.append(GridAxis(key, values))
    return axes


# --------------------------------------------------------------------------------------------------------------
# applying values to a raw scenario
# --------------------------------------------------------------------------------------------------------------
def key_path(key: str) -> list[str | int]:
    """The table names and list indices of a dotted key that passed :func:`check_key`.

    Examples
    --------
    >>> key_path("schemes[1].controller.lambda1")
    ['schemes', 1, 'controller', 'lambda1']
    """
    out: list[str | int] = []
    for part in key.split("."):
        m = _SEGMENT.match(part)
        assert m is not None, key
        out.append(m.group(1))
        out.extend(int(x) for x in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def _set_path(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    """``set_dotted`` that also walks list indices (``faults[0].severity``)."""
    if "[" not in key:
        set_dotted(data, key, value, source=source, where=key)
        return
    tokens = key_path(key)
    node: Any = data
    for k, tok in enumerate(tokens):
        last = k == len(tokens) - 1
        if isinstance(tok, int):
            if not isinstance(node, list) or tok >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ScenarioError(
                    f"index [{tok}] is out of range: the scenario has {size} entr{'y' if size == 1 else 'ies'} there "
                    "(indices start at 0)",
                    source=source,
                    key=key,
                )
            if last:
                node[tok] = copy.deepcopy(value)
                return
            node = node[tok]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"cannot set {key!r}: {tok!r} is not inside a table", source=source, key=key)
            if last:
                node[tok] = copy.deepcopy(value)
                return
            nxt = tokens[k + 1]
            if tok not in node:
                if isinstance(nxt, int):
                    raise ScenarioError(f"the scenario has no {tok!r} list to index", source=source, key=key)
                node[tok] = {}
            node = node[tok]


def _scheme_targets(key: str) -> list[tuple[str, str]]:
    """(scheme override table, key inside it) that a base key also replaces."""
    parts = key.split(".")
    if parts[0] == "controller" and len(parts) >= 2:
        if parts[1] == "md" and len(parts) >= 3:
            return [("md", ".".join(parts[2:])), ("controller", ".".join(parts[1:]))]
        return [("controller", ".".join(parts[1:]))]
    if parts[0] in ("ftc", "graph") and len(parts) >= 2:
        return [(parts[0], ".".join(parts[1:]))]
    return []


def _has_path(data: Any, dotted: str) -> bool:
    for p in dotted.split("."):
        if not isinstance(data, dict) or p not in data:
            return False
        data = data[p]
    return True


def apply_values(raw: dict[str, Any], values: dict[str, Any], source: str = "<scenario>") -> tuple[dict[str, Any], list[str]]:
    """A copy of ``raw`` with every ``key = value`` set everywhere it takes effect; and notes on where.

    Sets the key in the base scenario, appends it to every case's ``set``
    (so it wins over a case's own value) and replaces the same key in scheme
    overrides.  Keys with list indices are set in the base only.
    """
    data = copy.deepcopy(raw)
    notes: list[str] = []
    for key, value in values.items():
        _set_path(data, key, value, source)
        if "[" in key:
            continue
        for k, case in enumerate(data.get("cases") or []):
            if not isinstance(case, dict):
                continue
            sets = case.setdefault("set", {})
            if not isinstance(sets, dict):
                continue
            overridden = [s for s in sets if s == key or s.startswith(key + ".")]
            if overridden:
                notes.append(f"{key} also replaces the value set by cases[{k}] (label {case.get('label', '')!r})")
            for s in overridden:
                del sets[s]
            sets[key] = copy.deepcopy(value)
        for k, scheme in enumerate(data.get("schemes") or []):
            if not isinstance(scheme, dict):
                continue
            for table, inner in _scheme_targets(key):
                sub = scheme.get(table)
                if table == "graph" and isinstance(sub, dict):
                    set_dotted(sub, inner, value, source=source, where=f"schemes[{k}].graph.{inner}")
                    notes.append(f"{key} is also set in schemes[{k}].graph (scheme {scheme.get('id')!r})")
                elif isinstance(sub, dict) and _has_path(sub, inner):
                    set_dotted(sub, inner, value, source=source, where=f"schemes[{k}].{table}.{inner}")
                    notes.append(f"{key} also replaces schemes[{k}].{table}.{inner} (scheme {scheme.get('id')!r})")
    return data, notes


# --------------------------------------------------------------------------------------------------------------
# Monte-Carlo draws
# --------------------------------------------------------------------------------------------------------------
def run_seeds(seed: int, n: int) -> list[int]:
    """The 63-bit seed of each of ``n`` Monte-Carlo draws: ``SeedSequence(seed).spawn(n)``."""
    children = np.random.SeedSequence(seed).spawn(n)
    return [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]


def _rng(run_seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([run_seed, stream]))


def _draw_one(rng: np.random.Generator, d: ParamDistribution) -> Any:
    if d.distribution == "uniform":
        assert d.low is not None and d.high is not None
        return float(rng.uniform(d.low, d.high))
    if d.distribution == "loguniform":
        assert d.low is not None and d.high is not None
        return float(math.exp(rng.uniform(math.log(d.low), math.log(d.high))))
    if d.distribution == "normal":
        assert d.mean is not None and d.std is not None
        x = float(rng.normal(d.mean, d.std))
        if d.low is not None:
            x = max(x, d.low)
        if d.high is not None:
            x = min(x, d.high)
        return x
    assert d.values is not None
    p = None if d.weights is None else np.asarray(d.weights, dtype=float) / float(np.sum(d.weights))
    return copy.deepcopy(d.values[int(rng.choice(len(d.values), p=p))])


def draw_params(mc: MonteCarloSpec, run_seed: int) -> dict[str, Any]:
    """The drawn parameter values of one run (in the file's order)."""
    rng = _rng(run_seed, 0)
    return {key: _draw_one(rng, d) for key, d in mc.params.items()}


def _draw_state(rng: np.random.Generator, p: StatePerturbation, n: int) -> FloatArray:
    a, b = (np.asarray(v, dtype=float) for v in p.loc_scale())
    if p.distribution == "normal":
        return a + b * rng.standard_normal((n, 3))
    return a + (b - a) * rng.random((n, 3))


def _nominal(value: Any, n: int, table: tuple[tuple[float, ...], ...]) -> FloatArray:
    if value == "zero":
        return np.zeros((n, 3))
    if value == "thesis-table-3.1":
        return np.array(table[:n], dtype=float)
    return np.array(value, dtype=float).reshape(n, 3)


def perturb_initial(spec: ScenarioSpec, mc: MonteCarloSpec, run_seed: int) -> ScenarioSpec:
    """The spec with its initial states perturbed by the run's draw (agent k gets the same draw in every case)."""
    if mc.initial_eta is None and mc.initial_nu is None:
        return spec
    fleet = spec.fleet
    n = len(fleet.vehicles)
    update: dict[str, Any] = {}
    if mc.initial_eta is not None:
        eta = _nominal(fleet.initial_eta, n, TABLE_3_1_ETA)
        eta[:, :2] *= fleet.initial_scale_eta
        eta = eta + _draw_state(_rng(run_seed, 1), mc.initial_eta, n)
        update.update(initial_eta=eta.tolist(), initial_scale_eta=1.0)
    if mc.initial_nu is not None:
        nu = _nominal(fleet.initial_nu, n, TABLE_3_1_NU) * fleet.initial_scale_nu
        nu = nu + _draw_state(_rng(run_seed, 2), mc.initial_nu, n)
        update.update(initial_nu=nu.tolist(), initial_scale_nu=1.0)
    return spec.model_copy(update={"fleet": fleet.model_copy(update=update)})


# --------------------------------------------------------------------------------------------------------------
# the plan
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable)."""

    run_id: int
    params: dict[str, Any]
    seed: int | None
    raw: dict[str, Any]
    source: str
    pairs: tuple[tuple[str, str, str], ...]  # (case, scheme, label) expected


@dataclass
class RunRecord:
    """A finished run: its metric rows and one run row per (case, scheme)."""

    run_id: int
    result_rows: list[dict[str, Any]]
    run_rows: list[dict[str, Any]]

    @property
    def statuses(self) -> list[str]:
        """Status of each (case, scheme)."""
        return [str(r["status"]) for r in self.run_rows]


@dataclass
class SweepPlan:
    """A validated sweep: the runs and the manifest that identifies it."""

    source: str
    raw: dict[str, Any]
    axes: list[GridAxis]
    n_monte_carlo: int
    seed: int | None
    tasks: list[RunTask]
    param_types: dict[str, str]
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """Scenario name."""
        return str(self.raw.get("scenario", {}).get("name", self.source))

    def manifest(self) -> dict[str, Any]:
        """The store manifest (its ``fingerprint`` identifies the command)."""
        scenario_sha = scenario_hash(self.raw)
        grid = {a.key: list(a.values) for a in self.axes}
        ident = {"scenario_sha256": scenario_sha, "grid": grid, "monte_carlo": self.n_monte_carlo, "seed": self.seed}
        fingerprint = hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()
        return {
            "format": STORE_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "shoal_version": __version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "fingerprint": fingerprint,
            "scenario": {"name": self.name, "source": self.source, "sha256": scenario_sha, "content": self.raw},
            "grid": grid,
            "monte_carlo": None if self.n_monte_carlo == 0 else {"n": self.n_monte_carlo, "seed": self.seed},
            "param_columns": list(self.param_types),
            "param_types": self.param_types,
            "cases": sorted({p[0] for t in self.tasks[:1] for p in t.pairs}, key=str),
            "schemes": list(dict.fromkeys(p[1] for t in self.tasks[:1] for p in t.pairs)),
            "n_runs": len(self.tasks),
            "run_ids": [t.run_id for t in self.tasks],
            "runs": [{"run_id": t.run_id, "params": t.params, "seed": t.seed} for t in self.tasks],
            "notes": self.notes,
        }


def scenario_hash(raw: dict[str, Any]) -> str:
    """SHA-256 of the scenario's content (key order and formatting do not matter)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()


def describe_difference(old: dict[str, Any], new: dict[str, Any]) -> str:
    """Why two manifests belong to different commands."""
    why = []
    if old.get("scenario", {}).get("sha256") != new["scenario"]["sha256"]:
        why.append(f"the scenario content differs ({old.get('scenario', {}).get('name')!r} was swept)")
    if old.get("grid") != new["grid"]:
        why.append(f"the grid differs (store: {_grid_text(old.get('grid') or {})}; now: {_grid_text(new['grid'])})")
    if old.get("monte_carlo") != new["monte_carlo"]:
        why.append(
            f"--monte-carlo/--seed differ (store: {_mc_text(old.get('monte_carlo'))}; now: {_mc_text(new['monte_carlo'])})"
        )
    return "; ".join(why) or "the inputs differ"


def _grid_text(grid: dict[str, Any]) -> str:
    return " ".join(f"{k}={','.join(json.dumps(v) for v in vals)}" for k, vals in grid.items()) or "no grid"


def _mc_text(mc: Any) -> str:
    return "none" if not mc else f"N={mc.get('n')} seed={mc.get('seed')}"


def _kind(values: Sequence[Any]) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return "float"
    return "str"


def column_value(value: Any, kind: str) -> Any:
    """A parameter value as stored in a column of ``kind``."""
    if kind == "float":
        return float(value)
    if kind == "str" and not isinstance(value, str):
        return json.dumps(value)
    return value


def _check_values(raw: dict[str, Any], source: str, values: dict[str, Any], what: str) -> list[str]:
    return set_values(raw, source, values, what, option="--grid")[1]


def _pairs(loaded: LoadedScenario) -> tuple[tuple[str, str, str], ...]:
    return tuple((c.label, s.id, s.label or s.id) for c in loaded.cases for s in c.spec.schemes)


def plan_sweep(
    raw: dict[str, Any], source: str, grid: Sequence[str | GridAxis] = (), monte_carlo: int = 0, seed: int = 0
) -> SweepPlan:
    """Validate a sweep request and list its runs (raises :class:`SweepError` / ``ScenarioError``)."""
    axes = [g if isinstance(g, GridAxis) else parse_grid([g])[0] for g in grid]
    if len({a.key for a in axes}) != len(axes):
        raise SweepError("--grid: a key is given twice; list all its values in one option, separated by commas")
    loaded = load_raw(raw, source)
    if monte_carlo < 0:
        raise SweepError(f"--monte-carlo must be >= 0, got {monte_carlo}")
    if monte_carlo and seed < 0:
        raise SweepError(f"--seed must be >= 0, got {seed}")
    mc = loaded.spec.monte_carlo
    if monte_carlo and mc is None:
        raise SweepError(
            f"{source}: --monte-carlo needs a [monte_carlo] section in the scenario saying what to draw, e.g. "
            '[monte_carlo.initial_eta] distribution = "normal", std = [1.0, 1.0, 0.1] and '
            '[monte_carlo.params] "controller.lambda1" = { distribution = "uniform", low = 1.5, high = 2.5 } '
            "(see docs/scenarios.md)"
        )
    mc_keys = list(mc.params) if (monte_carlo and mc is not None) else []
    for key in mc_keys:
        try:
            check_key(key, "monte_carlo.params")
        except SweepError as exc:
            raise SweepError(f"{source}: {exc}") from None
    clash = sorted({a.key for a in axes} & set(mc_keys))
    if clash:
        raise SweepError(
            f"--grid {clash[0]}: the key is also drawn by [monte_carlo.params]; sweep it on the grid or draw it, not both"
        )
    # check every grid value (others at their first value) and each drawn key at a typical value
    notes: list[str] = []
    first = {a.key: a.values[0] for a in axes}
    typical = {k: mc.params[k].typical() for k in mc_keys} if mc is not None else {}
    for a in axes:
        for v in a.values:
            notes += _check_values(raw, source, {**first, a.key: v, **typical}, f"--grid {a.key}={json.dumps(v)}")
    for k in mc_keys:
        notes += _check_values(
            raw, source, {**first, k: typical[k]}, f"monte_carlo.params.{k!r} (at its typical value {typical[k]!r})"
        )
    pairs = _pairs(loaded)
    seeds: list[int | None] = list(run_seeds(seed, monte_carlo)) if monte_carlo else [None]
    drawn: list[dict[str, Any]] = [draw_params(mc, s) if (mc is not None and s is not None) else {} for s in seeds]
    tasks: list[RunTask] = []
    points = list(itertools.product(*(a.values for a in axes))) if axes else [()]
    for point in points:
        gvals = {a.key: v for a, v in zip(axes, point, strict=True)}
        for s, d in zip(seeds, drawn, strict=True):
            tasks.append(RunTask(len(tasks), {**gvals, **d}, s, raw, source, pairs))
    keys = [a.key for a in axes] + mc_keys
    param_types = {k: _kind([t.params[k] for t in tasks]) for k in keys}
    return SweepPlan(
        source, raw, axes, monte_carlo, seed if monte_carlo else None, tasks, param_types, list(dict.fromkeys(notes))
    )


# --------------------------------------------------------------------------------------------------------------
# executing one run (in a worker)
# --------------------------------------------------------------------------------------------------------------
def _reason(exc: BaseException) -> str:
    if isinstance(exc, ScenarioError):
        return str(exc)
    if isinstance(exc, ValidationError):
        return str(validation_to_error(exc, "<run>"))
    text = str(exc).strip().splitlines()
    where = ""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if f"{os.sep}shoal{os.sep}" in f.filename] or frames
    if ours:
        f = ours[-1]
        where = f" (at {Path(f.filename).name}:{f.lineno} in {f.name})"
    return f"{type(exc).__name__}: {text[0] if text else ''}{where}".strip()


def run_outcomes(task: RunTask, on_error: Callable[[str, str, str, str, float], None] | None = None) -> list[RunOutcome]:
    """Simulate every (case, scheme) of one run; errors of a case or scheme go to ``on_error``."""
    t0 = time.perf_counter()

    def fail(pairs: Sequence[tuple[str, str, str]], exc: BaseException) -> None:
        if on_error is None:
            raise exc
        for case, scheme, label in pairs:
            on_error(case, scheme, label, _reason(exc), time.perf_counter() - t0)

    try:
        data, _ = apply_values(task.raw, task.params, task.source)
        loaded = load_raw(data, task.source)
    except Exception as exc:
        fail(task.pairs, exc)
        return []
    mc = loaded.spec.monte_carlo
    out: list[RunOutcome] = []
    for case in loaded.cases:
        pairs = [p for p in task.pairs if p[0] == case.label]
        try:
            spec = case.spec if (mc is None or task.seed is None) else perturb_initial(case.spec, mc, task.seed)
            built = build_runs(spec, task.source, case.label)
        except Exception as exc:
            fail(pairs, exc)
            continue
        for run in built:
            t1 = time.perf_counter()
            try:
                out.append(run_built(run))
            except Exception as exc:
                if on_error is None:
                    raise
                on_error(run.case, run.scheme, run.label, _reason(exc), time.perf_counter() - t1)
    return out


def execute_run(task: RunTask) -> RunRecord:
    """Run one task and turn it into store rows; never raises for a failing run."""
    base = {"run_id": task.run_id, **task.params, "seed": task.seed}
    run_rows: list[dict[str, Any]] = []

    def on_error(case: str, scheme: str, label: str, message: str, wall: float) -> None:
        run_rows.append(
            {**base, "case": case, "scheme": scheme, "label": label, "status": STATUS_ERROR}
            | {"t_diverged": math.nan, "message": message, "wall_s": wall}
        )

    outcomes = run_outcomes(task, on_error)
    for o in outcomes:
        td = o.result.t_diverged
        run_rows.append(
            {**base, "case": o.case, "scheme": o.scheme, "label": o.label, "status": o.result.status}
            | {"t_diverged": math.nan if td is None else float(td), "message": o.result.message, "wall_s": o.elapsed}
        )
    order = {(c, s): k for k, (c, s, _) in enumerate(task.pairs)}
    run_rows.sort(key=lambda r: order.get((r["case"], r["scheme"]), len(order)))
    result_rows = [{**base, **r} for r in metrics_rows(outcomes)]
    return RunRecord(task.run_id, result_rows, run_rows)


def replay_run(store: Path | SweepStore, run_id: int) -> list[RunOutcome]:
    """Re-simulate one run of a store from its manifest (parameters and seed): bit for bit the same metrics."""
    st = store if isinstance(store, SweepStore) else SweepStore.open(Path(store))
    m = st.manifest
    entry = next((r for r in m["runs"] if r["run_id"] == run_id), None)
    if entry is None:
        raise SweepError(f"run {run_id} is not in {st.path} (run ids 0..{m['n_runs'] - 1})")
    raw = m["scenario"]["content"]
    loaded = load_raw(raw, m["scenario"]["source"])
    task = RunTask(run_id, entry["params"], entry["seed"], raw, m["scenario"]["source"], _pairs(loaded))
    return run_outcomes(task)


# --------------------------------------------------------------------------------------------------------------
# executing a sweep
# --------------------------------------------------------------------------------------------------------------
class _Backend:
    """Runs tasks and yields records as they finish; ``close`` stops what is left."""

    def __init__(self, kind: str, workers: int, cluster: str | None) -> None:
        self.kind = kind
        self.workers = workers
        self.cluster = cluster
        self.failures: list[tuple[int, str]] = []  # (run_id, why) of tasks the backend lost
        self._executor: Any = None
        self._client: Any = None

    def run(self, tasks: Sequence[RunTask]) -> Iterator[RunRecord]:
        if self.kind == "sequential":
            for t in tasks:
                yield execute_run(t)
            return
        if self.kind == "dask":
            yield from self._run_dask(tasks)
            return
        from concurrent.futures import ProcessPoolExecutor, as_completed

        self._executor = ProcessPoolExecutor(max_workers=self.workers)
        futures = {self._executor.submit(execute_run, t): t.run_id for t in tasks}
        for fut in as_completed(futures):
            exc = fut.exception()
            if exc is not None:
                self.failures.append((futures[fut], f"{type(exc).__name__}: {exc}"))
                continue
            yield fut.result()

    def _run_dask(self, tasks: Sequence[RunTask]) -> Iterator[RunRecord]:
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise SweepError(
                "--cluster needs dask.distributed; install it with `pip install 'shoal[cluster]'` (or `pip install distributed`)"
            ) from None
        try:
            self._client = Client(self.cluster, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--cluster {self.cluster}: cannot connect to the Dask scheduler ({exc})") from None
        futures = self._client.map(execute_run, list(tasks), pure=False)
        ids = {f.key: t.run_id for f, t in zip(futures, tasks, strict=True)}
        for fut in as_completed(futures):
            if fut.status != "finished":
                self.failures.append((ids[fut.key], f"dask task {fut.status}: {fut.exception()}"))
                continue
            yield fut.result()

    def close(self, interrupted: bool) -> None:
        if self._executor is not None:
            if interrupted:
                for p in list(getattr(self._executor, "_processes", {}).values()):
                    p.terminate()
            self._executor.shutdown(wait=not interrupted, cancel_futures=True)
            self._executor = None
        if self._client is not None:
            self._client.close()
            self._client = None


@dataclass
class SweepReport:
    """What a call of :func:`run_sweep` did."""

    store: Path
    n_runs: int
    skipped: int
    executed: int
    status_counts: dict[str, int]
    lost: list[tuple[int, str]]
    interrupted: bool = False

    @property
    def n_failed(self) -> int:
        """(run, case, scheme) entries that did not finish ok (over the whole store)."""
        return sum(v for k, v in self.status_counts.items() if k != "ok")


#: progress(runs finished (incl. resumed), total runs, latest record or None)
SweepProgress = Callable[[int, int, RunRecord | None], None]


def run_sweep(
    plan: SweepPlan,
    out: Path,
    *,
    workers: int = 2,
    cluster: str | None = None,
    chunk_size: int = 10,
    flush_seconds: float = 30.0,
    progress: SweepProgress | None = None,
    after_chunk: Callable[[int], None] | None = None,
    backend: str = "auto",
) -> SweepReport:
    """Run (or resume) a sweep into the store ``out``.

    ``backend``: ``auto`` (sequential for one worker or a few runs, else a
    process pool of ``workers``), ``sequential``, ``process`` or ``dask``
    (implied by ``cluster``).  ``after_chunk(n_chunks_written)`` is called
    after each chunk (a test hook).  On ``KeyboardInterrupt`` the finished runs
    are written before it propagates.
    """
    if chunk_size < 1:
        raise SweepError(f"--chunk-size must be >= 1, got {chunk_size}")
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    store = SweepStore.create_or_resume(Path(out), plan.manifest(), describe_difference)
    done = store.finished_run_ids()
    todo = [t for t in plan.tasks if t.run_id not in done]
    if cluster is not None:
        backend = "dask"
    if backend == "auto":
        backend = "sequential" if workers == 1 or len(todo) * max(len(plan.tasks[0].pairs), 1) <= 4 else "process"
    engine = _Backend(backend, workers, cluster)
    buffer: list[RunRecord] = []
    chunks = 0
    n_done = len(done)
    last_flush = time.monotonic()

    def flush() -> None:
        nonlocal buffer, chunks, last_flush
        if not buffer:
            return
        store.write_chunk([r for rec in buffer for r in rec.result_rows], [r for rec in buffer for r in rec.run_rows])
        buffer = []
        chunks += 1
        last_flush = time.monotonic()
        if after_chunk is not None:
            after_chunk(chunks)

    if progress is not None:
        progress(n_done, len(plan.tasks), None)
    interrupted = False
    executed = 0
    try:
        for rec in engine.run(todo):
            buffer.append(rec)
            executed += 1
            n_done += 1
            if progress is not None:
                progress(n_done, len(plan.tasks), rec)
            if len(buffer) >= chunk_size or time.monotonic() - last_flush >= flush_seconds:
                flush()
        flush()
    except KeyboardInterrupt:
        interrupted = True
        # The interrupt may have landed inside flush(), after its chunk was committed but before the
        # buffer was cleared: drop what is already committed so no run is written twice.
        committed = store.finished_run_ids()
        buffer = [rec for rec in buffer if rec.run_id not in committed]
        flush()
        raise
    finally:
        engine.close(interrupted)
    runs = store.runs()
    counts = {str(k): int(v) for k, v in runs["status"].value_counts().items()} if len(runs) else {}
    return SweepReport(store.path, len(plan.tasks), len(done), executed, counts, engine.failures)


# --------------------------------------------------------------------------------------------------------------
# summary
# --------------------------------------------------------------------------------------------------------------
def summary_tables(store: Path | SweepStore) -> tuple[list[str], Any, Any]:
    """(group columns, per-metric statistics, run status counts) of a store, as DataFrames.

    Statistics are over the runs of each group (the swept parameters, case
    and scheme; Monte-Carlo draws are aggregated): ``n`` finite values, mean,
    std, worst (max; every shoal metric is better smaller) of the team RMS
    over agents and dofs of each run, and the run id of the worst one.
    """
    import pandas as pd

    st = store if isinstance(store, SweepStore) else SweepStore.open(Path(store))
    grid_keys = list((st.manifest.get("grid") or {}).keys())
    res = st.results()
    runs = st.runs()
    groups = [*grid_keys, "case", "scheme"]
    res = res[res["agent"] != "team"].copy()
    res["sq"] = res["value"] ** 2
    per_run = (
        res.groupby(["run_id", *groups, "metric"], dropna=False, sort=False)["sq"]
        .agg(lambda s: float(np.sqrt(s.mean())) if s.notna().any() else math.nan)
        .rename("value")
        .reset_index()
    )

    def worst_id(frame: pd.DataFrame) -> Any:
        f = frame.dropna(subset=["value"])
        return int(f.loc[f["value"].idxmax(), "run_id"]) if len(f) else None

    rows = []
    for key, frame in per_run.groupby([*groups, "metric"], dropna=False, sort=True):
        vals = frame["value"].to_numpy(dtype=float)
        fin = vals[np.isfinite(vals)]
        rows.append(
            {
                **dict(zip([*groups, "metric"], key, strict=True)),
                "n": int(fin.size),
                "nan": int(vals.size - fin.size),
                "mean": float(fin.mean()) if fin.size else math.nan,
                "std": float(fin.std(ddof=1)) if fin.size > 1 else math.nan,
                "worst": float(fin.max()) if fin.size else math.nan,
                "worst_run": worst_id(frame),
            }
        )
    stats = pd.DataFrame(rows, columns=[*groups, "metric", "n", "nan", "mean", "std", "worst", "worst_run"])
    order = {m: k for k, m in enumerate(dict.fromkeys(per_run["metric"]))}
    stats = stats.sort_values("metric", key=lambda c: c.map(order), kind="stable").reset_index(drop=True)
    status = (
        runs.groupby([*groups, "status"], dropna=False, sort=True).size().unstack("status", fill_value=0).reset_index()
        if len(runs)
        else pd.DataFrame(columns=groups)
    )
    return groups, stats, status
