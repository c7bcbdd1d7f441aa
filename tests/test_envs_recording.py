"""An episode of either environment is recorded as a run folder, read back like a run's."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from _scenarios import spinning_car

from concic.core.errors import InputError
from concic.envs.dm_env_env import DmPathTrackingEnv
from concic.envs.gym_env import PathTrackingEnv
from concic.io.recording import read_series
from concic.io.replay import describe

# the bicycle plant has tyre signals; the sensor is noisy, so the measured and the true
# offsets differ and each must land in its own series
NOISY = (
    "plant=nonlinear3",
    "simulation.duration_s=2.0",
    "disturbances.offset_noise_std_m=0.005",
    "disturbances.heading_noise_std_rad=0.005",
)


def _drive(env: PathTrackingEnv, policy, seed: int = 0):
    """One episode: the measured and true offsets at every control instant, the rewards."""
    obs, info = env.reset(seed=seed)
    measured, true, rewards = [obs[0]], [env.task.loop.errors.offset_m], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy())
        measured.append(obs[0])
        true.append(env.task.loop.errors.offset_m)
        rewards.append(reward)
        if terminated or truncated:
            return np.array(measured), np.array(true), np.array(rewards), info


def _blocks(entities) -> set[str]:
    """Entity names with the trace's block numbers folded: one block per flush, and flushes
    also follow the wall clock (a loaded machine makes more)."""
    return {re.sub(r"^/world/trace/\d+$", "/world/trace/*", e) for e in entities}


def _at(series, name: str, times: np.ndarray) -> np.ndarray:
    t, v = series[name]
    idx = np.searchsorted(t, times - 1e-9)
    np.testing.assert_allclose(t[idx], times, atol=1e-9, err_msg=name)
    return v[idx]


def test_an_lqr_episode_is_recorded_as_concic_run_records_the_same_scenario(tmp_path: Path):
    from concic.run.runner import run_scenario

    env = PathTrackingEnv("circle", NOISY, record_to=tmp_path / "episodes")
    measured, _, _, info = _drive(env, env.policy_action)
    assert info["stop_reason"] == "duration"
    (episode,) = env.task.recorded_episodes
    # the same scenario and sensor seed through the runner
    seed = json.loads((episode / "summary.json").read_text())["episode"]["seed"]
    scenario = dataclasses.replace(env.task.scenario, seed=seed)
    run = run_scenario(scenario, out_dir=tmp_path / "runs", figures=False)
    assert run.status == "completed"
    ours, theirs = read_series(episode / "run.rrd"), read_series(run.run_dir / "run.rrd")
    assert set(ours) == set(theirs) | {"episode/reward"}
    for name, (t, v) in theirs.items():
        t_ep, v_ep = ours[name]
        if name.startswith("errors/measured/"):
            # the episode adds the last observation the agent saw
            assert len(t_ep) == len(t) + 1
            t_ep, v_ep = t_ep[:-1], v_ep[:-1]
        np.testing.assert_allclose(t_ep, t, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(v_ep, v, rtol=1e-9, atol=1e-9, err_msg=name)
    np.testing.assert_array_equal(ours["errors/measured/offset_m"][1], measured)
    # the same entities (3D scene, path, preview, meta) and the same timeline
    a, b = describe(episode / "run.rrd"), describe(run.run_dir / "run.rrd")
    assert set(a.temporal) == set(b.temporal) | {"/series/episode"}
    assert _blocks(a.static) == _blocks(b.static)
    assert a.time_range_s == b.time_range_s
    assert (episode / "scenario.toml").read_text() == (run.run_dir / "scenario.toml").read_text()


def test_an_episode_that_leaves_the_path_loses_nothing(tmp_path: Path) -> None:
    env = PathTrackingEnv("circle", NOISY, max_offset_m=0.3, record_to=tmp_path)
    measured, true, rewards, info = _drive(env, lambda: -np.ones(env.action_space.shape))
    assert info["stop_reason"] == "max_offset" and abs(true[-1]) > 0.3
    (episode,) = env.task.recorded_episodes
    series = read_series(episode / "run.rrd")
    dt = env.control_dt_s
    times = np.arange(len(true)) * dt
    # every observation the agent saw, the terminal one included, step by step
    t_meas, v_meas = series["errors/measured/offset_m"]
    np.testing.assert_allclose(t_meas, times, atol=1e-9)
    np.testing.assert_array_equal(v_meas, measured)
    assert not np.allclose(measured, true)  # the noise: two different series
    # the true offset, re-projected from the recorded poses, up to the last physics step
    np.testing.assert_allclose(_at(series, "errors/offset_m", times), true, atol=1e-9)
    assert series["errors/offset_m"][0][-1] == pytest.approx(times[-1], abs=1e-9)
    t_rew, v_rew = series["episode/reward"]
    np.testing.assert_allclose(t_rew, times[1:], atol=1e-9)
    np.testing.assert_array_equal(v_rew, rewards)
    summary = json.loads((episode / "summary.json").read_text())
    assert summary["status"] == "left_path" and "exceeded max_offset_m 0.3 m" in summary["reason"]
    assert summary["episode"]["steps"] == len(rewards)
    assert summary["episode"]["return"] == pytest.approx(rewards.sum(), rel=1e-12)


def test_dm_env_episodes_are_recorded_one_folder_each_through_the_auto_reset(tmp_path: Path):
    env = DmPathTrackingEnv("circle", NOISY, max_offset_m=0.3, record_to=tmp_path)
    ts = env.reset()
    measured, true = [ts.observation[0]], [env.task.loop.errors.offset_m]
    while not ts.last():
        ts = env.step(-np.ones(env.action_spec().shape))
        measured.append(ts.observation[0])
        true.append(env.task.loop.errors.offset_m)
    assert ts.discount == 0.0
    ts = env.step(np.zeros(env.action_spec().shape))  # dm_env: a step after LAST resets
    assert ts.first()
    for _ in range(5):
        env.step(np.zeros(env.action_spec().shape))
    env.close()
    first, second = env.task.recorded_episodes
    assert (first.name, second.name) == ("episode-0000", "episode-0001")
    series = read_series(first / "run.rrd")
    np.testing.assert_array_equal(series["errors/measured/offset_m"][1], measured)
    times = np.arange(len(true)) * env.task.scenario.simulation.control_dt_s
    np.testing.assert_allclose(_at(series, "errors/offset_m", times), true, atol=1e-9)
    assert json.loads((first / "summary.json").read_text())["status"] == "left_path"
    cut = json.loads((second / "summary.json").read_text())
    assert cut["status"] == "interrupted" and "close()" in cut["reason"]
    assert cut["episode"]["steps"] == 5
    t, _ = read_series(second / "run.rrd")["errors/offset_m"]
    assert t[-1] == pytest.approx(0.05, abs=1e-9)


def test_a_diverged_episode_keeps_every_finite_step_and_says_when(tmp_path: Path) -> None:
    """car_os above its critical speed on the linear model spins until the plant's speed
    check (100 x max_speed_mps) stops it."""
    env = PathTrackingEnv(
        "circle",
        spinning_car(60.0),
        max_offset_m=1e7,
        record_to=tmp_path,
    )
    _, true, rewards, info = _drive(env, lambda: np.full(env.action_space.shape, 0.01))
    assert "diverged" in info
    (episode,) = env.task.recorded_episodes
    summary = json.loads((episode / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["reason"] == info["diverged"]
    series = read_series(episode / "run.rrd")
    t, v = series["errors/offset_m"]
    # the steps before the failing one: all there, all finite
    last_good = (len(true) - 2) * env.control_dt_s
    assert t[-1] == pytest.approx(last_good, abs=1e-9)
    assert np.all(np.isfinite(v))
    # re-projected from the recorded poses, the offsets are the env's while the car is on the
    # path's scale (later it moves tens of metres a step and two projections may differ in mm)
    times = np.arange(500) * env.control_dt_s
    np.testing.assert_allclose(_at(series, "errors/offset_m", times), true[:500], atol=1e-9)
    assert len(series["episode/reward"][0]) == len(rewards)


def test_a_reset_mid_episode_closes_its_recording_as_interrupted(tmp_path: Path) -> None:
    env = PathTrackingEnv("circle", ("plant=kinematic",), record_to=tmp_path)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(env.action_space.shape))
    env.reset(seed=1)
    env.close()
    first, second = env.task.recorded_episodes
    summary = json.loads((first / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "reset" in summary["reason"]
    assert summary["end_time_s"] == pytest.approx(0.1)
    assert json.loads((second / "summary.json").read_text())["episode"]["steps"] == 0


def test_concic_replay_describes_an_episode_like_a_run(tmp_path: Path, capsys) -> None:
    from concic.cli import main

    env = PathTrackingEnv("circle", NOISY, max_offset_m=0.3, record_to=tmp_path)
    _drive(env, lambda: -np.ones(env.action_space.shape))
    (episode,) = env.task.recorded_episodes
    capsys.readouterr()
    assert main(["replay", str(episode), "--summary"]) == 0
    text = capsys.readouterr().out
    assert "run: circle | agent (concic.envs) on nonlinear3 | status left_path" in text
    assert "series/errors/measured" in text and "world:" in text
    assert main(["replay", str(episode), "--table", str(tmp_path / "t.csv")]) == 0
    assert (tmp_path / "t.csv").stat().st_size > 0


def test_record_to_a_file_is_refused_in_one_line_and_writes_nothing(tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.write_text("")
    with pytest.raises(InputError, match="record_to: is a file"):
        PathTrackingEnv("circle", ("plant=kinematic",), record_to=target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
