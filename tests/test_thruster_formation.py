"""A 3-D formation of BlueROV2 Heavy thruster vehicles (shoal.study.thruster_formation): every 6-DOF scheme
converges, reallocation after a thruster failure ends closer than without it, runs are deterministic, and
``shoal run`` writes the results and refuses bad input in one line (exit 2)."""

from __future__ import annotations

import copy
import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.control.dsc6 import SCHEMES6
from shoal.study.thruster_formation import simulate_formation
from shoal.study.thruster_formation_scenario import load_thruster_formation, thruster_formation_source, with_settings

runner = CliRunner()
NAME = "bluerov-formation-thruster-fault"


def _raw(**changes: Any) -> dict[str, Any]:
    found = thruster_formation_source(NAME)
    assert found is not None
    raw = copy.deepcopy(found[0])
    raw["thruster_formation"].update(changes)
    return raw


@pytest.fixture(scope="module")
def healthy() -> dict[str, Any]:
    """Every scheme, no fault, 12 s."""
    raw = _raw(t_final=12.0)
    del raw["thruster_formation"]["fault"]
    sc = load_thruster_formation(raw, "test")
    return {s: simulate_formation(sc.spec, s, True, record_every=10) for s in SCHEMES6}


@pytest.mark.parametrize("scheme", SCHEMES6)
def test_formation_error_converges(healthy: dict[str, Any], scheme: str) -> None:
    err = healthy[scheme].formation_error().mean(axis=1)
    assert err[0] > 0.5  # the start, away from the formation
    # the consensus on actual states (no leader velocity in it) and Ren and Cao's estimate of the leader's
    # velocity lag a moving leader: they converge to a neighbourhood, the others to a few centimetres
    limit = {"semi_states": 0.35, "model_dependent": 0.6}.get(scheme, 0.08)
    assert err[-1] < limit and err[-1] < 0.75 * err[0], (scheme, err[-1])
    assert np.all(np.diff(err[len(err) // 2 :]) < 0.02)  # no growth once converging


def test_reallocation_ends_closer_than_without() -> None:
    raw = _raw(t_final=10.0, schemes=["decentralized"])
    raw["thruster_formation"]["fault"]["onset"] = 3.0
    sc = load_thruster_formation(raw, "test")
    (c1, with_r), (c2, without) = sc.run()
    assert (c1, c2) == ("reallocation", "no_reallocation")
    assert with_r.isolations and with_r.isolations[0][0] == 1 and with_r.isolations[0][2].thruster == 0
    assert 3.0 < with_r.isolations[0][1] < 4.0  # the computed FDI isolates the dead thruster within a second
    e_with, e_without = with_r.formation_error()[-1, 1], without.formation_error()[-1, 1]
    assert e_with < 0.5 * e_without, (e_with, e_without)
    assert e_with < 0.02 and e_without > 0.05
    # the delivered force equals the desired one after reallocation, not without
    late = with_r.t > 5.0
    gap_with = np.abs(with_r.tau_desired[late, 1] - with_r.tau[late, 1]).max()
    gap_without = np.abs(without.tau_desired[late, 1] - without.tau[late, 1]).max()
    assert gap_with < 0.1 * gap_without


def test_deterministic() -> None:
    raw = _raw(t_final=2.0, schemes=["semi_desired"], cases=["reallocation"])
    sc = load_thruster_formation(raw, "test")
    a, b = sc.run()[0][1], sc.run()[0][1]
    for key in ("eta", "nu", "z1d", "command", "thrust"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key


def _write(tmp_path: Path, raw: dict[str, Any]) -> Path:
    import tomli_w

    p = tmp_path / "tf.toml"
    p.write_text(tomli_w.dumps(raw), encoding="utf-8")
    return p


def test_shoal_run_writes_results(tmp_path: Path) -> None:
    raw = _raw(t_final=3.0, schemes=["decentralized"])
    raw["thruster_formation"]["fault"]["onset"] = 1.0
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(_write(tmp_path, raw)), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for name in ("timeseries.csv", "metrics.csv", "summary.csv", "scenario.toml"):
        assert (out / name).is_file(), name
    for stem in ("paths3d", "projections", "depth_attitude", "thrusters"):
        assert (out / "figures" / f"{stem}_decentralized.png").stat().st_size > 1000, stem
    with (out / "metrics.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    sat = [r for r in rows if r["metric"] == "saturation_fraction"]
    assert {r["dof"] for r in sat} == {f"thruster_{j}" for j in range(8)}
    assert len(sat) == 2 * 4 * 8  # two cases, four agents, eight thrusters
    assert all(0.0 <= float(r["value"]) <= 1.0 for r in sat)
    assert any(r["metric"] == "isolated_at" and r["agent"] == "2" and r["dof"] == "thruster_0" for r in rows)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"speedd": 1.0}, "thruster_formation.speedd"),
        ({"offsets": [[1.0, 2.0]]}, "thruster_formation.offsets"),
        ({"schemes": ["decentralised"]}, "thruster_formation.schemes"),
        ({"vehicle": "nautilus"}, "thruster_formation.vehicle"),
        ({"dt": -0.1}, "thruster_formation.dt"),
        ({"fault": {"agent": 2, "thruster": 9, "kind": "float", "onset": 1.0}}, "thruster_formation.fault.thruster"),
        ({"fault": {"agent": 7, "thruster": 0, "kind": "float", "onset": 1.0}}, "thruster_formation.fault.agent"),
        ({"gains": {"lambda1": -1.0}}, "thruster_formation.gains.lambda1"),
        ({"edges": [[1, 5]]}, "thruster_formation.edges"),
    ],
)
def test_bad_input_refused_in_one_line(tmp_path: Path, change: dict[str, Any], key: str) -> None:
    raw = _raw(**change)
    res = runner.invoke(app, ["run", str(_write(tmp_path, raw)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and key in lines[0], res.output
    assert "Traceback" not in res.output


def test_bundled_scenario_loads() -> None:
    found = thruster_formation_source(NAME)
    assert found is not None
    sc = load_thruster_formation(with_settings(found[0], ["t_final=1.0"], NAME), NAME)
    assert sc.spec.n_agents == 4 and sc.schemes == SCHEMES6 and sc.spec.t_final == 1.0
    assert sc.spec.vehicle.name == "bluerov2_heavy"
    assert np.ptp(sc.spec.offsets[:, 2]) == 2.0  # a 3-D formation: offsets in depth


def test_mcap_refused_for_this_form(tmp_path: Path) -> None:
    res = runner.invoke(app, ["run", NAME, "--mcap", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--mcap is not available" in res.output


def test_listed_by_shoal_list() -> None:
    import json

    res = runner.invoke(app, ["list", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["tables"]["thruster_formation"]["rows"]
    assert rows == [{"name": n, "vehicles": 4, "vehicle": "bluerov2_heavy"} for n in (NAME, f"{NAME}-acoustic")]


def test_shoal_show_describes_a_thruster_formation_and_formation_commands_name_it() -> None:
    import subprocess
    import sys

    import shoal
    from shoal.errors import ScenarioError

    name = "bluerov-formation-thruster-fault-acoustic"
    cmd = [sys.executable, "-m", "shoal.cli.main", "show", name, "--diagram"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "thruster formation of 4 x bluerov2_heavy" in done.stdout and "network: acoustic" in done.stdout
    assert "allocation" in done.stdout
    bad = subprocess.run([*cmd[:4], name, "--set", "dt=-1"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "thruster_formation.dt" in bad.stderr and "Traceback" not in bad.stderr
    with pytest.raises(ScenarioError, match=r"6-DOF thruster vehicles") as info:
        shoal.load(name)  # a bundled name: what it is, not "unknown scenario"
    assert "thruster_formation" in str(info.value)
