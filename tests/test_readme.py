"""The README stays true: CI runs its quick start as written, and its headline numbers are the reproduction's."""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
REPRODUCTION = ROOT / "docs" / "reproduction"


def _section(title: str) -> str:
    text = README.read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## )", text, flags=re.S | re.M)
    assert m, f"README.md has no '## {title}' section"
    return m.group(1)


def _quickstart() -> list[str]:
    blocks = re.findall(r"^```bash\n(.*?)^```", _section("Quick start"), flags=re.S | re.M)
    return [line for block in blocks for line in block.splitlines() if line.strip()]


def test_quick_start_is_two_commands_that_make_their_own_environment() -> None:
    run, test = _quickstart()
    for command in (run, test):
        assert command.startswith("python3 -m venv .venv && "), command  # no pip into the system Python (PEP 668)
        assert " pip install" not in command.replace(".venv/bin/pip install", "")
    assert run.endswith("shoal run thesis/3.7.2")
    assert test.endswith("python -m pytest -n auto")  # pytest-xdist: the suite on every core


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_ci_runs_the_readme_quick_start_exactly() -> None:
    out = subprocess.run(["bash", str(ROOT / ".ci" / "run"), "--print-quickstart"], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == _quickstart()
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'bash -c "${QUICKSTART[0]}"' in ci and 'bash -c "${QUICKSTART[1]}"' in ci


def test_headline_numbers_are_those_of_docs_reproduction() -> None:
    text = " ".join(_section("How close to the thesis?").split())
    headline = (REPRODUCTION / "REPRODUCTION.md").read_text(encoding="utf-8").splitlines()[2]
    m = re.search(r"\*\*(\d+) of (\d+) published numbers match\*\*.*\*\*(\d+) of (\d+) qualitative claims hold\*\*", headline)
    assert m, headline
    assert f"**{m[1]} of {m[2]} published numbers match**" in text, "update the README from docs/reproduction/REPRODUCTION.md"
    assert f"**{m[3]} of {m[4]} qualitative claims hold**" in text, "update the README from docs/reproduction/REPRODUCTION.md"
    assert "(docs/reproduction/REPRODUCTION.md)" in text


def test_per_metric_table_is_that_of_summary_csv() -> None:
    totals: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    with (REPRODUCTION / "summary.csv").open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            totals[row["metric"]][0] += int(row["numbers"])
            totals[row["metric"]][1] += int(row["match"])
    rows = re.findall(r"^\| (\w+) \| (\d+) \| (\d+) \|$", _section("How close to the thesis?"), flags=re.M)
    assert {m: [int(n), int(k)] for m, n, k in rows} == dict(totals), "update the README table from docs/reproduction/summary.csv"
