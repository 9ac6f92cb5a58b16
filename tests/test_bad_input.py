"""Bad input through the CLI: one line naming the file, the key and the fix, exit code 2, never a traceback.

Each case below was once a traceback, a 745 GiB allocation error, a silent
clamp or a "diverged at t = 0.01 s" that blamed the gains.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.errors import ScenarioError
from shoal.scenarios.loader import load_scenario
from shoal.scenarios.preflight import MEMORY_LIMIT_ENV, RECORDING_COPIES, estimate_run_memory, memory_limit, parse_bytes

Writer = Callable[..., Path]
runner = CliRunner()

FAULT = '[[faults]]\nagent = 1\nseverity = 0.8\nonset = 1.0\n\n[fdi]\nseverity_scale = 1.3\n\n[[schemes]]\nid = "semi_desired"'


def _ref(expr: str) -> Callable[[str], str]:
    return lambda s: s.replace('x = "9*cos(t/9)"', f'x = "{expr}"')


# (id, transform of the small valid scenario, key the message names, fragment of the message)
CASES = [
    ("pow-tower", _ref("9**9**9"), "reference.x", "evaluates to inf"),
    ("pow-overflow", _ref("10**400"), "reference.x", "evaluates to inf"),
    ("division-by-zero", _ref("1/0"), "reference.x", "evaluates to inf"),
    ("huge-literal", _ref("1e400"), "reference.x", "too large"),
    ("unary-minus-5000", _ref("-" * 5000 + "t"), "reference.x", "characters long"),
    ("unary-minus-1500", _ref("-" * 1500 + "t"), "reference.x", "nested too deeply"),
    ("parentheses", _ref("(" * 300 + "t" + ")" * 300), "reference.x", "nested"),
    ("log-negative", _ref("log(-1)"), "reference.x", "nan"),
    ("exp-overflow", _ref("exp(1000)"), "reference.x", "inf"),
    ("sqrt-negative-in-run", _ref("sqrt(t-100)"), "reference.x", "not finite at t = 0 s"),
    ("pole-in-run", _ref("1/(t-1)"), "reference.x", "not finite at t = 1 s"),
    ("sqrt-derivative", _ref("sqrt(t)"), "reference.x", "first derivative"),
    ("overflow-in-run", _ref("exp(800*t)"), "reference.x", "not finite"),
    ("psi", lambda s: s.replace('psi = "pi/6"', 'psi = "log(t-1)"'), "reference.psi", "not finite"),
    ("too-big-for-memory", lambda s: s.replace("t_final = 2.0", "t_final = 1e9"), "simulation.t_final", "record_every"),
    ("dt-above-t-final", lambda s: s.replace("dt = 0.02", "dt = 5.0"), "simulation.dt", "longer than the whole run"),
    ("dt-just-above-t-final", lambda s: s.replace("dt = 0.02", "dt = 2.5"), "simulation.dt", "t_final"),
    ("fdi-severity-scale", lambda s: s.replace('[[schemes]]\nid = "semi_desired"', FAULT, 1), "fdi.severity_scale", "1.25"),
    (
        "fault-effectiveness",
        lambda s: s.replace(
            '[[schemes]]\nid = "semi_desired"',
            '[[faults]]\nagent = 1\nonset = 1.0\neffectiveness = "log(t-1.5)"\n\n[[schemes]]\nid = "semi_desired"',
            1,
        ),
        "faults[0].effectiveness",
        "not finite at t = 1 s",
    ),
    (
        "uncertainty-at-initial-state",
        lambda s: s.replace(
            'model = "thesis"', 'model = "expression"\ncomponents = ["log(x-5)", "0", "0"]\nbounds = ["1", "1", "1"]'
        ),
        "uncertainty.components[0]",
        "agent 1",
    ),
    (
        "uncertainty-constant",
        lambda s: s.replace('model = "thesis"', 'model = "expression"\ncomponents = ["0", "0", "0"]\nbounds = ["1", "1/0", "1"]'),
        "uncertainty.bounds[1]",
        "inf",
    ),
    ("t-final-inf", lambda s: s.replace("t_final = 2.0", "t_final = inf"), "simulation.t_final", "finite"),
    ("dt-nan", lambda s: s.replace("dt = 0.02", "dt = nan"), "simulation.dt", "finite"),
    ("ragged-initial-eta", lambda s: s.replace("[0.3, 1.0, 1.0]", "[0.3, 1.0]"), "fleet.initial_eta", "row 1 has 3 numbers"),
    (
        "ragged-offsets",
        lambda s: s.replace('shape = "polygon"', 'shape = "offsets"\noffsets = [[1, 2], [3, 4, 0], [5, 6]]'),
        "formation.offsets",
        "row 1",
    ),
    (
        "lock-between-steps",
        lambda s: s.replace(
            '[[schemes]]\nid = "semi_desired"',
            '[[faults]]\nagent = 1\nkind = "lock"\nonset = 1.01\n\n[[schemes]]\nid = "semi_desired"',
            1,
        ),
        "faults[0].onset",
        "between two steps",
    ),
    (
        "case-memory",
        lambda s: s + '\n[[cases]]\nlabel = "long"\nset = { "simulation.t_final" = 1e9 }\n',
        "simulation.t_final",
        "case long",
    ),
    (
        "case-reference",
        lambda s: s + '\n[[cases]]\nlabel = "pole"\nset = { "reference.y" = "1/(t-1)" }\n',
        "reference.y",
        "case pole",
    ),
    # a section that is off still refuses a bad value (it would be silently ignored, or bite in a sweep that turns it on)
    ("loss-with-ideal-network", lambda s: s + "\n[network]\nloss = 1.5\n", "network.loss", "[0, 1]"),
    ("noise-with-sensors-off", lambda s: s + "\n[sensing]\ndvl = { sigma_mps = -0.1 }\n", "sensing.dvl.sigma_mps", "> 0"),
    (
        "estimator-with-fdi-model",
        lambda s: s + "\n[fdi.estimator]\nfloor = [-1.0, 0.0, 0.0]\n",
        "fdi.estimator.floor",
        ">= 0",
    ),
]


@pytest.mark.parametrize(("transform", "key", "fragment"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_with_file_and_key_and_exit_2(
    write_scenario: Writer,
    small_scenario_text: str,
    tmp_path: Path,
    transform: Callable[[str], str],
    key: str,
    fragment: str,
) -> None:
    text = transform(small_scenario_text)
    assert text != small_scenario_text
    path = write_scenario(text, "bad_input.toml")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out), "--no-figures", "--no-report", "-q"])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    msg = result.output.strip()
    assert msg.startswith("error: ") and "\n" not in msg, msg  # one line (soft-wrapped)
    assert "bad_input.toml" in msg and key in msg and fragment in msg, msg
    assert "Traceback" not in msg
    assert not out.exists()  # refused before anything is written


def test_memory_message_says_how_to_decimate_or_shorten(write_scenario: Writer, small_scenario_text: str) -> None:
    path = write_scenario(small_scenario_text.replace("t_final = 2.0", "t_final = 1e9"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "GiB" in msg or "TiB" in msg
    for hint in ("simulation.record_every", "simulation.t_final", "simulation.dt", MEMORY_LIMIT_ENV):
        assert hint in msg


def test_memory_limit_setting(monkeypatch: pytest.MonkeyPatch, write_scenario: Writer, small_scenario_text: str) -> None:
    assert memory_limit({MEMORY_LIMIT_ENV: "16GiB"}) == 16 * 2**30
    assert memory_limit({MEMORY_LIMIT_ENV: "500 MB"}) == 500 * 2**20
    assert memory_limit({MEMORY_LIMIT_ENV: "2e9"}) == 2_000_000_000
    assert memory_limit({MEMORY_LIMIT_ENV: "off"}) is None
    default = memory_limit({})
    assert default is not None and default > 0
    with pytest.raises(ScenarioError, match=MEMORY_LIMIT_ENV):
        memory_limit({MEMORY_LIMIT_ENV: "lots"})
    with pytest.raises(ValueError):
        parse_bytes("-3G")
    # the small scenario (3 agents, 100 steps) needs a few hundred KiB: refused under a 1 KiB limit, accepted with none
    est = estimate_run_memory(load_scenario(write_scenario(small_scenario_text)).spec.simulation, 3)
    assert est.n_steps == 100 and est.n_recorded == 102
    assert est.recording == 102 * (7 * 3 * 3 + 4) * 8 * RECORDING_COPIES
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "1KiB")
    with pytest.raises(ScenarioError, match="above the limit of 1 KiB"):
        load_scenario(write_scenario(small_scenario_text))
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "off")
    load_scenario(write_scenario(small_scenario_text.replace("t_final = 2.0", "t_final = 20.0")))


def test_sweep_workers_checked_against_the_memory_limit(
    monkeypatch: pytest.MonkeyPatch, write_scenario: Writer, small_scenario_text: str, tmp_path: Path
) -> None:
    path = write_scenario(small_scenario_text)
    single = estimate_run_memory(load_scenario(path).spec.simulation, 3).total * 2  # two schemes
    monkeypatch.setenv(MEMORY_LIMIT_ENV, str(int(single * 1.5)))
    args = ["sweep", str(path), "--grid", "controller.lambda1=1.5,2,2.5", "--out", str(tmp_path / "s"), "-q"]
    result = runner.invoke(app, [*args, "--workers", "3"])
    assert result.exit_code == 2, result.output
    assert "--workers" in result.output and "simulation.t_final" in result.output


@pytest.mark.parametrize("command", ["run", "report", "animate", "tolerance", "reproduce", "sweep"])
def test_unwritable_output_directory(command: str, write_scenario: Writer, small_scenario_text: str, tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory", encoding="utf-8")
    scen = str(write_scenario(small_scenario_text))
    bad = blocker / "out"
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    args = {
        "run": ["run", scen, "--out", str(bad), "-q"],
        "report": ["report", str(run_dir), "--out", str(bad / "report.html")],
        "animate": ["animate", str(run_dir), "--out", str(bad / "fleet.gif")],
        "tolerance": ["tolerance", "thesis/4.3.3.2", "--vary", "isolation", "--out", str(bad)],
        "reproduce": ["reproduce", "3.7.2", "--out", str(bad), "-q"],
        "sweep": ["sweep", scen, "--grid", "controller.lambda1=1.5,2", "--out", str(bad), "-q"],
    }[command]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    msg = result.output.strip()
    assert msg.startswith("error: cannot write the output directory") and "\n" not in msg, msg
    assert str(blocker) in msg and "--out" in msg


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write anywhere")
def test_read_only_output_directory(write_scenario: Writer, small_scenario_text: str, tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        result = runner.invoke(app, ["run", str(write_scenario(small_scenario_text)), "--out", str(ro / "x"), "-q"])
    finally:
        ro.chmod(0o700)
    assert result.exit_code == 2 and "Permission denied" in result.output


# ------------------------------------------------------------------------------------- square brackets survive


def test_brackets_survive_in_error_messages(write_scenario: Writer, small_scenario_text: str, tmp_path: Path) -> None:
    path = write_scenario(small_scenario_text.replace('thesis = "G1"', "undirected = true"))
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "-q"])
    assert result.exit_code == 2
    assert "edges = [[from, to], ...]" in result.output and "pinned = [...]" in result.output


def test_brackets_survive_in_tables_and_paths(write_scenario: Writer, small_scenario_text: str, tmp_path: Path) -> None:
    text = small_scenario_text.replace('id = "decentralized"', 'id = "decentralized"\nlabel = "[[faults]] [b]x[/b]"')
    out = tmp_path / "[monte_carlo]"
    result = runner.invoke(
        app, ["run", str(write_scenario(text)), "--out", str(out), "--no-figures", "--no-report", "-q"], env={"COLUMNS": "300"}
    )
    assert result.exit_code == 0, result.output
    assert "[[faults]] [b]x[/b]" in result.output
    assert f"wrote {out}" in result.output


def _bracketed(text: str) -> list[str]:
    return re.findall(r"\[[^\]\s]+\]", text)


def test_help_keeps_square_brackets() -> None:
    import typer.main

    group = typer.main.get_command(app)
    found = 0
    for name, command in group.commands.items():  # type: ignore[attr-defined]
        result = runner.invoke(app, [name, "--help"], env={"COLUMNS": "200"})
        assert result.exit_code == 0, result.output
        texts = [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
        for token in (t.replace("\\[", "[") for text in texts for t in _bracketed(text)):
            assert token in result.output, (name, token)
            found += 1
    assert found >= 1  # sweep's "[monte_carlo]" at least
    assert "[monte_carlo]" in runner.invoke(app, ["sweep", "--help"], env={"COLUMNS": "200"}).output


def test_of_several_set_options_the_error_names_the_refused_one(write_scenario: Writer, small_scenario_text: str) -> None:
    path = write_scenario(small_scenario_text, "bad_input.toml")
    args = ["run", str(path), "--set", 'network.model="acoustic"', "--set", "network.loss=1.5", "--set", "simulation.dt=0.02"]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    msg = result.output.strip()
    assert msg.startswith("error: --set network.loss=1.5: "), msg
    assert "network.model" not in msg and "simulation.dt" not in msg, msg
