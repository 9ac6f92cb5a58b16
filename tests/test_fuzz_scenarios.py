"""Property test: mutated bundled scenarios never crash ``shoal run``.

Hypothesis takes a bundled scenario, applies one to three mutations (a value
replaced by another type, an out-of-range number, nan/inf, an odd
expression; a key deleted; an unknown key added) and runs
``shoal run FILE --out DIR --no-figures --no-report`` in-process.  Every
outcome must be exit 0 (ran), 2 (bad input, one line) or 3 (a run
diverged), with no traceback.

To keep each example fast the runs are shortened (``t_final = 1``,
``dt = 0.05``, the numpy engine, a steady-state window of 0.25 s and the fault
onsets and detections inside the run) unless a mutation touches those keys, and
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


#: Event times moved inside the shortened run (a fault or a detection after its end is refused before it starts).
EVENTS = {"onset": 0.3, "detected_at": 0.5, "delay": 0.2}


def _events_inside(node: Any, path: str, touched: list[str]) -> None:
    """Move every fault onset, detection time and FDI delay (tables and dotted [[cases]] keys) inside the run."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in list(items):
        where = f"{path}.{k}" if path else str(k)
        name = str(k).rpartition(".")[2]
        if name in EVENTS and isinstance(v, int | float) and not isinstance(v, bool):
            if not any(t.startswith(where) or where.startswith(t) for t in touched):
                node[k] = EVENTS[name]
        else:
            _events_inside(v, where, touched)


def _shorten(doc: dict[str, Any], touched: list[str]) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    sim = out.get("simulation")
    if sim is None:
        sim = out["simulation"] = {}
    if isinstance(sim, dict):
        for key, value in SHORT.items():
            if not any(t == "simulation" or t.startswith(f"simulation.{key}") for t in touched):
                sim[key] = value
    metrics = out.setdefault("metrics", {})
    if isinstance(metrics, dict) and not any(t.startswith("metrics") for t in touched):
        metrics["steady_window"] = 0.25  # shorter than the shortened run
    _events_inside(out, "", touched)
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


# ----------------------------------------------------------------------------------------------------------------
# Any bytes at all: loading and validation only (no simulation), so a few seconds in all.
# Every file is loaded, or refused with one ShoalError line (what the CLI prints with exit code 2).
# ----------------------------------------------------------------------------------------------------------------

VALID = resources.files(BUNDLED_PACKAGE).joinpath("thesis", "3.7.2.toml").read_bytes()


def _load_or_refuse(data: bytes, tmp_path: Path) -> str:
    """Load ``data`` as a scenario file; return "loaded" or the one-line refusal (anything else fails the test)."""
    from shoal.errors import ShoalError
    from shoal.scenarios.loader import load_scenario
    from shoal.scenarios.verification import is_verification

    path = Path(tempfile.mkdtemp(dir=tmp_path)) / "garbage.toml"
    path.write_bytes(data)
    is_verification(str(path))  # `shoal tolerance` asks this of any .toml file first
    try:
        load_scenario(path)
    except ShoalError as exc:
        msg = str(exc)
        assert msg.startswith(str(path)) and "\n" not in msg and "Traceback" not in msg, msg[:2000]
        return msg
    return "loaded"


def _nested(open_: str, close: str, depth: int, inner: str = "1") -> str:
    return open_ * depth + inner + close * depth


PATHOLOGICAL = {
    "empty": b"",
    "nul-bytes": b"\x00" * 64,
    "bom-only": b"\xef\xbb\xbf",
    "bom-then-valid": b"\xef\xbb\xbf" + VALID,
    "utf16": VALID.decode("utf-8").encode("utf-16"),
    "invalid-utf8-in-string": VALID.replace(b'name = "thesis/3.7.2"', b'name = "thesis/\xc3\x28"'),
    "lone-continuation-byte": b"\x80" + VALID,
    "surrogate-escape": VALID.replace(b'name = "thesis/3.7.2"', b'name = "\\ud800"'),
    "nested-arrays-5000": f"x = {_nested('[', ']', 5000, '')}".encode(),
    "nested-arrays-300": f"x = {_nested('[', ']', 300, '')}".encode(),
    "nested-inline-tables-2000": f"x = {_nested('{a = ', '}', 2000)}".encode(),
    "nested-inline-tables-200": VALID + f"\n[extra]\nx = {_nested('{a = ', '}', 200)}\n".encode(),
    "nested-table-headers": ("[" + ".".join(["a"] * 3000) + "]\nb = 1\n").encode(),
    "nested-set-in-case": VALID
    + f'\n[[cases]]\nlabel = "deep"\nset = {{ "controller.md" = {_nested("{a = ", "}", 300)} }}\n'.encode(),
    "integer-5000-digits": VALID.replace(b"t_final = 100.0", b"t_final = " + b"9" * 5000),
    "float-overflow": VALID.replace(b"t_final = 100.0", b"t_final = 1e400"),
    "float-underflow": VALID.replace(b"t_final = 100.0", b"t_final = 1e-400"),
    "negative-zero": VALID.replace(b"t_final = 100.0", b"t_final = -0.0"),
    "nan-literal": VALID.replace(b"t_final = 100.0", b"t_final = nan"),
    "inf-dt": VALID.replace(b"dt = 0.01", b"dt = +inf"),
    "nan-in-initial-state": VALID + b"\n[monte_carlo.initial_eta]\ndistribution = 'normal'\nstd = [nan, inf, -inf]\n",
    "huge-int-key": VALID.replace(b"record_every = 5", b"record_every = 9223372036854775807"),
    "int-beyond-64-bit": VALID.replace(b"record_every = 5", b"record_every = 99999999999999999999999"),
    "very-long-key": VALID.replace(b"[simulation]\n", b"[simulation]\n" + b"k" * 100_000 + b" = 1\n"),
    "very-long-dotted-key": VALID + b"\n" + b".".join([b"k" * 50] * 2000) + b" = 1\n",
    "very-long-string": VALID.replace(b'name = "thesis/3.7.2"', b'name = "' + b"n" * 200_000 + b'"'),
    "many-unknown-keys": VALID + b"\n[junk]\n" + b"".join(b"k%d = %d\n" % (k, k) for k in range(5000)),
    "duplicate-table": VALID + b"\n[simulation]\ndt = 0.02\n",
    "array-of-everything": VALID + b'\n[extra]\nx = [1, "a", 1.5, true, 1979-05-27T07:32:00Z, [1], {a = 1}]\n',
    "datetime-as-number": VALID.replace(b"t_final = 100.0", b"t_final = 1979-05-27T07:32:00Z"),
    "control-characters": VALID.replace(b'name = "thesis/3.7.2"', b'name = "\x07\x1b[31m"'),
    "crlf": VALID.replace(b"\n", b"\r\n"),
    "bare-cr": VALID.replace(b"[fleet]", b"\r[fleet]"),
}


@pytest.mark.parametrize("name", list(PATHOLOGICAL))
def test_pathological_files_load_or_are_one_line(name: str, tmp_path: Path) -> None:
    outcome = _load_or_refuse(PATHOLOGICAL[name], tmp_path)
    if name in ("bom-then-valid", "crlf"):
        assert outcome == "loaded", outcome


@st.composite
def garbled(draw: st.DrawFn) -> bytes:
    """A valid scenario with bytes flipped, inserted, deleted or cut, or bytes of no scenario at all."""
    if draw(st.booleans()):
        return draw(st.binary(max_size=512))
    data = bytearray(VALID)
    for _ in range(draw(st.integers(1, 8))):
        k = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["flip", "insert", "delete", "cut"]))
        if op == "flip":
            data[k] = draw(st.integers(0, 255))
        elif op == "insert":
            data[k:k] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[k : k + draw(st.integers(1, 16))]
        else:
            del data[k:]
        if not data:
            break
    return bytes(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=garbled())
def test_garbled_bytes_load_or_are_one_line(data: bytes, tmp_path: Path) -> None:
    event("loaded" if _load_or_refuse(data, tmp_path) == "loaded" else "refused")
