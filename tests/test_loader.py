"""Scenario schema and loader: bundled scenarios load; bad input gives a ScenarioError naming file and key."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from shoal.control.base import SCHEME_IDS
from shoal.errors import ScenarioError
from shoal.scenarios.build import build_runs
from shoal.scenarios.loader import bundled_names, load_raw, load_scenario
from shoal.sim.integrators import Adaptive

Writer = Callable[..., Path]


def test_bundled_names() -> None:
    names = bundled_names()
    assert "thesis/3.7.1" in names and "thesis/3.7.2" in names
    assert len(names) == len(set(names)) >= 8
    assert all(n.startswith(("thesis/", "examples/", "comm/", "env/")) for n in names)
    assert "env/current" in names
    assert "examples/single-auv-ftc" in names


@pytest.mark.parametrize("name", bundled_names())
def test_every_bundled_scenario_loads_and_builds(name: str) -> None:
    loaded = load_scenario(name)
    assert loaded.source == name
    assert loaded.spec.scenario.name == name
    assert loaded.spec.scenario.description
    assert loaded.cases
    for case in loaded.cases:
        runs = build_runs(case.spec, loaded.source, case.label)
        assert [r.scheme for r in runs] == [s.id for s in case.spec.schemes]
        blocks = {s.id for s in case.spec.schemes if s.block is not None}  # a user controller: any id of its own
        for r in runs:
            assert r.scheme in SCHEME_IDS or r.scheme in blocks
            n = r.problem.plant.fleet.n_agents
            assert r.problem.eta0.shape == (n, 3)
            assert np.all(np.isfinite(r.problem.eta0))


def test_small_scenario_builds(write_scenario: Writer, small_scenario_text: str) -> None:
    path = write_scenario(small_scenario_text)
    loaded = load_scenario(path)
    assert loaded.source == str(path)
    (case,) = loaded.cases
    assert case.label == ""
    runs = build_runs(case.spec, loaded.source)
    assert [r.scheme for r in runs] == ["semi_desired", "decentralized"]
    p = runs[0].problem
    assert p.t_final == 2.0 and runs[0].integrator.dt == 0.02
    np.testing.assert_allclose(p.eta0[0], [0.3, 1.0, 1.0])
    np.testing.assert_allclose(p.sigma[0], [6.0, 0.0, 0.0])
    assert p.plant.fleet.vehicles[0].name == "thesis-model-1"


def test_cases_apply_dotted_overrides(write_scenario: Writer, small_scenario_text: str) -> None:
    text = (
        small_scenario_text
        + """
[[cases]]
label = "fast"
set = { "controller.lambda1" = 5.0, "reference.x" = "2*t" }

[[cases]]
label = "base"
"""
    )
    loaded = load_scenario(write_scenario(text))
    assert [c.label for c in loaded.cases] == ["fast", "base"]
    fast, base = loaded.cases
    assert fast.spec.controller.lambda1 == 5.0 and base.spec.controller.lambda1 == 1.8
    assert fast.spec.reference.x == "2*t"
    run = build_runs(fast.spec, loaded.source, fast.label)[0]
    assert run.case == "fast"
    np.testing.assert_allclose(run.problem.reference.sample([1.0]).v[0, 0], 2.0)


def test_adaptive_integrator_from_scenario(write_scenario: Writer, small_scenario_text: str) -> None:
    text = small_scenario_text.replace("record_every = 1", 'record_every = 1\nintegrator = "DOP853"\nrtol = 1e-7')
    loaded = load_scenario(write_scenario(text))
    run = build_runs(loaded.cases[0].spec, loaded.source)[0]
    assert isinstance(run.integrator, Adaptive) and run.integrator.rtol == 1e-7


def test_load_raw_accepts_mapping() -> None:
    raw = {"scenario": {"name": "x"}, "fleet": {"vehicles": ["thesis-model-2"] * 6}}
    loaded = load_raw(raw, "mem")
    assert loaded.spec.graph.thesis == "fig3.2"  # documented default
    assert [s.id for s in loaded.spec.schemes] == ["semi_desired"]


# ------------------------------------------------------------------------------- bad input

BAD = [
    # (id, transform of the valid text, expected key in the message, fragment of the reason)
    ("unknown-key", lambda s: s.replace("dt = 0.02", "dt = 0.02\ndtt = 1"), "simulation.dtt", "unknown key"),
    ("unknown-section", lambda s: s + "\n[simulations]\nx = 1\n", "simulations", "unknown key"),
    ("wrong-type", lambda s: s.replace("t_final = 2.0", 't_final = "long"'), "simulation.t_final", "number"),
    ("out-of-range", lambda s: s.replace("t_final = 2.0", "t_final = -2.0"), "simulation.t_final", "greater than 0"),
    ("missing-name", lambda s: s.replace('name = "test/small"', ""), "scenario.name", "missing"),
    (
        "missing-vehicles",
        lambda s: s.replace('vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]', ""),
        "fleet.vehicles",
        "missing",
    ),
    ("nan-initial", lambda s: s.replace("[0.3, 1.0, 1.0]", "[nan, 1.0, 1.0]"), "fleet.initial_eta[0][0]", "finite number"),
    ("inf-initial-nu", lambda s: s.replace("[0.05, 0.02, 0.15]", "[0.05, inf, 0.15]"), "fleet.initial_nu[2][1]", "finite"),
    ("unreachable", lambda s: s.replace('thesis = "G1"', "edges = [[1, 2]]\npinned = [1]"), "graph", "cannot reach agent(s) 3"),
    ("edge-agent", lambda s: s.replace('thesis = "G1"', "edges = [[1, 5]]\npinned = [1]"), "graph", "agent 5 does not exist"),
    ("graph-size", lambda s: s.replace('thesis = "G1"', 'thesis = "G2"'), "graph", "4 agents but the fleet has 3"),
    ("rows", lambda s: s.replace("[0.3, 1.0, 1.0], ", ""), "fleet.initial_eta", "needs 3 rows"),
    (
        "vehicle",
        lambda s: s.replace('"thesis-model-1"', '"thesis-model-9"'),
        "fleet.vehicles[0]",
        "unknown vehicle 'thesis-model-9'",
    ),
    ("scheme", lambda s: s.replace('id = "decentralized"', 'id = "federated"'), "schemes[1].id", "unknown scheme 'federated'"),
    ("ref-x", lambda s: s.replace('x = "9*cos(t/9)"', 'x = "__import__(1)"'), "reference.x", "only the functions"),
    ("ref-y", lambda s: s.replace('y = "t/3"', 'y = "t.real"'), "reference.y", "Attribute"),
    ("ref-psi", lambda s: s.replace('psi = "pi/6"', 'psi = "os"'), "reference.psi", "unknown name 'os'"),
    (
        "integrator",
        lambda s: s.replace("record_every = 1", 'record_every = 1\nintegrator = "rk5"'),
        "simulation.integrator",
        "rk5",
    ),
    (
        "formation",
        lambda s: s.replace('shape = "polygon"', 'shape = "offsets"\noffsets = [[1, 2], [3, 4]]'),
        "formation.offsets",
        "2 offsets",
    ),
    (
        "scheme-controller",
        lambda s: s.replace('id = "decentralized"', 'id = "decentralized"\ncontroller = { lambda1 = "x" }'),
        "schemes[1].controller.lambda1",
        "number",
    ),
    (
        "scheme-graph",
        lambda s: s.replace('id = "decentralized"', 'id = "decentralized"\ngraph = { thesis = "G4" }'),
        "schemes[1].graph",
        "6 agents",
    ),
    (
        "uncertainty-expr",
        lambda s: s.replace(
            'model = "thesis"', 'model = "expression"\ncomponents = ["psi", "x.y", "0"]\nbounds = ["abs(psi)", "1", "0"]'
        ),
        "uncertainty.components",
        "Attribute",
    ),
    (
        "inline-vehicle",
        lambda s: s.replace(
            "[fleet]",
            "[vehicles.blob]\nmass_matrix = [[1, 0, 0], [0, 1, 2], [0, 2, 1]]\n"
            "damping = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n\n[fleet]",
        ).replace('"thesis-model-1"', '"blob"'),
        "fleet.vehicles[0]",
        "positive definite",
    ),
    (
        "case-unknown-key",
        lambda s: s + '\n[[cases]]\nlabel = "a"\nset = { "controller.lambda9" = 2.0 }\n',
        "controller.lambda9",
        "unknown key",
    ),
    (
        "case-bad-value",
        lambda s: s + '\n[[cases]]\nlabel = "a"\nset = { "controller.lambda1" = -2.0 }\n',
        "controller.lambda1",
        "greater than 0",
    ),
    (
        "case-bad-reference",
        lambda s: s + '\n[[cases]]\nlabel = "a"\nset = { "reference.x" = "sin(" }\n',
        "reference.x",
        "cannot parse",
    ),
    ("case-duplicate", lambda s: s + '\n[[cases]]\nlabel = "a"\n\n[[cases]]\nlabel = "a"\n', "cases", "unique"),
]


@pytest.mark.parametrize(("transform", "key", "fragment"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_scenario_raises_scenario_error(
    write_scenario: Writer, small_scenario_text: str, transform: Callable[[str], str], key: str, fragment: str
) -> None:
    text = transform(small_scenario_text)
    assert text != small_scenario_text
    path = write_scenario(text, "bad_input.toml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "bad_input.toml" in msg
    assert key in msg
    assert info.value.key is not None and key in info.value.key
    assert fragment in msg
    assert "\n" not in msg  # one paragraph
    assert "Traceback" not in msg


def test_malformed_toml(write_scenario: Writer, small_scenario_text: str) -> None:
    path = write_scenario(small_scenario_text + "\n[unclosed\n", "broken.toml")
    with pytest.raises(ScenarioError, match="not valid TOML") as info:
        load_scenario(path)
    assert "broken.toml" in str(info.value)
    assert "line" in str(info.value)


def test_missing_file_and_unknown_bundled_name(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "nope.toml")
    assert "nope.toml" in str(info.value)
    with pytest.raises(ScenarioError, match=r"unknown scenario 'thesis/9\.9'"):
        load_scenario("thesis/9.9")


def test_a_directory_named_like_a_bundled_scenario_does_not_hide_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # `shoal run comm/delay --out comm/delay` leaves a directory comm/delay behind; the name still
    # means the bundled scenario, and `shoal list` (which loads every bundled name) still works there
    (tmp_path / "comm" / "delay").mkdir(parents=True)
    (tmp_path / "lonely").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_scenario("comm/delay").name == "comm/delay"
    with pytest.raises(ScenarioError, match="is a directory, not a scenario file"):
        load_scenario("lonely")


def test_scenario_error_is_value_error_with_fields(write_scenario: Writer, small_scenario_text: str) -> None:
    path = write_scenario(small_scenario_text.replace("dt = 0.02", "dt = 0"), "zero_dt.toml")
    with pytest.raises(ValueError) as info:
        load_scenario(path)
    err = info.value
    assert isinstance(err, ScenarioError)
    assert err.source == str(path) and err.key == "simulation.dt"
    assert str(err).startswith(f"{path}: simulation.dt: ")
