"""Property test: mutated bundled scenarios never crash ``shoal run``.

Hypothesis takes a bundled scenario, applies one to three mutations (a value
replaced by another type, an out-of-range number, nan/inf, an odd
expression; a key deleted; an unknown key added) and runs
``shoal run FILE --out DIR --no-figures --no-report`` in-process.  Every
outcome must be exit 0 (ran), 2 (bad input, one line) or 3 (a run
diverged), with no traceback.

To keep each example fast the runs are shortened (``t_final = 1``,
``dt = 0.05``, the numpy engine) unless a mutation touches those keys, and
the memory limit is lowered to 64 MiB so that a mutated ``t_final`` or ``dt``
is refused by the memory check rather than simulated for minutes.  CI cost:
50 examples (``max_examples``), no deadline; about 10 s on a 2-core machine
once the kernels are compiled (a mutation that selects ``engine = "simd"`` or
``"numba"`` compiles them on a fresh cache, ~30 s once).  Run it with
``--hypothesis-show-statistics`` to see the spread of exit codes.
"""

from __future__ import annotations

import copy
import tempfile
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.scenarios.loader import BUNDLED_PACKAGE, bundled_names
from shoal.scenarios.preflight import MEMORY_LIMIT_ENV

runner = CliRunner()

NAMES = bundled_names()
SHORT = {"t_final": 1.0, "dt": 0.05, "engine": "numpy"}

ODD_EXPRESSIONS = [
    "9**9**9",
    "10**400",
    "1/0",
    "-" * 3000 + "t",
    "-" * 200 + "t",
    "log(-1)",
    "exp(1000)",
    "sqrt(t-100)",
    "1/(t-0.5)",
    "t**-1",
    "sin(",
    "__import__('os')",
    "t.real",
    "lambda: 1",
    "x",
    "",
    "   ",
    "[1, 2]",
    "pinned = [...]",
    "[[faults]]",
    "1e400",
    "abs(t)**0.5",
    "tan(t)",
]
NUMBERS = [0, -1, 1, 2, 7, 10**6, -(10**9), 0.0, -0.5, 0.5, 1e-300, 1e300, float("nan"), float("inf"), -float("inf")]
VALUES: st.SearchStrategy[Any] = st.one_of(
    st.sampled_from(NUMBERS),
    st.sampled_from(ODD_EXPRESSIONS),
    st.booleans(),
    st.sampled_from(
        ["zero", "thesis", "all", "rk4", "DOP853", "euler", "simd", "numba", "loe", "lock", "perfect", "reports", "G3", "fig3.2"]
    ),
    st.lists(st.sampled_from([0, 1, 2, -1, 0.5, "a"]), max_size=4),
    st.lists(st.lists(st.sampled_from([0, 1, 3, 7]), min_size=1, max_size=3), max_size=4),
    st.builds(dict),  # a fresh empty table each time (st.just({}) would be shared and mutated)
    st.dictionaries(st.sampled_from(["a", "lambda1", "enabled", "x"]), st.sampled_from([1, "x", True]), max_size=2),
)


def _raw(name: str) -> dict[str, Any]:
    group, _, stem = name.partition("/")
    text = resources.files(BUNDLED_PACKAGE).joinpath(group, f"{stem}.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key and list index of a parsed TOML document (tables included)."""
    out: list[tuple[Any, ...]] = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path[:-1]:
        doc = doc[p]
    return doc


@st.composite
def mutated(draw: st.DrawFn) -> tuple[str, dict[str, Any], list[str]]:
    name = draw(st.sampled_from(NAMES))
    doc = _raw(name)
    touched: list[str] = []
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        path = draw(st.sampled_from(paths))
        parent = _parent(doc, path)
        op = draw(st.sampled_from(["perturb", "perturb", "replace", "delete", "extra", "expression"]))
        value = parent[path[-1]]
        if op == "perturb" and isinstance(value, int | float) and not isinstance(value, bool):
            parent[path[-1]] = value * draw(st.sampled_from([0, -1, 0.5, 2, 10, 1e3])) + draw(st.sampled_from([0, 0.01, 1]))
        elif op == "perturb" and isinstance(value, list) and value:
            k = draw(st.integers(0, len(value) - 1))
            if draw(st.booleans()):
                del value[k]
            else:
                value.insert(k, copy.deepcopy(value[k]))
        elif op == "perturb" and isinstance(value, str):
            parent[path[-1]] = draw(st.sampled_from([*ODD_EXPRESSIONS, value + "*2", value.upper(), value[:-1]]))
        elif op == "extra":
            table = parent if isinstance(parent, dict) else doc
            table[draw(st.sampled_from(["dtt", "lambda9", "severity", "pinned", "extra_key"]))] = draw(VALUES)
        elif op == "delete":
            del parent[path[-1]]
        elif op == "expression":
            ref = doc.setdefault("reference", {})
            if isinstance(ref, dict):
                ref[draw(st.sampled_from(["x", "y", "psi"]))] = draw(st.sampled_from(ODD_EXPRESSIONS))
        else:
            parent[path[-1]] = draw(VALUES)
        touched.append(".".join(str(p) for p in path))
    return name, doc, touched


def _shorten(doc: dict[str, Any], touched: list[str]) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    sim = out.get("simulation")
    if sim is None:
        sim = out["simulation"] = {}
    if isinstance(sim, dict):
        for key, value in SHORT.items():
            if not any(t == "simulation" or t.startswith(f"simulation.{key}") for t in touched):
                sim[key] = value
    return out


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=mutated())
def test_mutated_scenarios_exit_0_2_or_3_without_traceback(
    case: tuple[str, dict[str, Any], list[str]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    name, doc, touched = case
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "64MiB")
    try:
        text = tomli_w.dumps(_shorten(doc, touched))
    except (TypeError, ValueError):  # not representable in TOML (e.g. a table inside an inline array)
        return
    work = Path(tempfile.mkdtemp(dir=tmp_path))  # a fresh directory per example
    path = work / "mutated.toml"
    path.write_text(text, encoding="utf-8")
    out = work / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out), "--no-figures", "--no-report", "-q"])
    event(f"exit code {result.exit_code}")  # the spread of outcomes: pytest --hypothesis-show-statistics
    where = f"{name} mutated at {touched}:\n{text[:2000]}\n--- output:\n{result.output[-3000:]}"
    assert result.exception is None or isinstance(result.exception, SystemExit), f"{result.exception!r}\n{where}"
    assert result.exit_code in (0, 2, 3), where
    assert "Traceback" not in result.output, where
    if result.exit_code == 2:
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), where
