"""The packet network in the SIMD lane kernel (one problem per lane; :mod:`shoal.sim.engines.simd_network`).

Every packet feature the lanes run (broadcast period and TDMA, fixed delay, jitter, packet duration,
range-dependent delay, Bernoulli, Gilbert-Elliott and range-dependent loss, hard range, quantization,
zero-order and extrapolating hold, delayed self-value, staleness, per-link overrides, per-lane seeds)
agrees with the numpy reference to 1e-9 (rtol and atol, every recorded signal) with the same packet
statistics; a problem's numbers do not depend on its batch mates; the sweep's batched call takes the
lanes; what the lanes cannot run (the continuous-delay mode, proximity graphs, a schedule of graphs) is
refused with its reason and runs on the scalar kernel.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

from shoal.api import Scenario
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim import simulate

pytest.importorskip("numba")

from shoal.sim.batch import simulate_batch
from shoal.sim.engines import simd_driver

SIGNALS = ("eta", "nu", "tau", "z1d", "z1d_dot", "u")
SCHEMES = ("semi_desired", "centralized", "decentralized")

#: name -> (bundled scenario, values set on its [network] section)
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "bernoulli 40 %, extrapolating hold": ("comm/loss", {"loss": 0.4}),
    "zero-order hold, every step": ("comm/loss", {"loss": 0.3, "hold": "zoh", "broadcast_period": 0.0}),
    "tdma, range delay, packet duration, range cutoff": ("comm/tdma", {}),
    "gilbert-elliott bursts, jitter": ("comm/loss", {"loss_model": "gilbert-elliott", "loss": 0.3, "burst_length": 4.0,
                                                     "jitter": 0.07}),
    "range-dependent loss, quantization": ("comm/loss", {"loss_model": "range", "loss": 0.05, "range_reliable": 5.0,
                                                         "range": 40.0, "sound_speed": 1500.0, "quantization_bits": 10,
                                                         "quantization_span": 64.0}),
    "delayed self-value, staleness": ("comm/loss", {"loss": 0.5, "delay_self": True, "stale_after": 0.6}),
    "per-link overrides": ("comm/loss", {"loss": 0.1, "links": [{"from": 0, "to": 2, "loss": 0.8},
                                                                {"from": 3, "to": 4, "delay": 0.3}]}),
}  # fmt: skip


def _problems(name: str, network: dict[str, Any], t_final: float = 4.0, seeds: tuple[int, ...] = (1,)) -> list[Any]:
    """The schemes of ``SCHEMES`` of the bundled ``name`` (its first case) with ``network`` set on its
    [network] section, one copy per network seed of ``seeds``, cut to ``t_final``."""
    out = []
    for seed in seeds:
        raw = copy.deepcopy(load_scenario(name).raw)
        raw["simulation"]["t_final"] = t_final
        raw["metrics"]["steady_window"] = t_final / 4
        raw["network"].update({**network, "seed": seed})
        raw.pop("cases", None)
        s = Scenario(load_raw(raw, name))
        out += [s.problem(case=s.cases[0], scheme=k) for k in SCHEMES if k in s.schemes]
    return out


def _same_as_numpy(problems: list[Any], label: str) -> list[Any]:
    """Run ``problems`` in the lanes and each alone on the numpy engine; assert agreement; the lanes' results."""
    assert simd_driver.unsupported_reason_many(problems) is None, label
    many = simd_driver.simulate_many(problems, record_every=5)
    assert many is not None
    for p, m in zip(problems, many, strict=True):
        ref = simulate(p, engine="numpy", record_every=5)
        assert m.status == ref.status
        for f in SIGNALS:
            np.testing.assert_allclose(getattr(m, f), getattr(ref, f), rtol=1e-9, atol=1e-9, err_msg=f"{label}: {f}")
        for k, v in ref.metadata.items():
            if k.startswith("network_"):
                w = m.metadata[k]
                if isinstance(v, float) and math.isnan(v):
                    assert math.isnan(w), (label, k)
                elif isinstance(v, list):
                    np.testing.assert_allclose(np.asarray(w, dtype=float), np.asarray(v, dtype=float), rtol=1e-12,
                                               err_msg=f"{label}: {k}")  # fmt: skip
                else:
                    assert w == pytest.approx(v, rel=1e-12, abs=1e-12), (label, k)
    return many


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_lanes_agree_with_numpy(variant: str) -> None:
    name, network = VARIANTS[variant]
    _same_as_numpy(_problems(name, network), variant)


def test_per_lane_seeds_and_statistics() -> None:
    """Three network seeds in one call: each lane draws its own losses (as numpy does), and they differ."""
    probs = _problems("comm/loss", {"loss": 0.3}, t_final=3.0, seeds=(1, 2, 3))
    many = _same_as_numpy(probs, "seeds")
    lost = {m.metadata["network_packets_lost"] for m in many if "network_packets_lost" in m.metadata}
    assert len(lost) > 1


def test_a_problem_does_not_depend_on_its_batch_mates() -> None:
    probs = _problems("comm/loss", {"loss": 0.3}, t_final=2.0, seeds=(1, 2, 3, 4))
    many = simd_driver.simulate_many(probs, record_every=5)
    target = [p for p in probs if p.controller.scheme == "semi_desired"]
    alone = simd_driver.simulate_many(target[1:2] * 3, record_every=5)
    assert many is not None and alone is not None
    k = next(i for i, q in enumerate(probs) if q is target[1])
    for f in SIGNALS:
        np.testing.assert_array_equal(getattr(many[k], f), getattr(alone[0], f), err_msg=f)
    assert many[k].metadata["network_packets_lost"] == alone[2].metadata["network_packets_lost"]


def test_batched_call_runs_networked_problems_in_the_lanes() -> None:
    probs = _problems("comm/loss", {"loss": 0.2}, t_final=1.0, seeds=(1, 2))
    out = simulate_batch(probs, record_every=5)
    by_scheme = {(r.scheme, r.metadata["engine"]) for r in out}
    assert ("semi_desired", "simd") in by_scheme and ("centralized", "simd") in by_scheme, by_scheme


@pytest.mark.parametrize(
    ("network", "words"),
    [
        ({"broadcast_period": 0.0, "loss": 0.0, "hold": "zoh", "delay": 0.2, "model": "ideal"}, None),
        ({"proximity_range": 5.0}, "proximity"),
        ({"topology": [{"t": 1.0, "edges": [[1, 2], [2, 3]], "pinned": [1]}]}, "schedule of graphs"),
    ],
)
def test_what_the_lanes_refuse(network: dict[str, Any], words: str | None) -> None:
    probs = _problems("comm/loss", network, t_final=0.5)
    p = next(q for q in probs if q.controller.scheme == "semi_desired")
    why = simd_driver.unsupported_reason_many([p])
    if words is None:  # the ideal network: nothing the lanes cannot run
        assert why is None
        return
    assert why is not None and words in why, why
    with pytest.raises(Exception, match=words):
        simulate(p, engine="simd")
    res = simulate(p, engine="auto", record_every=5)
    assert res.metadata["engine"] in ("numba", "numpy")


def _continuous_delay_problem() -> Any:
    raw = copy.deepcopy(load_scenario("comm/delay").raw)
    raw["simulation"]["t_final"] = 0.5
    raw["metrics"]["steady_window"] = 0.1
    raw["network"]["delay"] = 0.3
    raw.pop("cases", None)
    s = Scenario(load_raw(raw, "comm/delay"))
    return s.problem(case=s.cases[0], scheme="semi_desired")


def test_continuous_delay_is_refused() -> None:
    why = simd_driver.unsupported_reason_many([_continuous_delay_problem()])
    assert why is not None and "continuous" in why, why


def test_stepped_runs_keep_their_packet_network_in_the_lanes() -> None:
    """A stepped batch on the packet network steps in the lanes, its network with it (to the bit against
    the whole run: tests/test_simd_steps.py); one the lanes refuse (a continuous delay) steps elsewhere."""
    from shoal.sim.stepping import SimdRuns, init

    probs = _problems("comm/loss", {"loss": 0.2}, t_final=0.5)
    state = init(probs)
    lanes = [g for g in state.stacks if isinstance(g, SimdRuns)]
    assert sorted(b for g in lanes for b in g.members) == list(range(len(probs)))
    assert any(g.run.net is not None for g in lanes)  # the consensus schemes' (the decentralized one exchanges nothing)
    other = init([_continuous_delay_problem()] * 2)
    assert not any(isinstance(g, SimdRuns) for g in other.stacks)


def test_a_scenario_asking_for_simd_with_a_packet_network_runs_there() -> None:
    """``engine = "simd"`` with a packet network loads and runs in the lanes; with a continuous delay it is
    refused at load, naming ``simulation.engine``."""
    from shoal.errors import ScenarioError

    raw = copy.deepcopy(load_scenario("comm/loss").raw)
    raw["simulation"].update({"t_final": 0.5, "engine": "simd"})
    raw["metrics"]["steady_window"] = 0.1
    raw["schemes"] = [x for x in raw["schemes"] if x["id"] == "semi_desired"]
    raw.pop("cases", None)
    s = Scenario(load_raw(raw, "lossy.toml"))
    res = simulate(s.problem(case=s.cases[0], scheme="semi_desired"), engine="simd", record_every=5)
    assert res.metadata["engine"] == "simd" and res.metadata["network_packets_sent"] > 0
    raw["network"] = {"model": "acoustic", "delay": 0.3}
    with pytest.raises(ScenarioError, match=r"lossy.toml: simulation.engine: .*continuous delay"):
        load_raw(raw, "lossy.toml")
