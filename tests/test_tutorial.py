"""docs/tutorial.md stays true: its commands exist, its scenarios ship, its [monte_carlo] excerpt is the bundled one."""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

from shoal.scenarios.loader import bundled_names

DOCS = Path(__file__).resolve().parents[1] / "docs"
TUTORIAL = (DOCS / "tutorial.md").read_text(encoding="utf-8")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", TUTORIAL, re.S)


def test_every_tutorial_command_is_a_shoal_command_on_a_shipped_scenario() -> None:
    import typer.main

    from shoal.cli.main import app

    commands = set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    lines = [line for block in _blocks("bash") for line in block.splitlines() if line.strip()]
    assert len(lines) >= 9
    names = set(bundled_names())
    for line in lines:
        argv = shlex.split(line)
        assert argv[0] == "shoal" and argv[1] in commands, line
        scenario = next((a for a in argv[2:] if "/" in a and not a.startswith(("runs/", "-"))), None)
        if scenario is not None:
            assert scenario in names, line


def test_the_monte_carlo_excerpt_is_the_bundled_scenarios() -> None:
    from importlib import resources

    excerpt = tomllib.loads(next(b for b in _blocks("toml") if "[monte_carlo]" in b))
    shipped = tomllib.loads(resources.files("shoal.scenarios.data").joinpath("examples", "monte-carlo.toml").read_text())
    assert excerpt["monte_carlo"] == shipped["monte_carlo"]


def test_the_index_links_every_page_and_the_readme_links_both() -> None:
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    for page in DOCS.glob("*.md"):
        if page.name != "index.md":
            assert f"]({page.name})" in index, page.name
    readme = (DOCS.parent / "README.md").read_text(encoding="utf-8")
    assert "(docs/tutorial.md)" in readme and "(docs/index.md)" in readme
