"""shoal.rl: API conformance (PettingZoo, Gymnasium), determinism, autoreset, bad input, the residual port."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

import gymnasium
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from pettingzoo.test import parallel_api_test, parallel_seed_test

import shoal
import shoal.rl
from shoal import sim
from shoal.errors import ScenarioError, ShoalError
from shoal.rl.fleets import Episode

SHORT = {"engine": "numpy", "episode_length": 0.05}  # 5 steps of 0.01 s


def test_parallel_env_passes_the_pettingzoo_api_and_seed_tests() -> None:
    env = shoal.rl.parallel_env("thesis/3.7.2", **SHORT)
    assert env.possible_agents == [f"auv_{i}" for i in range(6)]
    parallel_api_test(env, num_cycles=20)
    parallel_seed_test(lambda: shoal.rl.parallel_env("thesis/3.7.2", **SHORT))


@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")
def test_gymnasium_make_passes_the_env_checker() -> None:
    env = gymnasium.make(shoal.rl.ENV_ID, scenario="thesis/3.7.2", **SHORT)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6, env.unwrapped.task.obs_dim) and obs.dtype == np.float32


def test_vector_env_is_array_native_and_declares_its_autoreset() -> None:
    venv = shoal.rl.vector_env("thesis/3.7.2", 3, **SHORT)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (3, 6, venv.task.obs_dim)
    assert venv.observation_space.contains(obs)
    obs, rew, term, trunc, _ = venv.step(venv.action_space.sample())
    assert rew.shape == (3,) and term.shape == trunc.shape == (3,)
    per_agent = shoal.rl.vector_env("thesis/3.7.2", 3, agent_rewards=True, **SHORT)
    per_agent.reset(seed=1)
    assert per_agent.step(np.zeros((3, 6, 3)))[1].shape == (3, 6)


def test_autoreset_is_next_step() -> None:
    venv = shoal.rl.vector_env("thesis/3.7.2", 2, randomize={"position": 1.0}, **SHORT)
    first, _ = venv.reset(seed=5)
    zero = np.zeros((2, 6, 3))
    for _ in range(4):
        _, _, term, trunc, _ = venv.step(zero)
        assert not trunc.any() and not term.any()
    last, _, term, trunc, _ = venv.step(zero)
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, _ = venv.step(np.ones((2, 6, 3)))  # the action of the reset step is ignored
    assert (rew == 0).all() and not trunc.any() and not term.any()
    assert not np.array_equal(obs, last) and not np.array_equal(obs, first)  # a new episode, newly drawn
    _, rew, _, _, _ = venv.step(zero)
    assert (rew != 0).all()


def test_the_same_seed_gives_the_same_episodes_to_the_bit(rl_rollout: Callable[..., Any]) -> None:
    opts = {"randomize": {"position": 2.0, "heading": 0.3, "loss": [0.1, 0.5]}, "case": "20 %", **SHORT}
    # eight steps (through an autoreset) of actions in [-1.5, 1.5]
    o1, r1, _ = rl_rollout("comm/loss", 2, 7, 8, scale=1.5, action_seed=0, **opts)
    o2, r2, _ = rl_rollout("comm/loss", 2, 7, 8, scale=1.5, action_seed=0, **opts)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    o3, _, _ = rl_rollout("comm/loss", 2, 8, 8, scale=1.5, action_seed=0, **opts)
    assert not np.array_equal(o1, o3)


def test_an_environment_does_not_depend_on_its_neighbours_in_the_batch() -> None:
    venv2 = shoal.rl.vector_env("thesis/3.7.2", 2, randomize={"position": 1.0}, **SHORT)
    venv3 = shoal.rl.vector_env("thesis/3.7.2", 3, randomize={"position": 1.0}, **SHORT)
    a, _ = venv2.reset(seed=3)
    b, _ = venv3.reset(seed=3)
    assert np.array_equal(a, b[:2])


def test_common_draws_give_every_environment_the_same_episode() -> None:
    venv = shoal.rl.vector_env("thesis/3.7.2", 3, randomize={"position": 1.0}, **SHORT)
    obs, _ = venv.reset(seed=2, options={"common": True})
    assert np.array_equal(obs[0], obs[1]) and np.array_equal(obs[0], obs[2])
    obs, _ = venv.reset(seed=2)
    assert not np.array_equal(obs[0], obs[1])
    with pytest.raises(ShoalError, match="unknown 'same'"):
        venv.reset(seed=2, options={"same": True})


def test_a_zero_residual_is_the_unmodified_controller_to_the_bit() -> None:
    env = shoal.rl.vector_env("thesis/3.7.2", 1, **SHORT)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros((1, 6, 3)))
    p = sim.with_values(shoal.load("thesis/3.7.2").problem(scheme="semi_desired"), {"t_final": 0.05})
    st = sim.init(p, engine="numpy")
    st, out = sim.advance(p, st, steps=5)
    assert np.array_equal(env.fleets.sig["eta"][0], out.eta)


def test_the_residual_port_adds_to_the_controllers_command() -> None:
    p = sim.with_values(shoal.load("thesis/3.7.2").problem(scheme="semi_desired"), {"t_final": 0.05})
    r = np.linspace(-5.0, 5.0, 18).reshape(6, 3)
    a = sim.init(p, engine="numpy")
    b = a.copy()
    _, oa = sim.advance(p, a, steps=1)
    _, ob = sim.advance(p, b, steps=1, inputs={"tau_residual": r})
    assert not np.array_equal(oa.eta, ob.eta)
    with pytest.raises(shoal.errors.SimulationError, match="not both"):
        sim.advance(p, b, inputs={"tau": r, "tau_residual": r})
    with pytest.raises(shoal.errors.SimulationError, match=r"inputs\['tau_residual'\] of agent 1"):
        sim.advance(p, b, inputs={"tau_residual": np.full((6, 3), np.nan)})


def test_actions_outside_the_space_are_clipped_and_nan_is_refused() -> None:
    def last(action: float) -> np.ndarray:
        env = shoal.rl.vector_env("thesis/3.7.2", 1, **SHORT)
        env.reset(seed=0)
        return env.step(np.full((1, 6, 3), action))[0]

    assert np.array_equal(last(7.0), last(1.0))
    env = shoal.rl.vector_env("thesis/3.7.2", 1, **SHORT)
    env.reset(seed=0)
    with pytest.raises(ShoalError, match="finite"):
        env.step(np.full((1, 6, 3), np.nan))
    with pytest.raises(ShoalError, match=r"shape \(1, 6, 3\)"):
        env.step(np.zeros((6, 3)))


def test_a_recorded_episode_replays_to_the_bit(tmp_path: Path) -> None:
    venv = shoal.rl.vector_env("thesis/3.7.2", 1, record=True, randomize={"position": 1.0}, **SHORT)
    venv.reset(seed=11)
    rng = np.random.default_rng(2)
    rewards = [venv.step(rng.uniform(-1, 1, (1, 6, 3)))[1] for _ in range(4)]
    episode = venv.episodes[0]
    assert episode is not None and len(episode.actions) == 4 and "eta0" in episode.values
    _, replayed = shoal.rl.replay("thesis/3.7.2", episode, **SHORT)
    assert np.array_equal(replayed.mean(axis=1), np.array(rewards)[:, 0])
    episode.save(tmp_path / "episode.json")
    _, again = shoal.rl.replay("thesis/3.7.2", Episode.load(tmp_path / "episode.json"), **SHORT)
    assert np.array_equal(again, replayed)


@pytest.mark.parametrize(
    ("options", "key", "match"),
    [
        ({"observation": ["state", "speed"]}, "rl.observation", "unknown observation 'speed'"),
        ({"observation": ["true_fault"]}, "rl.observation", "cannot be observed"),
        ({"reward": {"formation": float("nan")}}, "rl.reward.formation", "finite"),
        ({"action_scale": [1.0, 2.0]}, "rl.action_scale", "3 components"),
        ({"action": "torque"}, "rl.action", "residual"),
        ({"randomize": {"fault_onset": [1.0, 2.0]}}, "rl.randomize.fault_onset", "no actuator fault"),
        ({"randomize": {"loss": [0.5, 0.1]}}, "rl.randomize.loss", "low <= high"),
        ({"speed": 1}, "rl.speed", "speed"),
    ],
)
def test_a_bad_rl_section_names_its_key(options: dict, key: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as info:
        shoal.rl.make_task("thesis/3.7.2", **options)
    assert info.value.key is not None and info.value.key.startswith(key)
    assert "\n" not in str(info.value)


def test_the_true_state_is_refused_where_sensing_is_on() -> None:
    sensed = shoal.load("thesis/3.7.2").with_values({"sensing.enabled": True})
    with pytest.raises(ScenarioError, match="'estimate'") as info:
        shoal.rl.make_task(sensed, observation=["state"])
    assert info.value.key == "rl.observation"
    env = shoal.rl.vector_env(sensed, 1, observation=["estimate"], **SHORT)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros((1, 6, 3)))
    truth = np.concatenate([env.fleets.sig["eta"], env.fleets.sig["nu"]], axis=2)
    assert obs.shape == (1, 6, 6) and not np.allclose(obs, truth, atol=1e-6)  # the navigation's, not the truth


def test_a_scenario_file_with_a_bad_rl_section_exits_2(tmp_path: Path) -> None:
    src = Path(shoal.__file__).parent / "scenarios" / "data" / "thesis" / "3.7.2.toml"
    good = src.read_text() + '\n[rl]\naction = "residual"\nobservation = ["error", "time"]\n[rl.reward]\neffort = 0.0\n'
    (tmp_path / "good.toml").write_text(good)
    task = shoal.rl.make_task(str(tmp_path / "good.toml"))
    assert task.section.observation == ["error", "time"] and task.obs_dim == 7 and task.section.reward.effort == 0.0
    (tmp_path / "bad.toml").write_text(good.replace("effort = 0.0", "effort = inf"))
    with pytest.raises(ScenarioError, match=r"rl\.reward\.effort"):
        shoal.load(str(tmp_path / "bad.toml"))
    proc = subprocess.run([sys.executable, "-m", "shoal.cli.main", "show", str(tmp_path / "bad.toml")],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2 and "rl.reward.effort" in proc.stderr and "Traceback" not in proc.stderr


def test_the_catalog_vehicles_have_a_size() -> None:
    task = shoal.rl.make_task("thesis/3.7.2", engine="numpy")
    assert np.allclose(task.radius, [0.94, 0.94, 0.94, 0.6275, 0.6275, 0.6275])
    env = shoal.rl.vector_env("thesis/3.7.2", 1, **SHORT)
    env.reset(seed=0)
    assert env.fleets.collisions().sum() == 6  # every vehicle starts at the origin


def test_the_compiled_vector_env_equals_numpy_to_the_bit() -> None:
    pytest.importorskip("numba")
    opts = {"episode_length": 0.06, "randomize": {"position": 1.0}}
    fast = shoal.rl.vector_env("thesis/3.7.2", 3, engine="numba", **opts)
    ref = shoal.rl.vector_env("thesis/3.7.2", 3, engine="numpy", **opts)
    a, _ = fast.reset(seed=4)
    b, _ = ref.reset(seed=4)
    assert [len(c.state.stacks) for c in fast.fleets.cohorts] == [1]  # one compiled call per step for the batch
    rng = np.random.default_rng(0)
    for _ in range(9):
        act = rng.uniform(-1, 1, (3, 6, 3))
        a, ra, *_ = fast.step(act)
        b, rb, *_ = ref.step(act)
        assert np.array_equal(a, b) and np.array_equal(ra, rb)


def test_a_diverging_run_terminates_with_its_penalty_and_resets() -> None:
    scen = shoal.load("thesis/3.7.2").with_values({"simulation.divergence_threshold": 50.0})
    venv = shoal.rl.vector_env(scen, 2, engine="numpy", episode_length=2.0, action="force", action_scale=[1e4])
    venv.reset(seed=0)
    push = np.zeros((2, 6, 3))
    push[0] = 1.0  # fleet 0 is pushed away at full force, fleet 1 is left uncontrolled
    for _ in range(199):
        _, rew, term, trunc, _ = venv.step(push)
        if term[0]:
            break
    assert term[0] and not trunc[0] and not term[1]
    assert rew[0] <= -100.0  # the divergence penalty
    _, rew, term, _, _ = venv.step(push)
    assert rew[0] == 0.0 and not term[0]  # the next step reset it
    assert len(venv.fleets.cohorts) == 2  # it runs in a cohort of its own


def test_the_task_blocks_are_wired_into_the_agent_diagram() -> None:
    text = shoal.rl.task_diagram(shoal.rl.make_task("thesis/4.3.2")).to_text()
    assert "RlCommand.tau -> FaultyActuators.tau_cmd" in text or "RlCommand.tau -> " in text
    for wire in ("RlAction.force -> RlCommand.force", "FleetModel.eta -> RlObservation.eta", "RlCommand.tau -> RlReward.tau"):
        assert wire in text
    assert "-> RlCommand.tau" in text  # residual: the controllers' command is summed
    force = shoal.rl.task_diagram(shoal.rl.make_task("thesis/3.7.2", action="force")).to_text()
    assert "-> RlCommand.tau" not in force


@pytest.mark.parametrize("name", __import__("shoal.scenarios.loader", fromlist=["x"]).bundled_names())
def test_every_bundled_scenario_is_an_environment(name: str) -> None:
    venv = shoal.rl.vector_env(name, 2, engine="numpy", episode_length=0.02)
    obs, _ = venv.reset(seed=0)
    obs, rew, *_ = venv.step(np.zeros(venv.action_space.shape))
    assert obs.shape == (2, venv.task.n_agents, venv.task.obs_dim) and np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))


def test_the_example_scenario_with_an_rl_section_draws_its_faults() -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / "rl-loe.toml"
    venv = shoal.rl.vector_env(str(path), 2, engine="numpy", episode_length=0.05)
    assert venv.task.section.steps_per_action == 5 and venv.task.obs_dim == 9
    venv.reset(seed=1)
    drawn = [ep.values for ep in venv.episodes if ep is not None]
    onsets = [v["actuator.faults[0].onset"] for v in drawn]
    assert all(0.5 <= o <= 4.0 for o in onsets) and onsets[0] != onsets[1]
    assert all(0.5 <= v["actuator.faults[1].severity"] <= 0.8 for v in drawn)


def test_shoal_run_replays_a_recorded_episode(tmp_path: Path) -> None:
    opts = {"episode_length": 0.05, "randomize": {"position": 1.0}, "action_scale": [200.0]}
    venv = shoal.rl.vector_env("thesis/3.7.2", 1, engine="numpy", record=True, **opts)
    venv.reset(seed=9)
    rng = np.random.default_rng(3)
    for _ in range(5):
        venv.step(rng.uniform(-1, 1, (1, 6, 3)))
    episode = venv.episodes[0]
    assert episode is not None and episode.task["action_scale"] == [200.0]
    res = shoal.rl.replay_result("thesis/3.7.2", episode)
    assert res.t.shape == (6,) and np.array_equal(res.eta[-1], venv.fleets.sig["eta"][0])  # the same run, to the bit
    episode.save(tmp_path / "ep.json")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "shoal.cli.main", "run", "thesis/3.7.2", "--actions", str(tmp_path / "ep.json"),
           "--out", str(out), "--no-figures", "--no-report", "--quiet"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    runs = (out / "runs.csv").read_text()
    rows = runs.strip().splitlines()[1:]
    assert len(rows) == 1 and ",semi_desired," in rows[0] and ",numpy," in rows[0]  # the episode's run only
    (tmp_path / "bad.json").write_text("{}")
    bad = subprocess.run([*cmd[:6], str(tmp_path / "bad.json"), "--out", str(tmp_path / "o2")], capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert bad.returncode == 2 and "not a shoal.rl episode" in bad.stderr and "Traceback" not in bad.stderr


def test_a_force_action_replaces_the_controllers_command() -> None:
    venv = shoal.rl.vector_env("thesis/3.7.2", 1, action="force", action_scale=[10.0, 20.0, 3.0],
                               observation=["formation_error", "time"], **SHORT)  # fmt: skip
    venv.reset(seed=0)
    obs, *_ = venv.step(np.full((1, 6, 3), 0.5))
    assert np.array_equal(venv.fleets.sig["tau"][0], np.tile([5.0, 10.0, 1.5], (6, 1)))
    assert obs.shape == (1, 6, 4) and np.allclose(obs[0, :, 3], 1 / 5)  # the fraction of the episode done


def test_a_drawn_current_moves_the_fleet() -> None:
    opts = {"case": "0.1 m/s", "engine": "numpy", "episode_length": 0.3, "observation": ["state"]}
    calm = shoal.rl.vector_env("env/current", 1, **opts)
    drawn = shoal.rl.vector_env("env/current", 1, randomize={"current_speed": [0.8, 1.0], "current_direction": [0.0, 0.5]},
                                **opts)  # fmt: skip
    calm.reset(seed=0)
    drawn.reset(seed=0)
    episode = drawn.episodes[0]
    assert episode is not None and 0.8 <= episode.values["onboard.current.field.speed"] <= 1.0
    for _ in range(30):
        a, *_ = calm.step(np.zeros((1, 6, 3)))
        b, *_ = drawn.step(np.zeros((1, 6, 3)))
    assert np.abs(a - b).max() > 1e-3


def test_the_received_messages_are_observed_on_the_compiled_engine_as_on_numpy() -> None:
    pytest.importorskip("numba")
    opts = {"case": "20 %", "scheme": "semi_desired", "episode_length": 0.6, "observation": ["neighbours"]}
    fast = shoal.rl.vector_env("comm/loss", 2, engine="numba", **opts)
    ref = shoal.rl.vector_env("comm/loss", 2, engine="numpy", **opts)
    assert fast.task.engine == "numba"
    a, _ = fast.reset(seed=1)
    b, _ = ref.reset(seed=1)
    d = fast.task.problem.plant.fleet.dof
    ages = []
    for _ in range(55):
        act = np.zeros((2, 6, 3))
        a, *_ = fast.step(act)
        b, *_ = ref.step(act)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        ages.append(a.reshape(2, 6, -1, d + 1)[..., d].copy())
    age = np.array(ages)
    assert age.max() > 0.2 and (np.diff(age, axis=0) < 0).any()  # messages get old, and fresh ones arrive


def test_the_navigation_estimate_is_observed_on_the_compiled_engine_as_on_numpy() -> None:
    pytest.importorskip("numba")
    sensed = shoal.load("thesis/3.7.2").with_values({"sensing.enabled": True})
    opts = {"episode_length": 0.3, "observation": ["estimate"]}
    fast = shoal.rl.vector_env(sensed, 2, engine="numba", **opts)
    ref = shoal.rl.vector_env(sensed, 2, engine="numpy", **opts)
    assert fast.task.engine == "numba"
    a, _ = fast.reset(seed=2)
    b, _ = ref.reset(seed=2)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    for _ in range(25):
        a, *_ = fast.step(np.zeros((2, 6, 3)))
        b, *_ = ref.step(np.zeros((2, 6, 3)))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    truth = np.concatenate([fast.fleets.sig["eta"], fast.fleets.sig["nu"]], axis=2)
    assert not np.allclose(a, truth, atol=1e-6)  # the navigation's, not the truth
