"""shoal.rl on REMUS 100 path-following fleets: API conformance, the unmodified loop to the bit, draws, bad input."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

import gymnasium
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import shoal.rl
from shoal.errors import ScenarioError, ShoalError
from shoal.rl.fleets import Episode
from shoal.rl.task_path import DEFAULT_ACTION_SCALE_PATH, TaskPath
from shoal.scenarios.path_section import load_path_scenario
from shoal.study.path_following import run_path_following
from shoal.study.path_sweep import with_values

SURVEY = "remus/survey"  # five REMUS 100, acoustic network, a stuck rudder at 360 s
SHORT = {"episode_length": 0.25}  # 5 steps of 0.05 s


def test_a_path_scenario_is_a_path_task() -> None:
    task = shoal.rl.make_task(SURVEY)
    assert isinstance(task, TaskPath)
    assert task.n_agents == 5 and task.dof == 3
    assert task.scale.tolist() == list(DEFAULT_ACTION_SCALE_PATH)
    # a line of five: at most two in-neighbours; state 12 + error 4 + neighbours 2 x 2
    assert task.neighbours.shape == (5, 2) and task.obs_dim == 12 + 4 + 4
    assert task.radius.tolist() == [0.8] * 5  # half the REMUS 100's 1.6 m


#: Both kinds of numpy-loop environment with their agents and action components.
KINDS = [pytest.param(SURVEY, 5, 3, id="remus"), pytest.param("bluerov-formation-thruster-fault", 4, 6, id="thrusters")]


@pytest.mark.parametrize(("name", "n", "_dof"), KINDS)
def test_parallel_env_passes_the_pettingzoo_api_and_seed_tests(name: str, n: int, _dof: int) -> None:
    env = shoal.rl.parallel_env(name, **SHORT)
    assert env.possible_agents == [f"auv_{i}" for i in range(n)]
    parallel_api_test(env, num_cycles=8)
    parallel_seed_test(lambda: shoal.rl.parallel_env(name, **SHORT))


@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")
@pytest.mark.parametrize(("name", "n", "dof"), KINDS)
def test_gymnasium_make_passes_the_env_checker(name: str, n: int, dof: int) -> None:
    env = gymnasium.make(shoal.rl.ENV_ID, scenario=name, **SHORT)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (n, env.unwrapped.task.obs_dim) and obs.dtype == np.float32
    assert env.action_space.shape == (n, dof)


def test_a_zero_residual_is_the_path_following_loop_to_the_bit() -> None:
    venv = shoal.rl.vector_env(SURVEY, 1, episode_length=1.0)
    venv.reset(seed=3)
    # the episode's scenario: the file's, its network seeded by the episode (shoal.rl.fleets_path.episode_scenario)
    seed = venv.episodes[0].seed
    sc = with_values(load_path_scenario(SURVEY), {"path_following.t_final": 1.0, "path_following.record_every": 1,
                                                  "network.seed": seed})  # fmt: skip
    ref = run_path_following(sc)
    for k in range(1, 21):
        venv.step(np.zeros((1, 5, 3)))
        assert np.array_equal(venv.fleets.sig["eta"][0], ref.eta[k]), k
        assert np.array_equal(venv.fleets.sig["command"][0], ref.command[k - 1]), k


def test_the_residual_moves_the_fins_and_force_replaces_the_autopilots() -> None:
    a = np.zeros((1, 5, 3))
    a[0, 2] = (1.0, 0.0, 0.0)  # vehicle 3: 0.1 rad more rudder
    venv = shoal.rl.vector_env(SURVEY, 1, **SHORT)
    venv.reset(seed=0)
    base = np.array(venv.fleets.now[0].cmds)
    venv.step(a)
    sent = venv.fleets.sig["command"][0]
    assert sent[2, 0] == pytest.approx(base[2, 0] + 0.1) and np.array_equal(sent[[0, 1, 3, 4]], base[[0, 1, 3, 4]])
    forced = shoal.rl.vector_env(SURVEY, 1, action="force", **SHORT)
    forced.reset(seed=0)
    forced.step(a)
    assert forced.fleets.sig["command"][0].tolist() == (a[0] * forced.task.scale).tolist()


def test_the_same_seed_gives_the_same_episodes_and_draws_differ_per_environment(rl_rollout: Callable[..., Any]) -> None:
    opts = {"randomize": {"position": 2.0, "heading": 0.2, "fault_onset": [1.0, 5.0], "loss": [0.1, 0.5],
                          "current_speed": [0.0, 0.4], "current_direction": [0.0, 3.0]}, **SHORT}  # fmt: skip
    a, _, va = rl_rollout(SURVEY, 2, 11, 4, **opts)
    b, _, _ = rl_rollout(SURVEY, 2, 11, 4, **opts)
    assert np.array_equal(a, b)
    assert va[0]["path_following.faults[0].onset"] != va[1]["path_following.faults[0].onset"]
    assert 0.1 <= va[0]["network.loss"] <= 0.5 and len(va[0]["path_following.current"]) == 2
    assert not np.array_equal(a[0, 0], a[0, 1])


def test_the_acoustic_network_is_observed_as_received_with_its_age() -> None:
    venv = shoal.rl.vector_env(SURVEY, 1, observation=["neighbours"], episode_length=5.0)
    venv.reset(seed=0)
    ages = []
    for _ in range(60):
        obs = venv.step(np.zeros((1, 5, 3)))[0]
        ages.append(obs[0, :, 1::2].copy())
    ages_arr = np.array(ages)
    assert ages_arr.max() > 0.0 and np.all(ages_arr >= 0.0)


def test_the_links_kept_per_run_give_what_the_links_of_the_step_give() -> None:
    """The path environment keeps each run's in-neighbour links (:func:`shoal.rl.fleets.neighbour_links`) from its
    first step instead of building them at every step: a run's links do not change, so the messages, ages and flags
    are those of the step's own links, also after a vehicle dropped out (the stuck rudder at 360 s is isolated
    at 368.25 s)."""
    from shoal import sim
    from shoal.rl.fleets import held_messages, neighbour_links

    venv = shoal.rl.vector_env(SURVEY, 1, observation=["neighbours"], episode_length=375.0)
    venv.reset(seed=0)
    nb = venv.task.neighbours
    venv.step(np.zeros((1, 5, 3)))
    run = venv.fleets.runs[0]
    held = run.held()
    assert held is not None
    first = neighbour_links(held[0], held[1], nb)
    for _ in range(int(370.0 / 0.05)):
        venv.step(np.zeros((1, 5, 3)))
    assert venv.fleets.runs[0] is run and not run.fl.active.all()
    held = run.held()
    assert held is not None
    fresh = held_messages(sim.Received(*held), run.t, nb, 1)
    kept = held_messages(sim.Received(*held), run.t, nb, 1, first)
    assert fresh is not None and kept is not None and fresh[2].any()
    for a, b in zip(fresh, kept, strict=True):
        assert np.array_equal(a, b)


#: Both kinds of numpy-loop environment: a scenario, what its episodes draw, a collision radius every vehicle is
#: inside (m).
STEPPED = [
    pytest.param(SURVEY, {"position": 1.0}, 50.0, id="remus"),
    pytest.param("bluerov-formation-thruster-fault", {"fault_onset": [0.0, 0.1]}, 5.0, id="thrusters"),
]


@pytest.mark.parametrize(("name", "draws", "_radius"), STEPPED)
def test_a_recorded_episode_replays_to_the_bit(name: str, draws: dict, _radius: float, tmp_path: Path) -> None:
    venv = shoal.rl.vector_env(name, 1, record=True, randomize=draws, **SHORT)
    venv.reset(seed=9)
    rng = np.random.default_rng(1)
    shape = (1, venv.task.n_agents, venv.task.dof)
    rewards = [venv.step(rng.uniform(-1, 1, shape))[1] for _ in range(4)]
    ep = venv.episodes[0]
    assert ep is not None
    ep.save(tmp_path / "ep.json")
    _, again = shoal.rl.replay(name, Episode.load(tmp_path / "ep.json"))
    assert np.array_equal(again.mean(axis=1), np.array(rewards)[:, 0])
    with pytest.raises(ShoalError, match=r"shoal\.rl\.replay"):
        shoal.rl.replay_result(name, ep)


@pytest.mark.parametrize(("name", "_draws", "radius"), STEPPED)
def test_collisions_are_3d_and_penalised(name: str, _draws: dict, radius: float) -> None:
    weights = {"collision": 3.0, "formation": 0.0, "effort": 0.0}
    near = shoal.rl.vector_env(name, 1, collision_radius=radius, reward=weights, **SHORT)
    near.reset(seed=0)
    _, rew, *_ = near.step(np.zeros((1, near.task.n_agents, near.task.dof)))
    assert np.all(near.fleets.collisions() == 1.0) and rew[0] == pytest.approx(-3.0)
    far = shoal.rl.vector_env(name, 1, **SHORT)
    far.reset(seed=0)
    assert np.all(far.fleets.collisions() == 0.0)


def test_a_navigating_fleet_observes_its_estimate_and_refuses_the_truth() -> None:
    task = shoal.rl.make_task("remus/survey-navigation", **SHORT)
    assert task.section.observation[0] == "estimate"
    with pytest.raises(ScenarioError, match="cannot know") as info:
        shoal.rl.make_task("remus/survey-navigation", observation=["state"])
    assert "rl.observation" in str(info.value)


@pytest.mark.parametrize(
    ("options", "key", "match"),
    [
        ({"action_scale": [1.0, 2.0]}, "rl.action_scale", "3 components"),
        ({"randomize": {"fault_severity": [0.1, 0.5]}}, "rl.randomize.fault_severity", "rudder"),
        ({"scheme": "decentralized"}, "rl.scheme", "runs one scheme"),
        ({"case": "x"}, "rl.case", "no cases"),
        ({"engine": "numba"}, "engine", "numpy loop"),
        ({"reward": {"effort": float("nan")}}, "rl.reward.effort", "finite"),
    ],
)
def test_a_bad_rl_option_names_its_key(options: dict, key: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as info:
        shoal.rl.make_task(SURVEY, **options)
    assert key in str(info.value)


def test_a_path_file_with_a_bad_rl_table_is_refused(tmp_path: Path) -> None:
    from shoal.scenarios import path_data

    text = (Path(path_data.__file__).parent / "remus" / "survey.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text + '\n[rl]\nobservation = ["fault"]\n')
    with pytest.raises(ScenarioError, match="cannot be observed") as info:
        load_path_scenario(bad)
    assert "rl.observation" in str(info.value)
    good = tmp_path / "good.toml"
    good.write_text(text + "\n[rl]\nepisode_length = 1.0\n")
    assert shoal.rl.make_task(str(good)).steps == 20


def _six_dof_scenarios() -> list[str]:
    from shoal.scenarios.path_names import path_scenario_names
    from shoal.study.thruster_formation_scenario import bundled_thruster_formation

    return [*path_scenario_names(), *bundled_thruster_formation()]


@pytest.mark.parametrize("name", _six_dof_scenarios())
def test_every_bundled_six_dof_scenario_is_an_environment(name: str) -> None:
    venv = shoal.rl.vector_env(name, 2, episode_length=0.5)
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (2, venv.task.n_agents, venv.task.obs_dim)
    for _ in range(3):
        obs, rew, term, _, _ = venv.step(venv.action_space.sample())
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew)) and not term.any()


def test_a_recorded_episode_is_written_by_shoal_run_as_its_run(tmp_path: Path) -> None:
    import subprocess
    import sys

    venv = shoal.rl.vector_env(SURVEY, 1, record=True, randomize={"position": 1.0, "loss": [0.2, 0.4]},
                               episode_length=2.0)  # fmt: skip
    venv.reset(seed=5)
    rng = np.random.default_rng(4)
    seen = {}
    for k in range(1, 41):
        venv.step(rng.uniform(-1, 1, (1, 5, 3)))
        seen[k] = venv.fleets.sig["eta"][0].copy()
    ep = venv.episodes[0]
    assert ep is not None
    task, result = shoal.rl.replay_path(SURVEY, ep)
    every = task.scenario.record_every  # the file's: 20 steps
    assert result.eta.shape[0] == 40 // every + 1
    for j in range(1, result.eta.shape[0]):
        assert np.array_equal(result.eta[j], seen[j * every]), j
    ep.save(tmp_path / "ep.json")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "shoal.cli.main", "run", SURVEY, "--actions", str(tmp_path / "ep.json"), "--out",
           str(out), "--no-figures", "--plain"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (out / "metrics.csv").is_file() and (out / "timeseries.nc").is_file()
    (tmp_path / "bad.json").write_text("{}")
    bad = subprocess.run([*cmd[:6], str(tmp_path / "bad.json"), "--out", str(tmp_path / "o2")], capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert bad.returncode == 2 and "not a shoal.rl episode file" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize("name", [SURVEY, "bluerov-formation-thruster-fault"])
def test_a_six_dof_task_has_no_agent_diagram_and_says_so(name: str) -> None:
    with pytest.raises(ShoalError, match="no agent diagram"):
        shoal.rl.task_diagram(shoal.rl.make_task(name))
