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
from typer.testing import CliRunner, Result

from shoal.cli.main import app
from shoal.errors import ScenarioError
from shoal.scenarios.loader import load_scenario
from shoal.scenarios.preflight import MEMORY_LIMIT_ENV, RECORDING_COPIES, estimate_run_memory, memory_limit, parse_bytes

Writer = Callable[..., Path]
runner = CliRunner()

FAULT = '[[faults]]\nagent = 1\nseverity = 0.8\nonset = 1.0\n\n[fdi]\nseverity_scale = 1.3\n\n[[schemes]]\nid = "semi_desired"'


def _fault(onset: str, fdi: str = "") -> Callable[[str], str]:
    """A loss-of-effectiveness fault of agent 1 (and an [fdi] table) before the schemes of the small scenario."""
    table = f"[[faults]]\nagent = 1\nseverity = 0.5\n{onset}\n\n{fdi}\n\n"
    return lambda s: s.replace('[[schemes]]\nid = "semi_desired"', table + '[[schemes]]\nid = "semi_desired"', 1)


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
    # silent wrong answers, refused before the run: a steady-state window that is the whole run, events after the end
    (
        "steady-window-whole-run",
        lambda s: s.replace("steady_window = 1.0", "steady_window = 2.0"),
        "metrics.steady_window",
        "not shorter than the run",
    ),
    ("fault-after-the-end", _fault("onset = 5.0"), "faults[0].onset", "outside the run [0, 2) s"),
    ("fdi-detection-after-the-end", _fault("onset = 1.0", "[fdi]\ndelay = 1.5"), "fdi.delay", "after the end of the run"),
    (
        "fdi-report-after-the-end",
        _fault("onset = 1.0", '[fdi]\nmode = "reports"\n[[fdi.reports]]\nagent = 1\nseverity = 0.5\ndetected_at = 2.5'),
        "fdi.reports[0].detected_at",
        "outside the run",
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


# ------------------------------------------------------------------------------------- messages that help


def _error_line(result: Result) -> str:
    output = result.output
    assert result.exit_code == 2, output
    msg = " ".join(output.split())
    assert msg.startswith("error: ") and "Traceback" not in msg, msg
    return msg


def test_misspelt_keys_and_scenario_names_get_a_suggestion(write_scenario: Writer, small_scenario_text: str) -> None:
    text = small_scenario_text.replace("[uncertainty]", "[uncertanty]") + "\n[controller]\nlamda1 = 2.0\n"
    msg = _error_line(runner.invoke(app, ["run", str(write_scenario(text)), "-q"], env={"COLUMNS": "400"}))
    assert "controller.lamda1: unknown key (did you mean 'lambda1'?)" in msg, msg
    assert "uncertanty: unknown key (did you mean 'uncertainty'?)" in msg, msg
    msg = _error_line(runner.invoke(app, ["run", "3.7.2", "-q"], env={"COLUMNS": "400"}))
    assert "unknown scenario '3.7.2' (did you mean 'thesis/3.7.2'?)" in msg, msg
    msg = _error_line(runner.invoke(app, ["run", "thesis/3.7.22", "-q"], env={"COLUMNS": "400"}))
    assert "did you mean 'thesis/3.7.2'?" in msg, msg
    msg = _error_line(runner.invoke(app, ["run", "thesis/3.7.2", "--set", "controller.lamda1=2"], env={"COLUMNS": "400"}))
    assert "(did you mean 'lambda1'?)" in msg, msg


def test_an_empty_file_lists_every_problem(write_scenario: Writer) -> None:
    msg = _error_line(runner.invoke(app, ["run", str(write_scenario("", "empty.toml")), "-q"], env={"COLUMNS": "400"}))
    assert "empty.toml: scenario: required key is missing; add it; also fleet: required key is missing" in msg, msg
    assert "more problem" not in msg


def test_many_problems_are_listed_up_to_a_limit(write_scenario: Writer, small_scenario_text: str) -> None:
    from shoal.scenarios.validation import MAX_PROBLEMS

    extra = "".join(f"\nextra{k} = 1" for k in range(MAX_PROBLEMS + 3))
    text = small_scenario_text.replace("record_every = 1", "record_every = 1" + extra)
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(text))
    msg = str(info.value)
    assert msg.count("unknown key") == MAX_PROBLEMS and "(and 3 more problem(s))" in msg, msg


def test_a_byte_order_mark_is_read_and_bad_bytes_are_one_line(write_scenario: Writer, small_scenario_text: str) -> None:
    path = write_scenario(small_scenario_text)
    path.write_bytes(b"\xef\xbb\xbf" + small_scenario_text.encode("utf-8"))
    assert load_scenario(path).name == "test/small"
    path.write_bytes(small_scenario_text.encode("utf-8").replace(b"test/small", b"test/\xffsmall"))
    msg = _error_line(runner.invoke(app, ["run", str(path), "-q"], env={"COLUMNS": "400"}))
    assert "not UTF-8 text: byte 0xff at line 3" in msg and "save the file as UTF-8" in msg, msg


def test_a_grid_key_that_changes_no_run_is_refused(write_scenario: Writer, small_scenario_text: str, tmp_path: Path) -> None:
    """``fdi.delay`` without faults (or ``network.loss`` with the ideal network) would repeat one run per value."""
    from shoal.study.sweep import plan_sweep

    path = write_scenario(small_scenario_text)
    for grid in ("fdi.delay=0,1,2", "network.loss=0.1,0.2"):
        key = grid.partition("=")[0]
        args = ["sweep", str(path), "--grid", grid, "--out", str(tmp_path / "s"), "-q"]
        msg = _error_line(runner.invoke(app, args, env={"COLUMNS": "400"}))
        assert f"--grid {key}: every value builds the same runs" in msg, msg
    loaded = load_scenario(path)
    assert len(plan_sweep(loaded.raw, loaded.source, ["controller.lambda1=1.5,2"]).tasks) == 2
    with_fault = _fault("onset = 0.5")(small_scenario_text)
    raw = load_scenario(write_scenario(with_fault, "fault.toml")).raw
    assert len(plan_sweep(raw, "fault.toml", ["fdi.delay=0,1"]).tasks) == 2


@pytest.mark.parametrize(
    ("option", "fragment"),
    [
        (["--max-delay", "-5"], "--max-delay must be a positive number"),
        (["--band", "0"], "--band must be a positive"),
        (["--within", "nan"], "--within must be"),
        (["--set", "controller.lamda1=2"], "(did you mean 'lambda1'?)"),
        (["--set", "simulation.t_final=10"], "the steady-state window (metrics.steady_window = 25 s)"),
    ],
)
def test_tolerance_names_its_own_options(option: list[str], fragment: str, tmp_path: Path) -> None:
    args = ["tolerance", "thesis/4.3.3.2", "--vary", "detection_delay", *option, "--out", str(tmp_path / "t")]
    msg = _error_line(runner.invoke(app, args, env={"COLUMNS": "400"}))
    assert fragment in msg and "fdi.delay" not in msg, msg
