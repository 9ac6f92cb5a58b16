"""``shoal animate``: a GIF of a tiny run, clear errors for unknown cases and missing ffmpeg."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

TINY = """
[scenario]
name = "test/tiny-anim"

[simulation]
t_final = 1.0
dt = 0.01
record_every = 5
engine = "numpy"

[metrics]
steady_window = 0.5

[fleet]
vehicles = ["thesis-model-1", "thesis-model-1", "thesis-model-2"]

[graph]
edges = [[1, 2], [2, 3]]
pinned = [1]
undirected = true

[formation]
shape = "polygon"
radius = 4.0

[reference]
x = "t"
y = "0"
psi = "0"

[[faults]]
agent = 3
severity = 0.4
onset = 0.4

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "decentralized"
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from shoal.cli.main import app

    root = tmp_path_factory.mktemp("anim")
    toml = root / "tiny.toml"
    toml.write_text(textwrap.dedent(TINY), encoding="utf-8")
    res = CliRunner().invoke(app, ["run", str(toml), "-o", str(root / "run"), "--no-figures", "-q"])
    assert res.exit_code == 0, res.output
    return root / "run"


def test_animate_writes_gif(run_dir: Path, tmp_path: Path) -> None:
    from PIL import Image

    from shoal.report.animate import animate

    out = animate(run_dir, tmp_path / "fleet.gif", scheme="decentralized", max_frames=8, dpi=40)
    assert out == tmp_path / "fleet.gif" and out.is_file()
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 8
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically


def test_link_pairs_from_undirected_edges() -> None:
    from shoal.report.animate import link_pairs

    assert link_pairs(((1, 2, 1.0), (2, 1, 1.0), (2, 3, 1.0), (3, 2, 1.0))) == [(1, 2), (2, 3)]


def test_animate_cli_errors(run_dir: Path, tmp_path: Path) -> None:
    import typer

    from shoal.cli.report_cmd import register

    app = typer.Typer()
    register(app)
    res = CliRunner().invoke(app, ["animate", str(run_dir), "--scheme", "nope"])
    assert res.exit_code == 2 and "unknown scheme" in res.output
    res = CliRunner().invoke(app, ["animate", str(run_dir), "--out", str(tmp_path / "a.avi")])
    assert res.exit_code == 2 and ".gif or .mp4" in res.output
    if shutil.which("ffmpeg") is None:
        res = CliRunner().invoke(app, ["animate", str(run_dir), "--out", str(tmp_path / "a.mp4")])
        assert res.exit_code == 2 and "ffmpeg" in res.output
    res = CliRunner().invoke(app, ["animate", str(run_dir), "--out", str(tmp_path / "a.gif"), "--frames", "3"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "a.gif").is_file()


def test_animate_reports_progress_per_frame(run_dir: Path, tmp_path: Path) -> None:
    from shoal.report.animate import animate

    seen: list[tuple[int, int]] = []
    animate(run_dir, tmp_path / "p.gif", max_frames=5, dpi=30, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(k, 5) for k in range(1, 6)]


def test_hull_points_along_the_heading() -> None:
    import numpy as np

    from shoal.report.animate import HULL_OUTLINE, hull_polygon

    bow = int(np.argmax([p[0] for p in HULL_OUTLINE]))
    # heading 0: bow due north of the centre (plot y = north); pi/2: due east (plot x = east)
    north = hull_polygon(10.0, 20.0, 0.0, 2.0)
    assert north[bow] == pytest.approx([20.0, 11.0])
    east = hull_polygon(10.0, 20.0, np.pi / 2, 2.0)
    assert east[bow] == pytest.approx([21.0, 10.0])
    # the outline keeps its size under rotation
    np.testing.assert_allclose(np.ptp(north[:, 1]), 2.0)
    np.testing.assert_allclose(np.ptp(east[:, 0]), 2.0)
