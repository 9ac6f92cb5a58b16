"""No function in the engines (``src/shoal/sim/engines/*.py``) is longer than 80 lines.

A function's length is counted on its AST: from its ``def`` line to its last line (``end_lineno``),
decorators excluded, its docstring, comments and blank lines inside it included.  Methods and
nested functions are counted as functions of their own (and inside the function around them).
"""

from __future__ import annotations

import ast
from pathlib import Path

import shoal.sim.engines

ENGINES = Path(shoal.sim.engines.__file__).parent
MAX_LINES = 80

#: Functions still over the limit, as (file, function): each entry is a known exception to remove
#: once its function is split (the stale-entry test below says when).
#: Empty: every engine function is under the limit (the computed FDI's ``_o_fdi``, the last one, is split).
ALLOWED: frozenset[tuple[str, str]] = frozenset()


def _lengths(directory: Path = ENGINES) -> dict[tuple[str, str], int]:
    """(file, function) -> its length in lines, for every function of the modules in ``directory``."""
    out: dict[tuple[str, str], int] = {}
    for path in sorted(directory.glob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                key = (path.name, node.name)
                out[key] = max(out.get(key, 0), node.end_lineno - node.lineno + 1)
    return out


def test_the_engines_are_found() -> None:
    lengths = _lengths()
    assert ("scalar_kernel.py", "_k_run") in lengths
    assert ("simd.py", "_k_chunk") in lengths


def test_no_engine_function_over_80_lines() -> None:
    long = {key: n for key, n in _lengths().items() if n > MAX_LINES and key not in ALLOWED}
    assert not long, "functions over {} lines (split them): {}".format(
        MAX_LINES, ", ".join(f"{f}:{name} ({n} lines)" for (f, name), n in sorted(long.items()))
    )


def test_allowed_entries_are_still_needed() -> None:
    lengths = _lengths()
    for key in sorted(ALLOWED):
        n = lengths.get(key)
        assert n is not None, f"{key[0]}:{key[1]} no longer exists: remove it from ALLOWED"
        assert n > MAX_LINES, f"{key[0]}:{key[1]} is {n} lines now: remove it from ALLOWED"


def test_the_count(tmp_path: Path) -> None:
    body = "\n".join(f"    x{k} = {k}" for k in range(75))
    (tmp_path / "m.py").write_text(
        f'@decorator\ndef f():\n    """Doc.\n\n    More.\n    """\n{body}\n    return 1\n\n\n'
        "class C:\n    def g(self):\n        def inner():\n            return 2\n\n        return inner\n"
    )
    lengths = _lengths(tmp_path)
    assert lengths[("m.py", "f")] == 81  # def, 4 docstring lines, 75, return: one over; the decorator not counted
    assert lengths[("m.py", "g")] == 5
    assert lengths[("m.py", "inner")] == 2
