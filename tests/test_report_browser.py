"""The HTML report in a real headless browser (Debian's chromium): plots render, no script error.

Skipped when chromium is not installed (CI installs it: ``apt-get install -y chromium``).
A screenshot is kept in ``$SHOAL_ARTIFACTS`` (or the test's tmp_path).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

CHROMIUM = next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p), None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")

TINY = """
[scenario]
name = "test/browser"
description = "browser test"

[simulation]
t_final = 1.5
dt = 0.01
record_every = 5
engine = "numpy"

[metrics]
steady_window = 0.5

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]

[graph]
edges = [[1, 2], [2, 3], [3, 1]]
pinned = [1]

[formation]
shape = "polygon"
radius = 4.0

[reference]
x = "2*sin(t/8)"
y = "t/3"
psi = "0"

[[faults]]
agent = 2
severity = 0.5
onset = 0.5

[ftc]
enabled = true

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "centralized"
"""


def _chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None
    profile = tmp / "profile"
    profile.mkdir(exist_ok=True)
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-dev-shm-usage",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=20000",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)


@pytest.fixture(scope="module")
def report_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from shoal.cli.main import app
    from shoal.report.writer import write_report

    root = tmp_path_factory.mktemp("browser")
    toml = root / "s.toml"
    toml.write_text(textwrap.dedent(TINY), encoding="utf-8")
    res = CliRunner().invoke(app, ["run", str(toml), "-o", str(root / "run"), "--no-figures", "-q"])
    assert res.exit_code == 0, res.output
    return write_report(root / "run")


def test_plots_render_without_script_errors(report_path: Path, tmp_path: Path) -> None:
    proc = _chromium(tmp_path, "--dump-dom", report_path.as_uri())
    dom = proc.stdout
    assert "<html" in dom, proc.stderr[-2000:]
    errors = re.search(r'<pre id="shoal-errors"[^>]*data-count="(-?\d+)"[^>]*>(.*?)</pre>', dom, re.S)
    assert errors is not None, "error element missing from the DOM"
    assert errors.group(1) == "0", f"script errors in the page: {errors.group(2)}"
    status = re.search(r'id="shoal-status"[^>]*', dom)
    assert status is not None
    rendered = re.search(r'data-plots-rendered="(\d+)"', status.group(0))
    total = re.search(r'data-plots="(\d+)"', status.group(0))
    assert rendered is not None and total is not None
    assert int(total.group(1)) == 3 and rendered.group(1) == total.group(1)  # errors, efforts, paths
    # every plotly div holds an svg with drawn traces
    for div_id in ("errors-0", "efforts-0", "paths-0"):
        start = dom.index(f'id="{div_id}"')
        chunk = dom[start : start + 200_000]
        assert "<svg" in chunk and 'class="scatterlayer' in chunk, div_id
    assert dom.count('class="trace scatter') >= 3 * 3 * 2  # agents x dofs x schemes in the error plot alone


def test_sorter_sorts_in_the_browser(tmp_path: Path) -> None:
    from shoal.report.assets import SORTER_JS
    from shoal.report.html import sortable_table

    table = sortable_table(("name", "value"), [["b", 10.0], ["a", 9.0], ["c", float("nan")], ["d", -1.0]], numeric=(False, True))
    page = (
        f"<!DOCTYPE html><html><head><script>{SORTER_JS}</script></head><body>{table}<p id='out'></p>"
        "<script>document.addEventListener('DOMContentLoaded', function () {"
        "var t = document.querySelector('table.sortable'); var th = t.tHead.rows[0].cells[1];"
        "th.click(); var up = Array.from(t.tBodies[0].rows).map(function (r) { return r.cells[0].textContent; }).join(',');"
        "th.click(); var down = Array.from(t.tBodies[0].rows).map(function (r) { return r.cells[0].textContent; }).join(',');"
        "document.getElementById('out').textContent = up + '|' + down; });</script></body></html>"
    )
    html = tmp_path / "sorter.html"
    html.write_text(page, encoding="utf-8")
    dom = _chromium(tmp_path, "--dump-dom", html.as_uri()).stdout
    m = re.search(r'<p id="out">([^<]*)</p>', dom)
    assert m is not None, dom[-500:]
    assert m.group(1) == "d,a,b,c|b,a,d,c"  # numeric ascending, then descending; NaN always last


def test_screenshot_artifact(report_path: Path, tmp_path: Path) -> None:
    out_dir = Path(os.environ.get("SHOAL_ARTIFACTS", "") or tmp_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    shot = out_dir / "report-screenshot.png"
    proc = _chromium(tmp_path, f"--screenshot={shot}", "--window-size=1300,4200", report_path.as_uri())
    assert shot.is_file() and shot.stat().st_size > 20_000, proc.stderr[-2000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
