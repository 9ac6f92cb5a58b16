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
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from shoal.errors import ScenarioError, ShoalError, SimulationError
from shoal.metrics.batched import batched_metrics, team_rms_stacked
from shoal.metrics.definitions import MetricSpec, signals_used
from shoal.scenarios.build import TABLE_3_1_ETA, TABLE_3_1_NU, BuiltRun, build_initial, build_runs, initial_rule
from shoal.scenarios.loader import LoadedScenario, load_raw, set_dotted
from shoal.scenarios.schema import (
    INITIAL_RULES,
    NOT_SWEEPABLE,
    PER_RUN_SEED_KEYS,
    MonteCarloSpec,
    ParamDistribution,
    ScenarioSpec,
    StatePerturbation,
)
from shoal.scenarios.validation import did_you_mean, validation_to_error
from shoal.sim.batch import simulate_batch
from shoal.sim.result import DOF_EARTH, Result
from shoal.sim.simulate import simulate
from shoal.study.fdi_table import fdi_metrics
from shoal.study.runner import RunOutcome
from shoal.study.store import SCHEMA_VERSION, STORE_FORMAT, Coded, SweepStore
from shoal.study.store import column_value as column_value  # re-exported (it lived here)
from shoal.version import __version__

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
    >>> print(unknown_key_message("ftc.delta3"))
    unknown key 'delta3' in the ftc table; its keys are: delta1, delta2, enabled (did you mean 'delta2'?)
    """
    model: Any = ScenarioSpec
    path: list[str] = []
    for name in (t for t in key_path(key) if isinstance(t, str)):
        fields = model.model_fields
        if name not in fields:
            table = f"the {'.'.join(path)} table" if path else "the scenario"
            keys = sorted(k for k in fields if not (not path and k in NOT_SWEEPABLE))
            return f"unknown key {name!r} in {table}; its keys are: {', '.join(keys)}{did_you_mean(name, keys)}"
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
    given = what
    what = what or ", ".join(labels.values())
    try:
        data, notes = apply_values(raw, values, source)
        loaded = load_raw(data, source)
    except ScenarioError as exc:
        if not given and exc.key is not None:  # several keys set: name the one whose value is refused
            own = [labels[k] for k in values if exc.key == k or exc.key.startswith((f"{k}.", f"{k}["))]
            what = own[0] if own else what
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
    overrides.  A key with list indices (``faults[0].onset``) is set in the base and in
    every case that sets the whole list (``faults``) itself.
    """
    data = copy.deepcopy(raw)
    notes: list[str] = []
    for key, value in values.items():
        _set_path(data, key, value, source)
        if "[" in key:
            notes += _set_in_case_lists(data, key, value, source)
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


def _set_in_case_lists(data: dict[str, Any], key: str, value: Any, source: str) -> list[str]:
    """Set the indexed ``key`` (``faults[0].onset``) in every case whose ``set`` gives the whole list
    (``faults``) itself, as a plain key wins over a case's own value; the notes on where."""
    root = key.split("[", 1)[0]
    notes = []
    for k, case in enumerate(data.get("cases") or []):
        sets = case.get("set") if isinstance(case, dict) else None
        if not isinstance(sets, dict) or not isinstance(sets.get(root), list):
            continue
        try:
            _set_path({root: sets[root]}, key, value, source)
        except ScenarioError as exc:
            raise ScenarioError(f"cases[{k}] (label {case.get('label', '')!r}): {exc.reason}", source=source, key=key) from None
        notes.append(f"{key} is also set in the {root} of cases[{k}] (label {case.get('label', '')!r})")
    return notes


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


def seed_keys(loaded: LoadedScenario) -> list[str]:
    """The seed keys of the random processes some case of ``loaded`` uses: ``network.seed`` (an acoustic
    network), ``sensing.seed`` (sensors), ``current.seed`` (a Gauss-Markov current); the keys that
    ``[monte_carlo] seeds = "per-run"`` draws for every run (:func:`draw_seeds`)."""
    specs = [c.spec for c in loaded.cases] or [loaded.spec]
    used = (
        any(sp.network.model != "ideal" for sp in specs),
        any(sp.sensing.enabled for sp in specs),
        any(sp.current.model == "gauss_markov" for sp in specs),
    )
    return [k for k, on in zip(PER_RUN_SEED_KEYS, used, strict=True) if on]


def draw_seeds(keys: Sequence[str], run_seed: int) -> dict[str, int]:
    """One 32-bit seed per key in ``keys`` for the run of seed ``run_seed`` (stream 3 of its seed sequence;
    streams 0-2 draw the parameters and the initial states)."""
    if not keys:
        return {}
    values = np.random.SeedSequence([run_seed, 3]).generate_state(len(keys), dtype=np.uint32)
    return {k: int(v) for k, v in zip(keys, values, strict=True)}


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
        rule = isinstance(fleet.initial_eta, str) and fleet.initial_eta in INITIAL_RULES
        eta = initial_rule(fleet, n) if rule else _nominal(fleet.initial_eta, n, TABLE_3_1_ETA)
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
        grid = {a.key: list(a.values) for a in self.axes}
        ident = {"grid": grid, "monte_carlo": self.n_monte_carlo, "seed": self.seed}
        return {
            **manifest_header(self.name, self.source, self.raw, ident),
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


def manifest_header(name: str, source: str, raw: dict[str, Any], ident: dict[str, Any]) -> dict[str, Any]:
    """The first keys of a store manifest: format, versions, time, the ``fingerprint`` of the scenario ``raw``
    and of what else identifies the command (``ident``), and the scenario itself."""
    sha = scenario_hash(raw)
    fingerprint = hashlib.sha256(json.dumps({"scenario_sha256": sha, **ident}, sort_keys=True, default=str).encode())
    return {
        "format": STORE_FORMAT,
        "schema_version": SCHEMA_VERSION,
        "shoal_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "fingerprint": fingerprint.hexdigest(),
        "scenario": {"name": name, "source": source, "sha256": sha, "content": raw},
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


def value_kind(values: Sequence[Any]) -> str:
    """The store column type of a parameter's values: ``bool``, ``int``, ``float`` or ``str``."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return "float"
    return "str"


def _check_values(raw: dict[str, Any], source: str, values: dict[str, Any], what: str) -> list[str]:
    return set_values(raw, source, values, what, option="--grid")[1]


def runs_fingerprint(loaded: LoadedScenario) -> str | None:
    """A digest of every built (case, scheme) run of ``loaded``: equal digests, equal runs and metrics.

    The built runs (problems, integrators, metric definitions, engines) are pickled; None where
    they cannot be (then no two scenarios are taken to be the same).
    """
    import pickle

    from shoal.study.runner import all_runs

    try:
        return hashlib.sha256(pickle.dumps(all_runs(loaded), protocol=pickle.HIGHEST_PROTOCOL)).hexdigest()
    except (pickle.PicklingError, TypeError, AttributeError, RecursionError):
        return None


def _check_axis(raw: dict[str, Any], source: str, axis: GridAxis, others: dict[str, Any]) -> list[str]:
    """Check every value of one grid axis (the other keys at ``others``); refuse an axis that changes nothing.

    An axis whose values all build the same runs (``fdi.delay`` without faults, ``network.loss``
    with the ideal network) would only repeat one run; it is a :class:`SweepError` naming the key.
    """
    notes: list[str] = []
    prints: set[str | None] = set()
    for v in axis.values:
        what = f"--grid {axis.key}={json.dumps(v)}"
        loaded, more = set_values(raw, source, {**others, axis.key: v}, what, option="--grid")
        notes += more
        prints.add(runs_fingerprint(loaded))
    if len(axis.values) > 1 and len(prints) == 1 and None not in prints:
        raise SweepError(
            f"--grid {axis.key}: every value builds the same runs, so the key changes nothing in this scenario "
            "(e.g. fdi.* without [[faults]], network.* with the ideal network, ftc.* with no scheme using it); "
            "remove it from the grid or turn on what it configures"
        )
    return notes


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
    per_run = monte_carlo and mc is not None and mc.seeds == "per-run"
    reseed = [k for k in seed_keys(loaded) if k not in mc_keys] if per_run else []
    clash = sorted({a.key for a in axes} & set(reseed))
    if clash:
        raise SweepError(
            f'--grid {clash[0]}: every Monte-Carlo run draws its own {clash[0]} ([monte_carlo] seeds = "per-run"); '
            'set monte_carlo.seeds = "fixed" in the scenario to sweep it on the grid'
        )
    # check every grid value (others at their first value) and each drawn key at a typical value
    notes: list[str] = []
    first = {a.key: a.values[0] for a in axes}
    typical = {k: mc.params[k].typical() for k in mc_keys} if mc is not None else {}
    for a in axes:
        notes += _check_axis(raw, source, a, {**{k: v for k, v in first.items() if k != a.key}, **typical})
    for k in mc_keys:
        notes += _check_values(
            raw, source, {**first, k: typical[k]}, f"monte_carlo.params.{k!r} (at its typical value {typical[k]!r})"
        )
    pairs = _pairs(loaded)
    seeds: list[int | None] = list(run_seeds(seed, monte_carlo)) if monte_carlo else [None]
    drawn: list[dict[str, Any]] = [
        {**draw_params(mc, s), **draw_seeds(reseed, s)} if (mc is not None and s is not None) else {} for s in seeds
    ]
    tasks: list[RunTask] = []
    points = list(itertools.product(*(a.values for a in axes))) if axes else [()]
    for point in points:
        gvals = {a.key: v for a, v in zip(axes, point, strict=True)}
        for s, d in zip(seeds, drawn, strict=True):
            tasks.append(RunTask(len(tasks), {**gvals, **d}, s, raw, source, pairs))
    keys = [a.key for a in axes] + mc_keys + reseed
    param_types = {k: value_kind([t.params[k] for t in tasks]) for k in keys}
    return SweepPlan(
        source, raw, axes, monte_carlo, seed if monte_carlo else None, tasks, param_types, list(dict.fromkeys(notes))
    )


# --------------------------------------------------------------------------------------------------------------
# executing runs (in a worker): a chunk of runs at a time, through the batched engine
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


@dataclass
class _Prepared:
    """The built (case, scheme) runs of one task and the (case, scheme, label, message) its preparation failed on."""

    task: RunTask
    runs: list[BuiltRun] = field(default_factory=list)
    errors: list[tuple[str, str, str, str]] = field(default_factory=list)


def perturbed_state(spec: ScenarioSpec, mc: MonteCarloSpec, run_seed: int, source: str) -> tuple[FloatArray, FloatArray]:
    """The initial (eta, nu) of one draw: ``build_initial(perturb_initial(spec, mc, run_seed), ...)``, the
    same numbers (the nominal states, scaled, plus the draws) without validating a copy of the spec."""
    n = len(spec.fleet.vehicles)
    eta, nu = build_initial(spec, n, source)
    if mc.initial_eta is not None:
        eta = eta + _draw_state(_rng(run_seed, 1), mc.initial_eta, n)
    if mc.initial_nu is not None:
        nu = nu + _draw_state(_rng(run_seed, 2), mc.initial_nu, n)
    if not (np.isfinite(eta).all() and np.isfinite(nu).all()):
        return build_initial(perturb_initial(spec, mc, run_seed), n, source)  # raises, naming the key
    return eta, nu


def _with_state(run: BuiltRun, eta0: FloatArray, nu0: FloatArray, source: str) -> BuiltRun:
    """``run`` with the initial states ``eta0``, ``nu0`` (copied: every run owns its arrays; the rest of
    the built run does not depend on them)."""
    try:
        problem = replace(run.problem, eta0=eta0.copy(), nu0=nu0.copy(), metadata=dict(run.problem.metadata))
    except SimulationError as exc:
        raise ScenarioError(str(exc), source=source, key="fleet") from None
    return replace(run, problem=problem)


#: The parameter of a network's seed: tasks that differ only in it share their build (:func:`_prepare`).
NETWORK_SEED = "network.seed"


def _with_network_seed(run: BuiltRun, seed: Any) -> BuiltRun:
    """``run`` with its network block's seed ``seed`` (what building the scenario with ``network.seed = seed``
    gives: the seed is read only when the network draws); its diagram is left to be built again from the
    problem (:meth:`shoal.api.Scenario.diagram`).  A run without a network is returned as it is."""
    net = run.problem.network
    if net is None or not hasattr(net, "seed"):
        return run
    problem = replace(run.problem, network=replace(net, seed=int(seed)), metadata=dict(run.problem.metadata))  # type: ignore[type-var]
    return replace(run, problem=problem, diagram=None)


def _prepare(tasks: Sequence[RunTask]) -> list[_Prepared]:
    """Load and build every task, once per distinct parameter set.

    Tasks with the same parameters (the Monte-Carlo draws of a grid point
    that draw only initial states) share the loaded scenario and the built
    controllers, graphs and reference (so the batched engine samples the
    reference once); only the perturbed initial states differ.  So do tasks
    that differ in their network seed only (``[monte_carlo] seeds = "per-run"``):
    each run's network block is the shared one with the task's seed
    (:func:`_with_network_seed`), the run it builds to.
    """
    loaded_by_key: dict[str, LoadedScenario | BaseException] = {}
    built: dict[tuple[str, str], list[BuiltRun] | BaseException] = {}
    out = []
    for task in tasks:
        prep = _Prepared(task)
        out.append(prep)
        shared = {k: v for k, v in task.params.items() if k != NETWORK_SEED}
        # tasks of one sweep share their raw scenario; ``shoal tune`` gives each candidate its own
        key = f"{id(task.raw)}:{json.dumps(shared, sort_keys=True, default=str)}"
        if key not in loaded_by_key:
            try:
                data, _ = apply_values(task.raw, shared, task.source)
                loaded_by_key[key] = load_raw(data, task.source)
            except Exception as exc:
                loaded_by_key[key] = exc
        loaded = loaded_by_key[key]
        if isinstance(loaded, BaseException):
            prep.errors += [(c, s, lab, _reason(loaded)) for c, s, lab in task.pairs]
            continue
        mc = loaded.spec.monte_carlo
        perturbs = mc is not None and task.seed is not None and (mc.initial_eta is not None or mc.initial_nu is not None)
        for case in loaded.cases:
            pairs = [p for p in task.pairs if p[0] == case.label]
            if (key, case.label) not in built:
                try:
                    built[(key, case.label)] = build_runs(case.spec, task.source, case.label)
                except Exception as exc:
                    built[(key, case.label)] = exc
            base = built[(key, case.label)]
            if isinstance(base, BaseException):
                prep.errors += [(c, s, lab, _reason(base)) for c, s, lab in pairs]
                continue
            if NETWORK_SEED in task.params:
                base = [_with_network_seed(r, task.params[NETWORK_SEED]) for r in base]
            if not perturbs:
                prep.runs.extend(base)
                continue
            assert mc is not None and task.seed is not None
            try:
                eta0, nu0 = perturbed_state(case.spec, mc, task.seed, task.source)
                prep.runs.extend(_with_state(r, eta0, nu0, task.source) for r in base)
            except Exception as exc:
                prep.errors += [(c, s, lab, _reason(exc)) for c, s, lab in pairs]
    return out


def _simulate_all(
    runs: Sequence[BuiltRun], n_threads: int | None, every_signal: bool = False
) -> list[tuple[Result | BaseException, float]]:
    """(result or the exception it raised, wall seconds) of every run, in order.

    Runs with ``simulation.engine = "auto"`` and the same integrator,
    decimation and divergence threshold go through one
    :func:`~shoal.sim.batch.simulate_batch` call (the SIMD kernel for the
    problems it supports, the compiled per-problem kernel for the rest); a
    problem's numbers do not depend on its batch mates.  If the call raises,
    each of its problems is run alone so that only the bad one fails.  Runs
    that ask for a particular engine run alone through
    :func:`~shoal.sim.simulate.simulate`.  The batched runs record only the
    signals their metrics read (:func:`~shoal.metrics.definitions.signals_used`;
    the others are NaN placeholders) unless ``every_signal``.
    """
    out: list[tuple[Result | BaseException, float] | None] = [None] * len(runs)
    groups: dict[tuple[str, int, float], list[int]] = {}
    for k, run in enumerate(runs):
        if run.engine == "auto":
            groups.setdefault((repr(run.integrator), run.record_every, run.divergence_threshold), []).append(k)
            continue
        t0 = time.perf_counter()
        try:
            res: Result | BaseException = simulate(
                run.problem,
                integrator=run.integrator,
                record_every=run.record_every,
                divergence_threshold=run.divergence_threshold,
                engine=run.engine,  # type: ignore[arg-type]
            )
        except Exception as exc:
            res = exc
        out[k] = (res, time.perf_counter() - t0)
    for idx in groups.values():
        first = runs[idx[0]]
        t0 = time.perf_counter()

        # record only what the runs' metrics read (the SIMD kernel then writes and allocates a third as much)
        signals = None if every_signal else list(dict.fromkeys(s for k in idx for s in signals_used(runs[k].metrics)))

        def batch(ks: Sequence[int], first: BuiltRun = first, signals: list[str] | None = signals) -> list[Result]:
            return simulate_batch(
                [runs[k].problem for k in ks], first.integrator, first.record_every, first.divergence_threshold, n_threads,
                signals=signals,
            )  # fmt: skip

        results: list[Result | BaseException]
        try:
            results = list(batch(idx))
        except Exception:
            results = []
            for k in idx:
                try:
                    results.append(batch([k])[0])
                except Exception as exc:
                    results.append(exc)
        share = (time.perf_counter() - t0) / len(idx)
        for k, res in zip(idx, results, strict=True):
            out[k] = (res, share)
    return [o for o in out if o is not None]


def _metrics_all(
    runs: Sequence[BuiltRun], results: Sequence[Result], threads: int
) -> list[dict[str, FloatArray] | BaseException]:
    """Metrics of every finished run, on stacked arrays per metric definition (:mod:`shoal.metrics.batched`)."""
    out: list[dict[str, FloatArray] | BaseException | None] = [None] * len(runs)
    by_spec: dict[MetricSpec, list[int]] = {}
    for k, run in enumerate(runs):
        by_spec.setdefault(run.metrics, []).append(k)
    for spec, idx in by_spec.items():
        try:
            for k, m in zip(idx, batched_metrics([results[k] for k in idx], spec, threads=threads), strict=True):
                out[k] = m
        except Exception:
            for k in idx:  # find the run that fails
                try:
                    out[k] = batched_metrics([results[k]], spec)[0]
                except Exception as exc:
                    out[k] = exc
    return [o for o in out if o is not None]


#: Chunks in flight in the sequential backend (one in a kernel, one in Python; see ``SweepBackend._run_pipelined``).
PIPELINE_DEPTH = 2


def _execute(
    tasks: Sequence[RunTask], n_threads: int | None = None, every_signal: bool = False
) -> tuple[list[list[RunOutcome]], list[list[tuple[str, str, str, str, float]]]]:
    """Run ``tasks`` together: per task its outcomes and its errors (case, scheme, label, message, wall_s).

    The outcomes' results hold only the signals the metrics read unless ``every_signal``.
    """
    t0 = time.perf_counter()
    prepared = _prepare(tasks)
    flat = [(i, run) for i, p in enumerate(prepared) for run in p.runs]
    prep_share = (time.perf_counter() - t0) / max(len(flat), 1)
    # one compiled kernel call at a time (the engines' lock, simd_driver.KERNEL_LOCK): the other chunk in flight
    # lays out its problems and builds its results outside it
    sims = _simulate_all([r for _, r in flat], n_threads, every_signal)
    ok = [k for k, (res, _) in enumerate(sims) if isinstance(res, Result) and res.status == "ok"]
    t1 = time.perf_counter()
    threads = n_threads if n_threads is not None else (os.cpu_count() or 1)
    metrics = _metrics_all([flat[k][1] for k in ok], [sims[k][0] for k in ok], threads)  # type: ignore[misc]
    metric_share = (time.perf_counter() - t1) / max(len(ok), 1)
    metrics_of = dict(zip(ok, metrics, strict=True))
    outcomes: list[list[RunOutcome]] = [[] for _ in tasks]
    errors: list[list[tuple[str, str, str, str, float]]] = [[(*e, prep_share) for e in p.errors] for p in prepared]
    for k, ((i, run), (res, wall)) in enumerate(zip(flat, sims, strict=True)):
        m = metrics_of.get(k, {})
        wall += prep_share + (metric_share if k in metrics_of else 0.0)
        if isinstance(res, BaseException):
            errors[i].append((run.case, run.scheme, run.label, _reason(res), wall))
        elif isinstance(m, BaseException):
            errors[i].append((run.case, run.scheme, run.label, _reason(m), wall))
        else:
            if m and res.metadata.get("fdi_source") == "estimator":  # the computed FDI's own metrics (fdi_table.FDI_METRICS)
                m = {**m, **fdi_metrics(run, res)}
            outcomes[i].append(RunOutcome(run.case, run.scheme, run.label, res, m, wall))
    return outcomes, errors


@dataclass
class RunRecord:
    """The finished runs of one chunk: metric rows as columns, and one run row per (run, case, scheme).

    ``results`` maps every column of the ``results`` parts to an array with one
    entry per row (string columns as :class:`~shoal.study.store.Coded`).
    """

    run_ids: list[int]
    results: dict[str, Any]
    run_rows: list[dict[str, Any]]

    @property
    def statuses(self) -> list[str]:
        """Status of each (run, case, scheme)."""
        return [str(r["status"]) for r in self.run_rows]

    @property
    def n_rows(self) -> int:
        """Number of metric rows."""
        return len(self.results["value"]) if self.results else 0

    @property
    def result_rows(self) -> list[dict[str, Any]]:
        """The metric rows as dicts (slow for big chunks; the store takes the columns)."""
        cols = {k: (v.values() if isinstance(v, Coded) else list(v)) for k, v in self.results.items()}
        return [{k: cols[k][j] for k in cols} for j in range(self.n_rows)]


class _Columns:
    """Accumulates the metric rows of a chunk as columns (see :class:`RunRecord`)."""

    def __init__(self, param_keys: Sequence[str]) -> None:
        self.param_keys = list(param_keys)
        self.values: list[FloatArray] = []
        self.row_task: list[NDArray[np.int64]] = []
        self.case: list[NDArray[np.int32]] = []
        self.scheme: list[NDArray[np.int32]] = []
        self.agent: list[NDArray[np.int32]] = []
        self.metric: list[NDArray[np.int32]] = []
        self.labels: dict[str, dict[str, int]] = {c: {} for c in ("case", "scheme", "agent", "metric")}
        #: (metric names, agents, case, scheme) -> that block's code columns (the same for every run)
        self._codes: dict[tuple[tuple[str, ...], int, str, str], tuple[NDArray[np.int32], ...]] = {}

    def _code(self, column: str, label: str) -> int:
        table = self.labels[column]
        return table.setdefault(label, len(table))

    def add(self, task_index: int, o: RunOutcome) -> None:
        """The rows of one finished (case, scheme): per metric, agents 1..N then ``team``, each x, y, psi."""
        if not o.metrics:
            return
        names = list(o.metrics)
        per = np.stack([o.metrics[m] for m in names])  # (M, N, 3)
        m, n = per.shape[0], per.shape[1]
        block = np.concatenate([per, team_rms_stacked(per)[:, None, :]], axis=1)  # (M, N + 1, 3)
        rows = block.size
        self.values.append(block.reshape(-1).astype(float))
        self.row_task.append(np.full(rows, task_index, dtype=np.int64))
        key = (tuple(names), n, o.case, o.scheme)
        if key not in self._codes:  # labels coded in the order case, scheme, agents, metrics
            case_code, scheme_code = self._code("case", o.case), self._code("scheme", o.scheme)
            agents = [self._code("agent", str(a + 1)) for a in range(n)] + [self._code("agent", "team")]
            self._codes[key] = (
                np.full(rows, case_code, dtype=np.int32),
                np.full(rows, scheme_code, dtype=np.int32),
                np.tile(np.repeat(np.array(agents, dtype=np.int32), 3), m),
                np.repeat(np.array([self._code("metric", x) for x in names], dtype=np.int32), (n + 1) * 3),
            )
        case, scheme, agent, metric = self._codes[key]  # shared, only ever concatenated
        self.case.append(case)
        self.scheme.append(scheme)
        self.agent.append(agent)
        self.metric.append(metric)

    def columns(self, tasks: Sequence[RunTask]) -> dict[str, Any]:
        """Every column of the ``results`` parts."""
        if not self.values:
            return {}
        ti = np.concatenate(self.row_task)
        cols: dict[str, Any] = {"run_id": np.array([t.run_id for t in tasks], dtype=np.int64)[ti]}
        for key in self.param_keys:
            cols[key] = Coded(np.asarray(ti, dtype=np.int32), tuple(t.params[key] for t in tasks))
        cols["seed"] = Coded(np.asarray(ti, dtype=np.int32), tuple(t.seed for t in tasks))
        for name, parts in (("case", self.case), ("scheme", self.scheme), ("agent", self.agent)):
            cols[name] = Coded(np.concatenate(parts), tuple(self.labels[name]))
        cols["dof"] = Coded(np.tile(np.arange(3, dtype=np.int32), len(ti) // 3), DOF_EARTH)
        cols["metric"] = Coded(np.concatenate(self.metric), tuple(self.labels["metric"]))
        cols["value"] = np.concatenate(self.values)
        return cols


def execute_chunk(tasks: Sequence[RunTask], n_threads: int | None = None) -> RunRecord:
    """Run the tasks of one chunk together and turn them into store rows; never raises for a failing run.

    ``n_threads``: numba threads of the batched engine (default: all).  The
    numbers of a run do not depend on the chunk it is run in.
    """
    outcomes, errors = _execute(tasks, _thread_count(n_threads))
    cols = _Columns(list(tasks[0].params) if tasks else [])
    run_rows: list[dict[str, Any]] = []
    for i, task in enumerate(tasks):
        base = {"run_id": task.run_id, **task.params, "seed": task.seed}
        rows = [
            {**base, "case": c, "scheme": s, "label": lab, "status": STATUS_ERROR, "t_diverged": math.nan}
            | {"message": msg, "wall_s": wall}
            for c, s, lab, msg, wall in errors[i]
        ]
        for o in outcomes[i]:
            td = o.result.t_diverged
            meta = o.result.metadata
            rows.append(
                {**base, "case": o.case, "scheme": o.scheme, "label": o.label, "status": o.result.status}
                | {"t_diverged": math.nan if td is None else float(td), "message": o.result.message, "wall_s": o.elapsed}
                | {"engine": str(meta.get("engine", "")), "engine_reason": str(meta.get("engine_reason", ""))}
            )
            cols.add(i, o)
        order = {(c, s): k for k, (c, s, _) in enumerate(task.pairs)}
        rows.sort(key=lambda r: order.get((str(r["case"]), str(r["scheme"])), len(order)))
        run_rows += rows
    return RunRecord([t.run_id for t in tasks], cols.columns(tasks), run_rows)


def execute_run(task: RunTask) -> RunRecord:
    """Run one task and turn it into store rows (:func:`execute_chunk` of one task)."""
    return execute_chunk([task])


def execute_outcomes(
    tasks: Sequence[RunTask], n_threads: int | None = None, every_signal: bool = False
) -> tuple[list[list[RunOutcome]], list[list[tuple[str, str, str, str, float]]]]:
    """Run ``tasks`` together as a sweep chunk does (one batched engine call per integrator), without store rows.

    Per task: its outcomes, and its errors (case, scheme, label, message, wall seconds); the results
    hold only the signals the metrics read unless ``every_signal``.  ``shoal tune`` evaluates a
    population of candidates over a scenario set with it.
    """
    return _execute(tasks, _thread_count(n_threads), every_signal)


def _thread_count(n_threads: int | None) -> int | None:
    """``n_threads`` clipped to numba's thread pool (None: numba's current setting)."""
    if n_threads is None:
        return None
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a core dependency
        return None
    return max(1, min(int(n_threads), int(getattr(numba.config, "NUMBA_NUM_THREADS"))))  # noqa: B009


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
    outcomes, errors = _execute([task], every_signal=True)
    if errors[0]:
        case, scheme, _, message, _ = errors[0][0]
        raise SweepError(f"run {run_id} (case {case!r}, scheme {scheme}) failed: {message}")
    return outcomes[0]


# --------------------------------------------------------------------------------------------------------------
# executing a sweep
# --------------------------------------------------------------------------------------------------------------
class SweepBackend:
    """Runs chunks of tasks and yields one record per chunk as they finish; ``close`` stops what is left.

    ``work(chunk, n_threads)`` turns one chunk into its record (default :func:`execute_chunk`, the formation
    sweeps' batched engine; the path-following sweeps pass theirs); it must be picklable for the process and
    Dask backends, and the tasks must have a ``run_id`` (what :attr:`failures` names when a chunk is lost).
    """

    def __init__(self, kind: str, workers: int, cluster: str | None, work: Callable[..., Any] = execute_chunk) -> None:
        self.kind = kind
        self.workers = workers
        self.cluster = cluster
        self.work = work
        self.failures: list[tuple[int, str]] = []  # (run_id, why) of tasks the backend lost
        self._executor: Any = None
        self._client: Any = None

    def run(self, chunks: Sequence[Sequence[Any]]) -> Iterator[Any]:
        if self.kind == "sequential":
            yield from self._run_pipelined(chunks)
            return
        if self.kind == "dask":
            yield from self._run_dask(chunks)
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # each process gets its share of the cores for the batched engine's threads; "spawn", because the
        # engine's OpenMP threads in this process make fork() unsafe
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        ctx = multiprocessing.get_context("spawn")
        self._executor = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        futures = {self._executor.submit(self.work, list(c), threads): c for c in chunks}
        for fut in as_completed(futures):
            exc = fut.exception()
            if exc is not None:
                self.failures += [(t.run_id, f"{type(exc).__name__}: {exc}") for t in futures[fut]]
                continue
            yield fut.result()

    def _run_pipelined(self, chunks: Sequence[Sequence[Any]]) -> Iterator[Any]:
        """The chunks in this process, in order, two at a time in two threads.

        The batched engine's kernels release the GIL and take every core, one kernel call at a time
        (``shoal.sim.engines.simd_driver.KERNEL_LOCK``); while one chunk is there, the other is
        prepared and laid out for the engine or has its results, metrics and rows built (Python,
        single-threaded), so those no longer wait for the kernel nor the kernel for them.
        Each chunk's numbers are those it gets alone, and the records come back in chunk order.
        """
        if len(chunks) < 2:
            for c in chunks:
                yield self.work(c)
            return
        from concurrent.futures import ThreadPoolExecutor

        self._executor = ThreadPoolExecutor(max_workers=PIPELINE_DEPTH, thread_name_prefix="shoal-sweep")
        pending: deque[Any] = deque()
        for c in chunks:
            pending.append(self._executor.submit(self.work, c))
            if len(pending) == PIPELINE_DEPTH:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()

    def _run_dask(self, chunks: Sequence[Sequence[Any]]) -> Iterator[Any]:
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
        futures = self._client.map(self.work, [list(c) for c in chunks], pure=False)
        ids = {f.key: c for f, c in zip(futures, chunks, strict=True)}
        for fut in as_completed(futures):
            if fut.status != "finished":
                self.failures += [(t.run_id, f"dask task {fut.status}: {fut.exception()}") for t in ids[fut.key]]
                continue
            yield fut.result()

    def close(self, interrupted: bool) -> None:
        if self._executor is not None:
            if interrupted:
                for p in list((getattr(self._executor, "_processes", None) or {}).values()):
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
    chunk_size: int = 0

    @property
    def n_failed(self) -> int:
        """(run, case, scheme) entries that did not finish ok (over the whole store)."""
        return sum(v for k, v in self.status_counts.items() if k != "ok")


#: progress(runs finished (incl. resumed), total runs, latest chunk's record or None)
SweepProgress = Callable[[int, int, RunRecord | None], None]


#: Simulations per chunk that ``chunk_size=None`` aims at (enough to fill the batched engine's lanes and threads).
AUTO_CHUNK_PROBLEMS = 128
#: Memory for one chunk's recorded trajectories that ``chunk_size=None`` stays within (bytes; two
#: chunks are in flight at once, :data:`PIPELINE_DEPTH`).
AUTO_CHUNK_BYTES = 1 << 29
_RECORDED_ARRAYS = 9  # (T, N, 3) arrays of a Result (eta, nu, tau, tau_applied, z1d, z1d_dot, u, and kernel buffers)


def auto_chunk_size(plan: SweepPlan, n_todo: int, workers: int = 1) -> int:
    """Runs per chunk: about :data:`AUTO_CHUNK_PROBLEMS` simulations, within :data:`AUTO_CHUNK_BYTES`.

    Each worker gets at least one chunk; the recorded size of a run is
    estimated from the base scenario (``t_final / dt / record_every`` samples
    of every agent, per (case, scheme)).
    """
    per_run = max(len(plan.tasks[0].pairs), 1) if plan.tasks else 1
    runs = max(1, AUTO_CHUNK_PROBLEMS // per_run)
    try:
        spec = load_raw(plan.raw, plan.source).spec
        sim = spec.simulation
        samples = (sim.t_final / sim.dt) / sim.record_every + 2
        run_bytes = per_run * samples * len(spec.fleet.vehicles) * 3 * 8 * _RECORDED_ARRAYS
        runs = min(runs, max(1, int(AUTO_CHUNK_BYTES // max(run_bytes, 1.0))))
    except (ShoalError, ValidationError, TypeError, ValueError, AttributeError):
        pass
    return max(1, min(runs, math.ceil(n_todo / max(workers, 1)) if n_todo else runs))


def run_sweep(
    plan: SweepPlan,
    out: Path,
    *,
    workers: int = 1,
    cluster: str | None = None,
    chunk_size: int | None = None,
    progress: SweepProgress | None = None,
    after_chunk: Callable[[int], None] | None = None,
    backend: str = "auto",
) -> SweepReport:
    """Run (or resume) a sweep into the store ``out``.

    The runs still to do are cut into chunks of ``chunk_size`` runs (None:
    :func:`auto_chunk_size`); the runs of a chunk are simulated together by
    the batched engine (:func:`~shoal.sim.batch.simulate_batch`), their
    metrics computed on stacked arrays (:mod:`shoal.metrics.batched`), and
    the chunk is committed as one part of the store.  A run's numbers do not
    depend on the chunking, the backend or the thread count.

    ``backend``: ``auto`` (``sequential`` for one worker, else ``process``),
    ``sequential`` (this process; the engine uses every core through its
    threads), ``process`` (``workers`` local processes, each with its share
    of the cores) or ``dask`` (implied by ``cluster``).
    ``after_chunk(n_chunks_written)`` is called after each chunk (a test hook).
    On ``KeyboardInterrupt`` the finished chunks are written before it propagates.
    """
    if chunk_size is not None and chunk_size < 1:
        raise SweepError(f"--chunk-size must be >= 1, got {chunk_size}")
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    store = SweepStore.create_or_resume(Path(out), plan.manifest(), describe_difference)
    done = store.finished_run_ids()
    todo = [t for t in plan.tasks if t.run_id not in done]
    if cluster is not None:
        backend = "dask"
    if backend == "auto":
        backend = "sequential" if workers == 1 else "process"
    size = chunk_size if chunk_size is not None else auto_chunk_size(plan, len(todo), workers if backend != "sequential" else 1)
    chunks = [todo[k : k + size] for k in range(0, len(todo), size)]
    engine = SweepBackend(backend, workers, cluster)
    pending: list[RunRecord] = []
    written = 0
    n_done = len(done)

    def commit(rec: RunRecord) -> None:
        nonlocal written
        store.write_chunk(rec.results, rec.run_rows)
        pending.remove(rec)
        written += 1
        if after_chunk is not None:
            after_chunk(written)

    if progress is not None:
        progress(n_done, len(plan.tasks), None)
    interrupted = False
    executed = 0
    try:
        for rec in engine.run(chunks):
            pending.append(rec)
            commit(rec)
            executed += len(rec.run_ids)
            n_done += len(rec.run_ids)
            if progress is not None:
                progress(n_done, len(plan.tasks), rec)
    except KeyboardInterrupt:
        interrupted = True
        # The interrupt may have landed inside commit(), after its chunk was committed but before it left
        # the pending list: drop what is already committed so no run is written twice.
        committed = store.finished_run_ids()
        for rec in [r for r in pending if not set(r.run_ids) & committed]:
            store.write_chunk(rec.results, rec.run_rows)
        raise
    finally:
        engine.close(interrupted)
    counts = store.status_counts()
    return SweepReport(store.path, len(plan.tasks), len(done), executed, counts, engine.failures, chunk_size=size)


# --------------------------------------------------------------------------------------------------------------
# summary
# --------------------------------------------------------------------------------------------------------------
def summary_tables(store: Path | SweepStore) -> tuple[list[str], Any, Any]:
    """(group columns, per-metric statistics, run status counts) of a store, as DataFrames.

    Statistics are over the runs of each group (the swept parameters, case
    and scheme; Monte-Carlo draws are aggregated) and dof group (``dofs``:
    ``"x, y"`` or ``"psi"``, as the summary of ``shoal run``; metres are never
    pooled with radians, nor the positions' times with the heading's): ``n``
    finite values, mean, std, worst (max; every shoal metric is better
    smaller) of the team RMS over the agents and the group's dofs of each run,
    its ``unit``, and the run id of the worst one.
    """
    import pandas as pd

    from shoal.study.tables import DOF_GROUP_OF, effort_signal_of, group_unit

    st = store if isinstance(store, SweepStore) else SweepStore.open(Path(store))
    grid_keys = list((st.manifest.get("grid") or {}).keys())
    signal = effort_signal_of((st.manifest.get("scenario") or {}).get("content"))
    res = st.results()
    runs = st.runs()
    groups = [*grid_keys, "case", "scheme"]
    res = res[res["agent"] != "team"].copy()
    res["sq"] = res["value"] ** 2
    res["dofs"] = res["dof"].astype(str).map(DOF_GROUP_OF).fillna(res["dof"].astype(str))
    per_run = (
        res.groupby(["run_id", *groups, "metric", "dofs"], dropna=False, sort=False)["sq"]
        .agg(lambda s: float(np.sqrt(s.mean())) if s.notna().any() else math.nan)
        .rename("value")
        .reset_index()
    )

    def worst_id(frame: pd.DataFrame) -> Any:
        f = frame.dropna(subset=["value"])
        return int(f.loc[f["value"].idxmax(), "run_id"]) if len(f) else None

    rows = []
    for key, frame in per_run.groupby([*groups, "metric", "dofs"], dropna=False, sort=True):
        vals = frame["value"].to_numpy(dtype=float)
        fin = vals[np.isfinite(vals)]
        named = dict(zip([*groups, "metric", "dofs"], key, strict=True))
        rows.append(
            {
                **named,
                "unit": group_unit(str(named["metric"]), str(named["dofs"]), signal),
                "n": int(fin.size),
                "nan": int(vals.size - fin.size),
                "mean": float(fin.mean()) if fin.size else math.nan,
                "std": float(fin.std(ddof=1)) if fin.size > 1 else math.nan,
                "worst": float(fin.max()) if fin.size else math.nan,
                "worst_run": worst_id(frame),
            }
        )
    columns = [*groups, "metric", "dofs", "unit", "n", "nan", "mean", "std", "worst", "worst_run"]
    stats = pd.DataFrame(rows, columns=columns)
    order = {m: k for k, m in enumerate(dict.fromkeys(per_run["metric"]))}
    dof_order = {g: k for k, g in enumerate(dict.fromkeys(DOF_GROUP_OF.values()))}
    stats["_order"] = stats["metric"].map(order) * len(dof_order) + stats["dofs"].map(dof_order).fillna(len(dof_order))
    stats = stats.sort_values("_order", kind="stable").drop(columns="_order").reset_index(drop=True)
    status = (
        runs.groupby([*groups, "status"], dropna=False, sort=True).size().unstack("status", fill_value=0).reset_index()
        if len(runs)
        else pd.DataFrame(columns=groups)
    )
    return groups, stats, status
