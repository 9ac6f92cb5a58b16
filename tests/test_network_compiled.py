"""The communication network in the compiled scalar engine: the numpy engine's run, to 1e-9."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shoal.network.params import LinkParams, NetworkParams, TopologyEntry
from shoal.scenarios.loader import load_scenario
from shoal.sim import simulate
from shoal.study.runner import all_runs

pytest.importorskip("numba")

from shoal.sim.batch import simulate_batch
from shoal.sim.engines import blocks, scalar

FIELDS = ("t", "eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u", "leader")
A = "acoustic"
RING = tuple(tuple(1.0 if j in ((i + 1) % 6, (i - 1) % 6) else 0.0 for j in range(6)) for i in range(6))

#: Every feature of the network block, a few at a time, each with the scheme(s) it runs on
#: (centralized and semi_desired: two channels z1d, z1d_dot; semi_states: eta, z2; md_semi:
#: vhat, eta, q_dot_error on three graphs).
VARIANTS = {
    "gilbert-elliott, jitter, quantization, extrapolate": (
        NetworkParams(
            model=A,
            default=LinkParams(
                delay=0.05,
                jitter=0.2,
                loss=0.3,
                loss_model="gilbert-elliott",
                burst_length=4,
                quantization_bits=12,
                quantization_span=200.0,
            ),
            hold="extrapolate",
            seed=5,
        ),
        ("centralized", "md_semi"),
    ),
    "range loss, sound speed, packets, broadcast period, stale, delay_self": (
        NetworkParams(
            model=A,
            default=LinkParams(
                sound_speed=1500.0, loss=0.1, loss_model="range", range=30.0, range_reliable=5.0, bit_rate=1000.0, packet_bits=64
            ),
            broadcast_period=0.3,
            stale_after=0.7,
            delay_self=True,
            seed=3,
        ),
        ("semi_desired",),
    ),
    "continuous range-dependent delay, delay_self": (
        NetworkParams(model=A, default=LinkParams(delay=0.2, sound_speed=20.0), delay_self=True),
        ("semi_states",),
    ),
    "schedule of graphs, proximity, per-link overrides": (
        NetworkParams(
            model=A,
            default=LinkParams(delay=0.3),
            overrides=(((0, 1), LinkParams(delay=0.7)), ((2, 3), LinkParams(loss=0.5))),
            topology=(TopologyEntry(1.0, RING, (1.0,) * 6),),
            proximity_range=12.0,
            seed=2,
        ),
        ("md_semi",),
    ),
    "TDMA without the leader's slot, zero-order hold, range cutoff, Bernoulli loss": (
        NetworkParams(
            model=A,
            default=LinkParams(delay=0.02, sound_speed=1500.0, range=100.0, bit_rate=2000.0, packet_bits=64, loss=0.2),
            tdma_slot=0.15,
            tdma_leader_slot=False,
            seed=9,
        ),
        ("centralized",),
    ),
    "continuous fixed delays, one per link": (
        NetworkParams(model=A, default=LinkParams(delay=0.13), overrides=(((0, 4), LinkParams(delay=0.41)),)),
        ("semi_desired",),
    ),
}


def _runs() -> dict[str, object]:
    return {run.scheme: run for run in list(all_runs(load_scenario("comm/delay")))[:5]}


def assert_agree(ref: object, got: object, what: str) -> None:
    assert got.status == ref.status, what  # type: ignore[attr-defined]
    for f in FIELDS:
        a, b = getattr(ref, f), getattr(got, f)
        scale = 1.0 + float(np.max(np.abs(a))) if a.size else 1.0
        err = float(np.max(np.abs(a - b))) if a.size else 0.0
        assert err <= 1e-9 * scale, f"{what} {f}: max |d| = {err:.2e}"
    net_a = {k: v for k, v in ref.metadata.items() if k.startswith("network_")}  # type: ignore[attr-defined]
    net_b = {k: v for k, v in got.metadata.items() if k.startswith("network_")}  # type: ignore[attr-defined]
    assert net_a.keys() == net_b.keys(), what
    for k, v in net_a.items():
        w = net_b[k]
        if isinstance(v, list):  # per link (network_link_*)
            assert len(v) == len(w) and v == pytest.approx(w, rel=1e-12, nan_ok=True), (what, k)
            continue
        assert (math.isnan(v) and math.isnan(w)) or v == pytest.approx(w, rel=1e-12), (what, k)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_numba_runs_the_network_as_numpy_does(variant: str) -> None:
    net, schemes = VARIANTS[variant]
    runs = _runs()
    for scheme in schemes:
        run = runs[scheme]
        p = dataclasses.replace(run.problem, t_final=2.5, network=net)  # type: ignore[attr-defined]
        assert scalar.unsupported_reason(p, run.integrator) is None  # type: ignore[attr-defined]
        ref = simulate(p, integrator=run.integrator, record_every=5, engine="numpy")  # type: ignore[attr-defined]
        got = simulate(p, integrator=run.integrator, record_every=5, engine="numba")  # type: ignore[attr-defined]
        assert_agree(ref, got, f"{variant} / {scheme}")


def test_the_same_seed_gives_the_same_run_and_another_seed_another() -> None:
    run = _runs()["centralized"]
    net = NetworkParams(model=A, default=LinkParams(loss=0.4, jitter=0.1), broadcast_period=0.1, seed=11)
    p = dataclasses.replace(run.problem, t_final=3.0, network=net)  # type: ignore[attr-defined]
    a, b = (simulate(p, integrator=run.integrator, engine="numba") for _ in range(2))  # type: ignore[attr-defined]
    c = simulate(dataclasses.replace(p, network=dataclasses.replace(net, seed=12)), integrator=run.integrator,  # type: ignore[attr-defined]
                 engine="numba")  # fmt: skip
    assert np.array_equal(a.eta, b.eta) and a.run_metadata == b.run_metadata
    assert not np.array_equal(a.eta, c.eta) and a.metadata["network_packets_lost"] != c.metadata["network_packets_lost"]


def test_auto_picks_the_compiled_engine_for_a_long_network_run(monkeypatch: pytest.MonkeyPatch) -> None:
    run = _runs()["semi_desired"]
    p = dataclasses.replace(run.problem, t_final=40.0)  # type: ignore[attr-defined]
    p = dataclasses.replace(p, network=NetworkParams(model=A, default=LinkParams(delay=0.5)))
    calls: list[str] = []
    original = blocks.simulate_compiled

    def spy(*args: object, **kwargs: object) -> object:
        calls.append("numba")
        return original(*args, **kwargs)

    monkeypatch.setattr(blocks, "simulate_compiled", spy)
    res = simulate(p, integrator=run.integrator, record_every=100)  # type: ignore[attr-defined]
    assert res.status == "ok" and calls == ["numba"]


def test_simulate_batch_runs_network_problems_on_the_scalar_kernel_or_in_the_lanes() -> None:
    """A network the SIMD lanes run (packets, a DSC consensus scheme) goes there with its batch mates (numpy's
    numbers to 1e-9, the same packet counts); any other (a continuous delay, the model-dependent scheme) runs on
    the scalar kernel, to the bit."""
    runs = _runs()
    nets = [NetworkParams(model=A, default=LinkParams(delay=0.3)), NetworkParams(model=A, default=LinkParams(loss=0.3), seed=4)]
    probs = [dataclasses.replace(runs[s].problem, t_final=2.0, network=n) for s in ("centralized", "md_semi") for n in nets]  # type: ignore[attr-defined]
    probs.append(dataclasses.replace(runs["semi_desired"].problem, t_final=2.0))  # type: ignore[attr-defined]  # no network
    integ = runs["centralized"].integrator  # type: ignore[attr-defined]
    got = simulate_batch(probs, integ, record_every=5)
    lanes = [r.metadata["engine"] == "simd" for r in got]
    assert lanes == [False, True, False, False, True], lanes
    for p, r in zip(probs, got, strict=True):
        one = simulate(p, integrator=integ, record_every=5, engine="numba")
        if r.metadata["engine"] == "simd":  # the SIMD kernel
            assert_agree(one, r, "lanes")
            assert {k: v for k, v in one.run_metadata.items() if k.startswith("network_")} == {
                k: v for k, v in r.run_metadata.items() if k.startswith("network_")
            }
        else:  # the scalar kernel, to the bit
            assert np.array_equal(one.eta, r.eta) and one.run_metadata == r.run_metadata


def test_simulate_batch_runs_the_per_problem_runs_on_threads_with_the_same_results(monkeypatch: pytest.MonkeyPatch) -> None:
    """The problems it cannot stack (a network each, the SIMD lanes not asked for: ``throughput=False``) run on
    n_threads threads at once: the same numbers as one by one; an error in one of them reaches the caller (the ones
    not yet started are cancelled)."""
    import threading

    from shoal.errors import SimulationError
    from shoal.sim import batch

    runs = _runs()
    integ = runs["centralized"].integrator  # type: ignore[attr-defined]
    probs = [
        dataclasses.replace(runs["semi_desired"].problem, t_final=1.0,  # type: ignore[attr-defined]
                            network=NetworkParams(model=A, default=LinkParams(loss=0.2), seed=s))
        for s in range(6)
    ]  # fmt: skip
    names: list[str] = []
    original = batch.simulate

    def spy(*args: object, **kwargs: object) -> object:
        names.append(threading.current_thread().name)
        return original(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(batch, "simulate", spy)
    one = simulate_batch(probs, integ, record_every=5, n_threads=1, throughput=False)
    assert names and not any(n.startswith("shoal-batch") for n in names)
    names.clear()
    two = simulate_batch(probs, integ, record_every=5, n_threads=2, throughput=False)
    assert len(names) == len(probs) and all(n.startswith("shoal-batch") for n in names)
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.eta, b.eta) and np.array_equal(a.tau, b.tau) and a.run_metadata == b.run_metadata
    assert len({float(r.metadata["network_packets_lost"]) for r in two}) > 1  # each run its own seed
    bad = dataclasses.replace(probs[2], t_final=0.001)  # shorter than one step
    with pytest.raises(SimulationError, match="shorter than one step"):
        simulate_batch([*probs[:2], bad, *probs[3:]], integ, record_every=5, n_threads=2, throughput=False)


def test_an_ideal_network_keeps_the_ideal_kernel_path() -> None:
    run = _runs()["semi_states"]
    p = dataclasses.replace(run.problem, t_final=2.0)  # type: ignore[attr-defined]
    zero = dataclasses.replace(p, network=NetworkParams(model=A))
    a = simulate(p, integrator=run.integrator, engine="numba")  # type: ignore[attr-defined]
    b = simulate(zero, integrator=run.integrator, engine="numba")  # type: ignore[attr-defined]
    assert np.array_equal(a.eta, b.eta) and np.array_equal(a.tau, b.tau)


def test_a_network_with_sensors_a_current_and_the_computed_fdi_runs_compiled_as_numpy_does() -> None:
    """The network and the on-board blocks together: every vehicle sends what its navigation estimate
    says, the links' ranges (here a range-dependent delay and a lossy broadcast) come from the true
    positions; the compiled run is numpy's, network statistics and on-board metadata included."""
    from shoal.study.sweep import set_values

    loaded = load_scenario("comm/delay")
    settings = {
        "network.delay": 0.2, "network.sound_speed": 1500.0, "network.broadcast_period": 0.2, "network.loss": 0.2,
        "sensing.enabled": True, "current.model": "constant", "current.speed": 0.2, "current.direction": 0.5,
        "fdi.source": "estimator",
    }  # fmt: skip
    changed, _ = set_values(loaded.raw, loaded.source, settings, option="--set")
    for run in all_runs(changed)[:5]:
        p = dataclasses.replace(run.problem, t_final=2.5)
        assert p.has_network and p.has_onboard
        assert scalar.unsupported_reason(p, run.integrator) is None, run.scheme
        ref = simulate(p, integrator=run.integrator, record_every=5, engine="numpy")
        got = simulate(p, integrator=run.integrator, record_every=5, engine="numba")
        assert_agree(ref, got, run.scheme)
        keys = [k for k in ref.metadata if k.startswith(("current", "sensing", "fdi_"))]
        assert keys and str({k: got.metadata.get(k) for k in keys}) == str({k: ref.metadata[k] for k in keys})  # NaN-safe
        if run.scheme != "decentralized":  # the messages are the estimate's: not those of the true state
            truth = simulate(dataclasses.replace(p, onboard=None), integrator=run.integrator, record_every=5, engine="numba")
            k = min(truth.t.size, got.t.size)  # (a run without the estimate's errors may diverge where this one does not)
            assert truth.status != got.status or float(np.max(np.abs(truth.eta[:k] - got.eta[:k]))) > 1e-4, run.scheme
