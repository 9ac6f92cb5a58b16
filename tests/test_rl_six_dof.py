"""shoal.rl on 6-DOF thruster formations: API conformance, the unmodified loop to the bit, draws, the network, bad input."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")


import shoal.rl
from shoal.errors import ScenarioError
from shoal.rl.task6 import DEFAULT_ACTION_SCALE6, Task6, thruster_scenario
from shoal.study.thruster_formation import simulate_formation

FAULT = "bluerov-formation-thruster-fault"
ACOUSTIC = "bluerov-formation-thruster-fault-acoustic"
SHORT = {"episode_length": 0.25}  # 5 steps of 0.05 s


def test_a_thruster_formation_is_a_six_dof_task() -> None:
    task = shoal.rl.make_task(FAULT, scheme="semi_desired")
    assert isinstance(task, Task6)
    assert task.dof == 6 and task.n_agents == 4
    assert task.scale.tolist() == list(DEFAULT_ACTION_SCALE6)
    # a ring: two in-neighbours each; state 12 + error 12 + neighbours 2 x (6 + 1)
    assert task.neighbours.shape == (4, 2) and task.obs_dim == 12 + 12 + 14
    assert task.radius.tolist() == [0.5 * 0.457] * 4  # half the BlueROV2's length


@pytest.mark.parametrize("scheme", ["semi_desired", "model_dependent"])
def test_a_zero_residual_is_the_formation_loop_to_the_bit(scheme: str) -> None:
    venv = shoal.rl.vector_env(FAULT, 1, scheme=scheme, episode_length=1.0)
    venv.reset(seed=0)
    spec = dataclasses.replace(venv.task.spec, t_final=1.0)
    ref = simulate_formation(spec, scheme, True, 1)
    for k in range(1, 21):
        venv.step(np.zeros((1, 4, 6)))
        sig = venv.fleets.sig
        assert np.array_equal(sig["eta"][0], ref.eta[k]) and np.array_equal(sig["nu"][0], ref.nu[k])
        assert np.array_equal(sig["z1d"][0], ref.z1d[k])


def test_the_residual_is_added_to_the_demand_and_force_replaces_it() -> None:
    a = np.zeros((1, 4, 6))
    a[0, 1, 2] = 0.5  # agent 2 pushed down with 5 N
    venv = shoal.rl.vector_env(FAULT, 1, scheme="semi_desired", **SHORT)
    venv.reset(seed=0)
    law = venv.fleets.runs[0].tau_law.copy()
    venv.step(a)
    got = venv.fleets.runs[0]
    assert got is not None
    # the demand of the step just taken was the law's plus 5 N of heave on agent 2
    ref = shoal.rl.vector_env(FAULT, 1, scheme="semi_desired", **SHORT)
    ref.reset(seed=0)
    ref.step(np.zeros((1, 4, 6)))
    assert not np.array_equal(got.eta[1], ref.fleets.runs[0].eta[1])
    forced = shoal.rl.vector_env(FAULT, 1, scheme="semi_desired", action="force", **SHORT)
    forced.reset(seed=0)
    forced.fleets.runs[0].act(a[0] * forced.task.scale, replace=True)
    assert np.array_equal(forced.fleets.runs[0].demand, a[0] * forced.task.scale)
    assert law[1, 2] != 0.0


def test_the_same_seed_gives_the_same_episodes_and_draws_differ_per_environment(rl_rollout: Callable[..., Any]) -> None:
    opts = {"randomize": {"position": 0.5, "heading": 0.2, "fault_onset": [0.05, 0.2]}, **SHORT}
    a, _, va = rl_rollout(FAULT, 3, 11, 5, **opts)
    b, _, _ = rl_rollout(FAULT, 3, 11, 5, **opts)
    assert np.array_equal(a, b)
    onsets = [v["faults[0].onset"] for v in va]
    assert len(set(onsets)) == 3 and all(0.05 <= x <= 0.2 for x in onsets)
    assert not np.array_equal(a[0, 0], a[0, 1])  # the drawn start differs between environments


def test_autoreset_is_next_step_and_truncates_at_the_episode_length() -> None:
    venv = shoal.rl.vector_env(FAULT, 2, randomize={"position": 0.5}, **SHORT)
    first, _ = venv.reset(seed=3)
    zero = np.zeros((2, 4, 6))
    for _ in range(4):
        _, _, term, trunc, _ = venv.step(zero)
        assert not trunc.any() and not term.any()
    _, _, term, trunc, _ = venv.step(zero)
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, _ = venv.step(zero)  # the reset step: action ignored, reward 0
    assert np.array_equal(rew, np.zeros(2)) and not (term | trunc).any()
    assert not np.array_equal(obs, first)  # a new episode: new draws


def test_the_acoustic_network_is_observed_as_received_with_its_age() -> None:
    venv = shoal.rl.vector_env(ACOUSTIC, 1, scheme="semi_desired", observation=["neighbours"], episode_length=2.0)
    obs, _ = venv.reset(seed=0)
    ages = []
    for _ in range(30):
        obs = venv.step(np.zeros((1, 4, 6)))[0]
        ages.append(obs[0, :, 6::7].copy())  # the age column of each neighbour
    ages_arr = np.array(ages)
    assert ages_arr.max() > 0.0  # messages are held between packets: they age
    assert np.all(ages_arr >= 0.0)
    ideal = shoal.rl.vector_env(FAULT, 1, scheme="semi_desired", observation=["neighbours"], episode_length=2.0)
    ideal.reset(seed=0)
    for _ in range(30):
        got = ideal.step(np.zeros((1, 4, 6)))[0]
    assert np.all(got[0, :, 6::7] == 0.0)  # the ideal network: the neighbours' poses now


def test_a_drawn_loss_seeds_and_changes_the_network() -> None:
    opts = {"scheme": "semi_desired", "randomize": {"loss": [0.0, 0.9]}, "episode_length": 2.0}
    venv = shoal.rl.vector_env(ACOUSTIC, 2, **opts)
    venv.reset(seed=4)
    losses = [ep.values["network.default.loss"] for ep in venv.episodes]
    assert losses[0] != losses[1]
    for _ in range(40):
        venv.step(np.zeros((2, 4, 6)))
    stats = [run.ctx.statistics() for run in venv.fleets.runs]
    assert stats[0]["network_packets_lost"] != stats[1]["network_packets_lost"]


def test_a_run_beyond_the_laws_pitch_limit_terminates_with_its_penalty() -> None:
    # a force big in any direction only saturates the thrusters; a pitch moment kept up turns the vehicle over
    venv = shoal.rl.vector_env(FAULT, 2, action="force", action_scale=[1e3], reward={"divergence": 50.0},
                               episode_length=2.0)  # fmt: skip
    venv.reset(seed=0)
    pitch = np.zeros((2, 4, 6))
    pitch[0, :, 4] = 1.0
    term = np.zeros(2, dtype=bool)
    for _ in range(40):
        _, rew, term, _, _ = venv.step(pitch)
        if term.any():
            break
    assert term.tolist() == [True, False] and rew[0] <= -50.0
    _, rew, term, _, _ = venv.step(pitch)  # the next step resets it
    assert rew[0] == 0.0 and not term[0] and not venv.fleets.diverged[0]


@pytest.mark.parametrize(
    ("options", "key", "match"),
    [
        ({"action_scale": [1.0, 2.0, 3.0]}, "rl.action_scale", "6 components"),
        ({"randomize": {"fault_severity": [0.1, 0.5]}}, "rl.randomize.fault_severity", "'float'"),
        ({"randomize": {"loss": [0.1, 0.2]}}, "rl.randomize.loss", "no \\[network\\]"),
        ({"scheme": "nope"}, "rl.scheme", "no scheme"),
        ({"case": "nope"}, "rl.case", "no case"),
        ({"engine": "numba"}, "engine", "numpy loop"),
        ({"observation": ["fault"]}, "rl.observation", "cannot be observed"),
    ],
)
def test_a_bad_rl_option_names_its_key(options: dict, key: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as info:
        shoal.rl.make_task(FAULT, **options)
    assert key in str(info.value)


def test_a_thruster_file_with_a_bad_rl_table_is_refused_and_a_good_one_is_read(tmp_path: Path) -> None:
    from shoal.study.thruster_formation_scenario import thruster_formation_source

    raw, _, _ = thruster_formation_source(FAULT)  # type: ignore[misc]
    text = (Path(shoal.rl.__file__).parents[1] / "study" / "data" / "bluerov_formation.toml").read_text()
    good = tmp_path / "good.toml"
    good.write_text(text + '\n[rl]\nscheme = "semi_states"\nepisode_length = 1.0\n[rl.reward]\neffort = 0.0\n')
    task = shoal.rl.make_task(str(good))
    assert isinstance(task, Task6) and task.scheme == "semi_states" and task.steps == 20
    assert task.section.reward.effort == 0.0
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[rl.reward]\neffort = -1.0\n")
    with pytest.raises(ScenarioError, match=r"rl\.reward\.effort"):
        thruster_scenario(str(bad))
    assert raw["thruster_formation"]["vehicle"] == "bluerov2_heavy"


def test_a_severity_range_reaching_a_total_loss_is_refused(tmp_path: Path) -> None:
    text = (Path(shoal.rl.__file__).parents[1] / "study" / "data" / "bluerov_formation.toml").read_text()
    path = tmp_path / "loe.toml"
    path.write_text(text.replace('kind = "float"', 'kind = "loe"\nseverity = 0.5'))
    task = shoal.rl.make_task(str(path), randomize={"fault_severity": [0.2, 0.8]})
    venv = shoal.rl.vector_env(str(path), 2, randomize={"fault_severity": [0.2, 0.8]}, **SHORT)
    venv.reset(seed=2)
    drawn = [ep.values["faults[0].severity"] for ep in venv.episodes]
    assert all(0.2 <= s <= 0.8 for s in drawn) and isinstance(task, Task6)
    assert [run.spec.faults[0][1].severity for run in venv.fleets.runs] == drawn
    with pytest.raises(ScenarioError, match=r"rl\.randomize\.fault_severity"):
        shoal.rl.make_task(str(path), randomize={"fault_severity": [0.2, 1.0]})


def test_a_recorded_episode_is_written_by_shoal_run_as_its_run(tmp_path: Path) -> None:
    import subprocess
    import sys

    venv = shoal.rl.vector_env(FAULT, 1, record=True, scheme="semi_states", randomize={"position": 0.3}, **SHORT)
    venv.reset(seed=4)
    rng = np.random.default_rng(2)
    seen = []
    for _ in range(3):
        venv.step(rng.uniform(-1, 1, (1, 4, 6)))
        seen.append(venv.fleets.sig["eta"][0].copy())
    ep = venv.episodes[0]
    assert ep is not None
    task, run = shoal.rl.replay_formation(FAULT, ep)
    assert task.scheme == "semi_states" and run.eta.shape[0] == 4  # the start and three steps
    for k in range(3):
        assert np.array_equal(run.eta[k + 1], seen[k])
    ep.save(tmp_path / "ep.json")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "shoal.cli.main", "run", FAULT, "--actions", str(tmp_path / "ep.json"), "--out",
           str(out), "--no-figures", "--quiet"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = (out / "metrics.csv").read_text().splitlines()
    assert any(",semi_states," in r for r in rows) and not any(",semi_desired," in r for r in rows)
    (tmp_path / "bad.json").write_text("{}")
    bad = subprocess.run([*cmd[:6], str(tmp_path / "bad.json"), "--out", str(tmp_path / "o2")], capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert bad.returncode == 2 and "not a shoal.rl episode file" in bad.stderr and "Traceback" not in bad.stderr
