"""Ocean currents in the SIMD lanes (:mod:`shoal.sim.engines.simd_current`).

The constant, sheared and Gauss-Markov currents, known to the controllers or not, on every scheme of
the kernel, healthy and with faults and fault-tolerant control, on the ideal and on the packet
network: the lanes agree with the numpy engine to 1e-9, a problem's numbers do not depend on its
batch mates (one Gauss-Markov draw per lane), stepped runs are the whole run to the bit, and
commands from outside in a current agree with the scalar kernel.  Sensors and the computed FDI stay
on the scalar kernel, with the reason.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from shoal import sim
from shoal.api import Scenario
from shoal.errors import ScenarioError, SimulationError
from shoal.scenarios.loader import load_raw, load_scenario
from shoal.sim import simulate

pytest.importorskip("numba")

from shoal.sim.engines import simd_current, simd_driver
from shoal.sim.stepping import SimdRuns

SIGNALS = ("eta", "nu", "tau", "tau_applied", "z1d", "z1d_dot", "u")
SCHEMES = ("semi_desired", "centralized", "decentralized")

#: name -> the [current] section
CURRENTS: dict[str, dict[str, Any]] = {
    "constant, unknown": {"model": "constant", "speed": 0.3, "direction": 1.2},
    "constant, known": {"model": "constant", "speed": 0.3, "direction": 1.2, "known": True},
    "shear by depth": {"model": "shear", "surface_speed": 0.3, "shear": -0.01, "direction": 0.4,
                       "depth": [5.0, 10.0, 20.0, 5.0, 10.0, 20.0]},
    "gauss-markov, unknown": {"model": "gauss_markov", "seed": 4, "speed_sigma": 0.1, "speed_mu": 0.05},
    "gauss-markov, known": {"model": "gauss_markov", "seed": 4, "speed_sigma": 0.1, "speed_mu": 0.05, "known": True},
}  # fmt: skip


def _raw(current: dict[str, Any], faulty: bool, t_final: float, base: str = "env/current") -> dict[str, Any]:
    """``base`` (its first case) with ``current`` as its [current] section, cut to ``t_final``; ``faulty``: the
    faults of env/current at 2 s with the FDI's report at 2.5 s (at 1 s, still in the start's transient, the
    centralized scheme's stacked compensation diverges), else healthy (no faults, no FTC)."""
    raw = copy.deepcopy(load_scenario(base).raw)
    raw.pop("cases", None)
    raw["simulation"]["t_final"] = t_final
    raw["metrics"]["steady_window"] = t_final / 4
    raw["current"] = dict(current)
    if base == "env/current":
        if faulty:
            raw["faults"] = [{**f, "onset": 2.0} for f in raw["faults"]]
            raw["fdi"]["delay"] = 0.5
        else:
            raw.pop("faults")
            raw["ftc"]["enabled"] = False
    return raw


def _problems(current: dict[str, Any], faulty: bool, t_final: float = 3.5, base: str = "env/current") -> list[Any]:
    s = Scenario(load_raw(_raw(current, faulty, t_final, base), base))
    return [s.problem(case=s.cases[0], scheme=k) for k in SCHEMES if k in s.schemes]


def _agree(a: Any, b: Any, label: str, tol: float = 1e-9) -> None:
    assert a.status == b.status == "ok", label
    for f in SIGNALS:
        x, y = getattr(a, f), getattr(b, f)
        scale = 1.0 + float(np.max(np.abs(y)))
        assert float(np.max(np.abs(x - y))) <= tol * scale, f"{label}: {f}"


@pytest.mark.parametrize("faulty", [False, True], ids=["healthy", "faults and FTC"])
@pytest.mark.parametrize("name", sorted(CURRENTS))
def test_lanes_agree_with_numpy(name: str, faulty: bool) -> None:
    probs = _problems(CURRENTS[name], faulty)
    assert simd_driver.unsupported_reason_many(probs) is None
    many = simd_driver.simulate_many(probs, record_every=5)
    assert many is not None
    for p, m in zip(probs, many, strict=True):
        ref = simulate(p, engine="numpy", record_every=5)
        _agree(m, ref, f"{name} {p.controller.scheme}")
        assert m.metadata["current"] == ref.metadata["current"] == "on"
    if faulty:  # the faults act in the compared window
        assert max(float(np.max(np.abs(m.tau - m.tau_applied))) for m in many) > 1.0


def test_the_current_acts_and_its_feed_forward_helps() -> None:
    """Sanity of what is compared: the current moves the fleet, and knowing it brings the formation back."""
    still = simd_driver.simulate_many(_problems({"model": "constant", "speed": 0.0}, False, t_final=20.0))
    unknown = simd_driver.simulate_many(_problems(CURRENTS["constant, unknown"], False, t_final=20.0))
    known = simd_driver.simulate_many(_problems(CURRENTS["constant, known"], False, t_final=20.0))
    assert still is not None and unknown is not None and known is not None
    for a, b, c in zip(still, unknown, known, strict=True):
        gap_unknown = float(np.max(np.abs(b.eta[-1] - a.eta[-1])))
        gap_known = float(np.max(np.abs(c.eta[-1] - a.eta[-1])))
        assert gap_unknown > 1e-3 and gap_known < 0.5 * gap_unknown, (a.scheme, gap_unknown, gap_known)


def test_gauss_markov_draws_run_one_per_lane_and_do_not_depend_on_their_batch_mates() -> None:
    base = _problems(CURRENTS["gauss-markov, unknown"], True, t_final=3.0)[0]
    probs = []
    for seed in range(1, 10):
        cur = dict(CURRENTS["gauss-markov, unknown"], seed=seed)
        probs.append(_problems(cur, True, t_final=3.0)[0])
    assert base.controller.scheme == probs[0].controller.scheme == "semi_desired"
    many = simd_driver.simulate_many(probs, record_every=5)
    alone = simd_driver.simulate_many(probs[4:5], record_every=5)
    assert many is not None and alone is not None
    for f in SIGNALS:
        np.testing.assert_array_equal(getattr(many[4], f), getattr(alone[0], f), err_msg=f)
    ends = {round(float(m.eta[-1, 0, 0]), 9) for m in many}
    assert len(ends) == len(probs)  # each lane draws its own current
    _agree(many[7], simulate(probs[7], engine="numpy", record_every=5), "seed 8")


def test_a_batch_mixing_currents_and_still_water_groups_them_apart(batch_mates_do_not_matter: Callable[..., Any]) -> None:
    cur = _problems(CURRENTS["constant, known"], False, t_final=1.0)
    still = _problems({"model": "constant", "speed": 0.0}, False, t_final=1.0)
    plain = [sim.with_values(p, {"onboard": None}) for p in still]
    assert not plain[0].has_onboard
    many = batch_mates_do_not_matter([cur[0], plain[0], cur[1], plain[1]], SIGNALS)
    assert "current" in many[0].metadata and "current" not in many[1].metadata


def test_currents_on_the_packet_network_in_the_lanes() -> None:
    probs = _problems(CURRENTS["gauss-markov, known"], False, t_final=3.0, base="comm/loss")
    assert probs and all(p.has_network and p.has_onboard for p in probs)
    many = simd_driver.simulate_many(probs, record_every=5)
    assert many is not None
    for p, m in zip(probs, many, strict=True):
        _agree(m, simulate(p, engine="numpy", record_every=5), f"network {p.controller.scheme}")


@pytest.mark.parametrize("B", [2, 9])
def test_stepped_runs_in_a_current_are_the_whole_run_to_the_bit(B: int) -> None:
    p = _problems(CURRENTS["constant, known"], True, t_final=3.0)[0]
    probs = [sim.with_values(p, {"eta0": np.asarray(p.eta0) + 0.1 * b}) for b in range(B)]
    whole = simd_driver.simulate_many(probs)
    assert whole is not None
    state = sim.init(probs, engine="simd")
    assert [type(g) for g in state.stacks] == [SimdRuns]
    k = 0
    for steps in (1, 7, 40, 152, 20):  # across the fault onset (2 s) and the FDI's report (2.5 s)
        state, out = sim.advance(probs, state, steps=steps)
        k += steps
        for name in SIGNALS:
            assert np.array_equal(getattr(out, name), np.stack([getattr(r, name)[k] for r in whole])), (name, k)


@pytest.mark.parametrize("port", ["tau_residual", "tau"])
def test_commands_from_outside_in_a_current_agree_with_the_scalar_kernel(port: str) -> None:
    p = _problems(CURRENTS["gauss-markov, known"], False, t_final=0.5)[0]
    probs = [p] * 9
    fast, ref = sim.init(probs, engine="simd"), sim.init(probs, engine="numba")
    assert isinstance(fast.stacks[0], SimdRuns)
    rng = np.random.default_rng(5)
    for steps in (1, 3, 10):
        cmd = rng.uniform(-30, 30, (9, 6, 3))
        _, a = sim.advance(probs, fast, steps=steps, inputs={port: cmd})
        _, b = sim.advance(probs, ref, steps=steps, inputs={port: cmd})
        for name in SIGNALS:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)


def test_sensors_and_the_computed_fdi_stay_on_the_scalar_kernel() -> None:
    raw = _raw(CURRENTS["constant, unknown"], False, 1.0)
    raw["sensing"] = {"enabled": True, "seed": 3}
    s = Scenario(load_raw(raw, "env/current"))
    p = s.problem(case=s.cases[0], scheme="semi_desired")
    assert simd_current.onboard_reason(p) == simd_current.SENSING_REASON
    assert "sensors" in str(simd_driver.unsupported_reason_many([p]))
    with pytest.raises(SimulationError, match="no SIMD lane kernel"):
        simulate(p, engine="simd")
    raw["simulation"]["engine"] = "simd"
    with pytest.raises(ScenarioError, match=r"simulation\.engine.*sensing\.enabled"):
        load_raw(raw, "env/current")


def test_a_scenario_asking_for_simd_with_a_current_runs_there() -> None:
    raw = _raw(CURRENTS["shear by depth"], False, 0.5)
    raw["simulation"]["engine"] = "simd"
    s = Scenario(load_raw(raw, "env/current"))
    res = simulate(s.problem(case=s.cases[0], scheme="semi_desired"), engine="simd")
    assert res.metadata["engine"] == "simd" and res.metadata["current"] == "on"


def test_a_batch_of_gauss_markov_series_is_each_series_to_the_bit() -> None:
    """The lanes' batched series (one numpy pass per step) are the per-run series the other engines draw."""
    from shoal.models import draws

    mean = np.array([[0.2, 1.0], [0.0, -0.5], [0.4, 3.0]])
    sigma = np.array([[0.1, 0.2], [0.3, 0.0], [0.05, 0.4]])
    mu = np.array([[0.05, 0.0], [0.5, 0.1], [0.0, 0.0]])  # mu = 0: the random walk's spread
    lower = np.array([[0.0, -np.inf], [0.0, -1.0], [0.35, 2.9]])  # tight bounds: the clipping acts
    upper = np.array([[0.5, np.inf], [0.2, 0.0], [0.45, 3.1]])
    seeds = [4, 11, 4]
    many = draws.gauss_markov_series_many(mean, sigma, mu, lower, upper, seeds, 0.01, 3000)
    for b in range(3):
        one = draws.gauss_markov_series(mean[b], sigma[b], mu[b], lower[b], upper[b], seeds[b], 0.01, 3000)
        np.testing.assert_array_equal(many[b], one)
    assert np.any(many[:, :, 0] == upper[:, None, 0]) and np.any(many[:, :, 0] == lower[:, None, 0])
