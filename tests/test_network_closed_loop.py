"""The network block inside the AUV closed loop: what the controllers receive through ``[network]``."""

from __future__ import annotations

import math

import numpy as np
import pytest

import shoal
from shoal.errors import ScenarioError
from shoal.graphs.graph import CommGraph
from shoal.network.exchange import ExchangeGraph, NetworkContext, through_network
from shoal.network.params import NetworkParams

SHORT = {"simulation.t_final": 4.0, "simulation.record_every": 10, "metrics.steady_window": 1.0}
#: The compiled scalar engine runs the network as the numpy engine does (to 1e-9, tests/test_network_compiled.py).
COMPILED = {"simulation.engine": "numba"}


def _run(values: dict[str, object], scenario: str = "thesis/3.7.2", *, numpy: bool = False) -> shoal.Results:
    if not numpy:
        pytest.importorskip("numba")
    engine = {} if numpy else COMPILED
    return shoal.run(shoal.load(scenario).with_values({**SHORT, **engine, **values}))


def _eta(res: shoal.Results) -> dict[str, np.ndarray]:
    return {o.scheme: o.result.eta for o in res.outcomes}


def test_an_all_zero_acoustic_network_is_the_ideal_exchange_to_the_bit() -> None:
    ideal = _eta(_run({}, numpy=True))
    zero = _eta(_run({"network.model": "acoustic"}, numpy=True))
    assert ideal.keys() == zero.keys()
    for k in ideal:
        assert np.array_equal(ideal[k], zero[k]), k


def test_a_delay_changes_the_consensus_schemes_and_not_the_decentralized_one() -> None:
    ideal = _eta(_run({}))
    delayed = _run({"network.model": "acoustic", "network.delay": 0.5})
    assert delayed.ok
    got = _eta(delayed)
    assert np.array_equal(got["decentralized"], ideal["decentralized"])  # no messages between its agents
    for k in ("semi_desired", "centralized"):
        assert np.all(np.isfinite(got[k])) and not np.allclose(got[k], ideal[k], atol=1e-6), k


def test_a_short_delay_stays_close_to_the_ideal_run() -> None:
    ideal = _eta(_run({}))["semi_desired"]
    small = _eta(_run({"network.model": "acoustic", "network.delay": 0.02}))["semi_desired"]
    assert np.max(np.abs(small - ideal)) < 0.05 * np.max(np.abs(ideal))


def test_losses_are_seeded_and_counted() -> None:
    lossy = {"network.model": "acoustic", "network.loss": 0.3, "network.broadcast_period": 0.05, "simulation.t_final": 2.0}
    lossy["metrics.steady_window"] = 0.5
    a = _run({**lossy, "network.seed": 3}).outcomes[0].result
    b = _run({**lossy, "network.seed": 3}).outcomes[0].result
    c = _run({**lossy, "network.seed": 4}).outcomes[0].result
    assert np.array_equal(a.eta, b.eta) and not np.array_equal(a.eta, c.eta)
    sent, lost = a.metadata["network_packets_sent"], a.metadata["network_packets_lost"]
    assert isinstance(sent, int) and isinstance(lost, int) and sent > 400
    assert abs(lost / sent - 0.3) < 4 * math.sqrt(0.3 * 0.7 / sent)


def test_the_state_consensus_and_model_dependent_schemes_run_through_the_network() -> None:
    res = _run({"network.model": "acoustic", "network.delay": 0.3}, "thesis/3.7.3")
    assert res.ok and {o.scheme for o in res.outcomes} >= {"semi_desired", "md_semi"}


def test_compiled_engines_and_adaptive_integrators_are_refused_by_key() -> None:
    from shoal.scenarios.loader import load_raw, load_scenario

    raw = load_scenario("thesis/3.7.2").raw
    cases = [
        ({"model": "acoustic", "delay": 1.0}, {"engine": "simd"}, "simulation.engine"),
        ({"model": "acoustic", "delay": 1.0}, {"integrator": "RK45"}, "simulation.integrator"),
        ({"model": "acoustic", "loss": 1.5}, {}, "network.loss"),
    ]
    for net, sim, key in cases:
        data = {**raw, "network": net, "simulation": {**raw["simulation"], **sim}}
        with pytest.raises(ScenarioError) as info:
            load_raw(data, "s.toml")
        assert f"s.toml: {key}: " in str(info.value)


def test_through_network_replaces_every_graph_at_any_depth() -> None:
    s = shoal.load("thesis/4.3.1")
    from shoal.study.runner import all_runs

    run = next(r for r in all_runs(s.loaded) if r.scheme == "semi_desired")
    ctx = NetworkContext(NetworkParams(model="acoustic"), 0.01, run.problem.plant.fleet.n_agents)
    wrapped = through_network(run.problem.controller, ctx)

    def graphs(obj: object) -> list[object]:
        from dataclasses import fields, is_dataclass

        out = []
        for f in fields(obj):  # type: ignore[arg-type]
            v = getattr(obj, f.name)
            if isinstance(v, CommGraph | ExchangeGraph):
                out.append(v)
            elif is_dataclass(v) and not isinstance(v, type):
                out.extend(graphs(v))
        return out

    found = graphs(wrapped)
    assert found and all(isinstance(g, ExchangeGraph) for g in found)
    assert all(isinstance(g, CommGraph) for g in graphs(run.problem.controller))


def test_tolerance_per_scheme_through_the_cli(tmp_path, small_scenario_text: str) -> None:
    """``shoal tolerance FILE --vary comm_delay``: one row per scheme, the decentralized one unaffected."""
    import json

    from typer.testing import CliRunner

    from shoal.cli.main import app

    text = small_scenario_text.replace("t_final = 2.0", "t_final = 6.0").replace("dt = 0.02", "dt = 0.05")
    scen = tmp_path / "small.toml"
    scen.write_text(text, encoding="utf-8")
    out = tmp_path / "tol"
    args = ["tolerance", str(scen), "--vary", "comm_delay", "--max-delay", "2", "--band", "30", "--out", str(out), "--json"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    rows = {r["condition"]: r for r in json.loads(res.stdout)["tables"]["tolerance"]["rows"]}
    assert set(rows) == {"semi_desired", "decentralized"}
    assert rows["decentralized"]["result"] == "no limit found"  # it exchanges no messages
    assert all((out / f).is_file() for f in ("tolerance.csv", "tolerance.md", "tolerance.png"))
