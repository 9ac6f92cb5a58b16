"""Verification scenarios: the network block's stability limits through the scenario path."""

from __future__ import annotations

import pytest

from shoal.errors import ScenarioError
from shoal.network.theory import consensus_delay_bound
from shoal.scenarios.verification import is_verification, load_check, verification_names
from shoal.study.comm_tolerance import comm_tolerance, theory_limit


def test_the_bundled_verification_scenario_loads() -> None:
    assert "verify/consensus-delay" in verification_names()
    assert is_verification("verify/consensus-delay") and not is_verification("thesis/3.7.2")
    c = load_check("verify/consensus-delay")
    assert c.adjacency.shape == (6, 6) and c.network.delay_self
    assert theory_limit(c, "comm_delay") == pytest.approx(0.39269908, rel=1e-7)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"network.delay": -1.0}, "network.delay"),
        ({"graph.shape": "torus"}, "graph.shape"),
        ({"graph.edges": [[1, 1]], "graph.shape": None}, "graph.edges[0]"),
        ({"simulation.dt": 0.0}, "simulation.dt"),
        ({"network.loss": 3.0}, "network.loss"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_bad_verification_keys_are_named(overrides: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_check("verify/consensus-delay", overrides)
    assert key in str(info.value) and "verify/consensus-delay" in str(info.value)


def test_star_delay_limit_through_the_scenario() -> None:
    """A star of 4 leaves: lambda_max = 5, limit pi/10 s; found within 2 %."""
    c = load_check("verify/consensus-delay", {"graph.shape": "star", "graph.n": 5, "simulation.dt": 0.02})
    (row,) = comm_tolerance(c, "comm_delay", half_dt=False)
    assert row.boundary == pytest.approx(consensus_delay_bound(c.laplacian), rel=0.02)
    assert "theory" in row.note


def test_sampling_period_limit_through_the_scenario() -> None:
    """Zero-order-hold consensus on the ring of 6: limit 2 / lambda_max = 0.5 s."""
    c = load_check("verify/consensus-delay", {"simulation.dt": 0.01})
    (row,) = comm_tolerance(c, "broadcast_period", half_dt=False)
    assert row.boundary == pytest.approx(0.5, rel=0.02)


def test_tolerance_command_on_a_verification_file(tmp_path) -> None:
    """``shoal tolerance FILE --vary comm_delay`` writes the usual outputs with theory beside the limit."""
    import json

    from typer.testing import CliRunner

    from shoal.cli.main import app

    text = (
        '[scenario]\nname = "verify/ring4"\n[model]\nkind = "first-order-consensus"\n'
        '[graph]\nshape = "ring"\nn = 4\n[network]\nmodel = "acoustic"\ndelay_self = true\n'
        "[simulation]\nt_final = 50.0\ndt = 0.02\n[tolerance]\ncomm_delay = [0.3, 0.5]\nrelative_tolerance = 0.01\n"
    )
    scen = tmp_path / "ring4.toml"
    scen.write_text(text, encoding="utf-8")
    out = tmp_path / "tol"
    res = CliRunner().invoke(app, ["tolerance", str(scen), "--vary", "comm_delay", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["files"] == ["tolerance.csv", "tolerance.md", "tolerance.png"]
    assert all((out / f).is_file() for f in data["files"])
    rows = data["tables"]["tolerance"]["rows"]
    assert len(rows) == 2 and all("Olfati-Saber" in r["thesis"] for r in rows)
    for r in rows:
        assert r["boundary"] == pytest.approx(consensus_delay_bound(load_check(str(scen)).laplacian), rel=0.02)
    bad = CliRunner().invoke(app, ["tolerance", str(scen), "--vary", "detection_delay", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "comm_delay or broadcast_period" in bad.output


def test_tolerance_on_a_verification_scenario_takes_set_and_never_ends_in_a_traceback(tmp_path) -> None:
    """``--set`` changes the verification scenario (the complete graph K4, as its header suggests); a search
    range that does not hold the limit is one line naming tolerance.comm_delay, exit 2."""
    from typer.testing import CliRunner

    from shoal.cli.main import app

    base = ["tolerance", "verify/consensus-delay", "--vary", "comm_delay", "--plain"]
    k4 = ["--set", "graph.shape=complete", "--set", "graph.n=4", "--set", "simulation.t_final=30"]
    res = CliRunner().invoke(app, [*base, *k4, "--out", str(tmp_path / "k4")])
    assert res.exit_code == 0, res.output
    assert "complete of 4" in res.output and "from theory" in res.output
    bad = ["--set", "simulation.t_final=20", "--set", "tolerance.comm_delay=[1.5, 2.0]"]
    res = CliRunner().invoke(app, [*base, *bad, "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2, res.output
    msg = res.output.strip()
    assert msg.startswith("error: ") and "\n" not in msg and "Traceback" not in msg, msg
    assert "tolerance.comm_delay" in msg and "already unstable at the lower end" in msg, msg
