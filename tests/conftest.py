"""Shared fixtures: small closed-loop fleet problems and scenario-file writers."""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from hypothesis import settings

from shoal.control.consensus import ConsensusGains
from shoal.control.dsc import DSCGains
from shoal.control.schemes import ConsensusDSC, DecentralizedDSC
from shoal.formation.offsets import Formation
from shoal.formation.reference import Reference
from shoal.graphs.graph import ring
from shoal.sim.plant import FleetPlant
from shoal.sim.simulate import FleetProblem
from shoal.vehicles.catalog import get_vehicle
from shoal.vehicles.model import FleetModel
from shoal.vehicles.uncertainty import NoUncertainty, ThesisUncertainty

# Deterministic property tests: a fixed example sequence, no wall-clock deadline, no example database.
settings.register_profile("shoal", derandomize=True, deadline=None, database=None)
settings.load_profile("shoal")

ETA0 = np.array([[0.3, 1.0, np.pi / 3], [0.4, 1.2, np.pi / 6], [-1.0, -0.5, np.pi / 2]])
NU0 = np.array([[0.1, 0.04, 0.4], [0.02, 0.12, 0.03], [0.1, 0.3, 0.04]])
T = TypeVar("T")
SIGMA3 = np.array([[6.0, 0.0, 0.0], [-3.0, 3.0, 0.0], [-3.0, -3.0, 0.0]])


def _make_problem(
    scheme: str = "semi_desired",
    *,
    t_final: float = 2.0,
    uncertainty: bool = True,
    reference: tuple[str, str, str] = ("9*cos(t/9)", "t/3", "pi/6"),
    lambda1: float = 1.8,
    lambda2: float = 2.9,
    second_derivative: str = "analytic",
    vehicles: tuple[str, str, str] = ("thesis-model-1", "thesis-model-2", "cybership2"),
) -> FleetProblem:
    """A three-agent heterogeneous closed loop (by default models 1, 2 and CyberShip II)."""
    fleet = FleetModel(tuple(get_vehicle(v) for v in vehicles))
    unc = ThesisUncertainty() if uncertainty else NoUncertainty()
    gains = DSCGains.uniform(lambda1, lambda2, 10.0, 3)
    ref = Reference.from_text(*reference)
    if scheme == "decentralized":
        psi0 = float(ref.sample([0.0]).p[0, 2])
        beta, alpha = Formation(SIGMA3).polar(psi0)
        ctrl = DecentralizedDSC(fleet, gains, unc, beta, alpha)
    else:
        ctrl = ConsensusDSC(
            fleet,
            gains,
            unc,
            ring(3),
            ConsensusGains(2.0, 4.0, 0.5),
            SIGMA3,
            second_derivative=second_derivative,  # type: ignore[arg-type]
        )
    return FleetProblem(FleetPlant(fleet, unc), ctrl, ref, ETA0, NU0, t_final, SIGMA3)


def _one_diagonal(items: Sequence[T], case_of: Callable[[T], object], scheme_of: Callable[[T], object]) -> list[T]:
    """The items of a (case x scheme) grid on one diagonal: every scheme once and every case at least once
    (case index modulo the number of schemes equal to scheme index modulo the number of cases)."""
    cases = list(dict.fromkeys(case_of(x) for x in items))
    schemes = list(dict.fromkeys(scheme_of(x) for x in items))
    return [x for x in items if cases.index(case_of(x)) % len(schemes) == schemes.index(scheme_of(x)) % len(cases)]


@pytest.fixture
def one_diagonal() -> Callable[..., list[Any]]:
    """:func:`_one_diagonal`: the slow reference engine compared on a diagonal of a scenario's runs."""
    return _one_diagonal


def _batch_mates_do_not_matter(problems: list[Any], fields: tuple[str, ...], record_every: int = 5) -> list[Any]:
    """Run ``problems`` in one SIMD call and each alone; assert every field of each is the same to the bit."""
    from shoal.sim.engines import simd_driver

    together = simd_driver.simulate_many(problems, record_every=record_every)
    assert together is not None
    for p, r in zip(problems, together, strict=True):
        alone = simd_driver.simulate_many([p], record_every=record_every)
        assert alone is not None
        for f in fields:
            assert np.array_equal(getattr(r, f), getattr(alone[0], f)), f
    return together


@pytest.fixture
def batch_mates_do_not_matter() -> Callable[..., list[Any]]:
    """:func:`_batch_mates_do_not_matter`: a problem's SIMD numbers do not depend on the problems of its call."""
    return _batch_mates_do_not_matter


@pytest.fixture
def make_problem() -> Callable[..., FleetProblem]:
    """Factory of small closed-loop problems."""
    return _make_problem


def _path_scenario_raw(
    graph: dict[str, Any] | None = None,
    network: dict[str, Any] | None = None,
    *,
    depth: float,
    **pf: Any,
) -> dict[str, Any]:
    """The raw dict of a quick path-following scenario: three REMUS 100 in line abreast on a straight
    500 m path at ``depth`` (m), 100 s; ``pf`` replaces keys of ``[path_following]``, ``graph`` the
    default line graph pinned at agent 1, ``network`` adds a ``[network]`` section."""
    base: dict[str, Any] = {
        "vehicles": ["remus100"] * 3,
        "offsets": [[0, -10, 0], [0, 0, 0], [0, 10, 0]],
        "initial_progress": [0, -10, 10],
        "scheme": "semi_state",
        "speed": 1.5,
        "t_final": 100.0,
        "dt": 0.1,
        "record_every": 10,
        "path": {"waypoints": [[0, 0, depth], [500, 0, depth]], "lookahead": 20.0},
        "coordination": {"gain": 0.2, "leader_gain": 0.1, "target_gain": 0.3},
    }
    base.update(pf)
    raw: dict[str, Any] = {"scenario": {"name": "test/pf"}, "path_following": base}
    raw["graph"] = graph if graph is not None else {"edges": [[1, 2], [2, 3]], "pinned": [1]}
    if network is not None:
        raw["network"] = network
    return raw


@pytest.fixture(scope="session")
def path_scenario_raw() -> Callable[..., dict[str, Any]]:
    """Factory of raw path-following scenario dicts: :func:`_path_scenario_raw` (``depth=`` is required)."""
    return _path_scenario_raw


def _refuses_path_input(raw: dict[str, Any], key: str, tmp_path: Path, command: str = "path-follow") -> None:
    """``raw`` is refused naming ``key``: by the scenario builder (a ``ScenarioError`` with that key) and by the CLI's
    ``command`` on the file (exit 2, one line naming the key, no traceback)."""
    import copy

    import tomli_w
    from typer.testing import CliRunner

    from shoal.cli.main import app
    from shoal.errors import ScenarioError
    from shoal.scenarios.path_section import build_path_scenario

    with pytest.raises(ScenarioError) as err:
        build_path_scenario(copy.deepcopy(raw), "bad.toml")
    assert err.value.key == key, str(err.value)
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(raw), encoding="utf-8")
    res = CliRunner().invoke(app, [command, str(f), "--no-figures", "--out", str(tmp_path / "o")])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert len(lines) == 1 and key in lines[0], res.output


@pytest.fixture(scope="session")
def refuses_path_input() -> Callable[..., None]:
    """:func:`_refuses_path_input`: a bad path-following scenario is refused naming its key, in Python and the CLI."""
    return _refuses_path_input


SMALL_SCENARIO = """
[scenario]
name = "test/small"
description = "three agents, two seconds"

[simulation]
t_final = 2.0
dt = 0.02
record_every = 1

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]
initial_nu = [[0.1, 0.04, 0.4], [0.02, 0.12, 0.03], [0.05, 0.02, 0.15]]

[uncertainty]
model = "thesis"

[graph]
thesis = "G1"

[formation]
shape = "polygon"
radius = 6.0

[reference]
x = "9*cos(t/9)"
y = "t/3"
psi = "pi/6"

[metrics]
steady_window = 1.0

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "decentralized"
"""


def _rl_rollout(
    scenario: str, num_envs: int, seed: int, steps: int, scale: float = 1.0, action_seed: int = 7, **options: Any
) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """A seeded rollout of ``shoal.rl.vector_env(scenario, num_envs, **options)`` from ``reset(seed=seed)``: ``steps``
    steps of actions uniform in ``[-scale, scale]`` drawn from ``action_seed``; the observations (steps + 1, ...), the
    rewards (steps, num_envs) and each environment's episode draws at the end."""
    import shoal.rl

    venv = shoal.rl.vector_env(scenario, num_envs, **options)
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    obs_all, rew_all = [obs], []
    for _ in range(steps):
        obs, rew, _, _, _ = venv.step(rng.uniform(-scale, scale, venv.action_space.shape))
        obs_all.append(obs)
        rew_all.append(rew)
    return np.array(obs_all), np.array(rew_all), [ep.values for ep in venv.episodes]


@pytest.fixture(scope="session")
def rl_rollout() -> Callable[..., tuple[np.ndarray, np.ndarray, list[Any]]]:
    """:func:`_rl_rollout`: a seeded rollout of a vector environment (its observations, rewards and draws)."""
    return _rl_rollout


@pytest.fixture(scope="session")
def small_scenario_text() -> str:
    """TOML text of a valid, quick three-agent scenario."""
    return textwrap.dedent(SMALL_SCENARIO)


@pytest.fixture
def write_scenario(tmp_path: Path) -> Callable[[str, str], Path]:
    """Write TOML text to ``tmp_path/name`` and return the path."""

    def _write(text: str, name: str = "scenario.toml") -> Path:
        p = tmp_path / name
        p.write_text(textwrap.dedent(text), encoding="utf-8")
        return p

    return _write
