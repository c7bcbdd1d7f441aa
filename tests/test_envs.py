"""The gymnasium and dm_env environments pass their own frameworks' checkers, and mean it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dm_env import test_utils

from concic.envs.dm_env_env import DmPathTrackingEnv

# a short, cheap episode: the kinematic plant on the shipped circle, 2 s at 100 Hz
QUICK = ("plant=kinematic", "simulation.duration_s=2.0")


def test_gymnasium_check_env_passes_and_the_id_is_registered():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import concic.envs

    env = gymnasium.make(concic.envs.ENV_ID, scenario="circle", overrides=QUICK)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)


def test_episode_ends_truncated_at_the_duration_and_lqr_beats_a_random_policy():
    from concic.envs.gym_env import PathTrackingEnv

    env = PathTrackingEnv("circle", QUICK)
    returns = {}
    for name in ("lqr", "random"):
        env.reset(seed=0)
        rng = np.random.default_rng(1)
        total, steps = 0.0, 0
        while True:
            action = (
                env.policy_action() if name == "lqr" else rng.uniform(-1, 1, env.action_space.shape)
            )
            _, reward, terminated, truncated, _ = env.step(action)
            total += reward
            steps += 1
            if terminated or truncated:
                break
        returns[name] = (total, steps, truncated)
    # 2 s at 0.01 s: 200 control steps, ended by the duration for the LQR
    assert returns["lqr"][1:] == (200, True)
    # the LQR starts 0.1 m off and converges: its return is near -sum(0.1^2 e^-..) > random's
    assert returns["lqr"][0] > returns["random"][0]
    assert returns["lqr"][0] > -200 * 0.1**2  # never worse than staying 0.1 m off


def test_the_lqr_action_reproduces_the_scenario_run():
    """Driving the env with the controller's own action is the runner's run of the scenario."""
    from concic.envs.gym_env import PathTrackingEnv
    from concic.run.runner import run_scenario
    from concic.run.scenario import load_scenario

    env = PathTrackingEnv("circle", QUICK)
    env.reset(seed=0)
    offsets = []
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(env.policy_action())
        offsets.append(obs[0])
        done = terminated or truncated
    scenario = env.task.scenario
    from concic.core.resources import scenarios_dir

    ref = run_scenario(load_scenario(scenarios_dir() / "circle.toml", QUICK), record=False)
    assert ref.status == "completed"
    n = ref.steps_per_control
    # the observation's offset at each control instant equals the run's (no sensor noise here)
    assert scenario.disturbances.offset_noise_std_m == 0.0
    np.testing.assert_allclose(offsets, ref.offset_m[n::n], atol=1e-12)


def test_leaving_the_path_terminates_with_the_offset_beyond_the_limit():
    from concic.envs.gym_env import PathTrackingEnv

    env = PathTrackingEnv("circle", QUICK, max_offset_m=0.3)
    env.reset(seed=0)
    for _ in range(200):
        # full right lock on every steered axle
        obs, reward, terminated, truncated, info = env.step(-np.ones(env.action_space.shape))
        if terminated or truncated:
            break
    assert terminated and not truncated and info["stop_reason"] == "max_offset"
    assert abs(obs[0]) > 0.3
    # the reward is minus the weighted squares of what was observed (no noise)
    w = env.task.weights
    n_steered = env.action_space.shape[0]
    expected = -(w.offset * obs[0] ** 2 + w.heading * obs[1] ** 2 + w.steer * n_steered)
    assert reward == pytest.approx(expected, rel=1e-9)


def test_seeding_repeats_the_noisy_episode_and_another_seed_differs():
    from concic.envs.gym_env import PathTrackingEnv

    noisy = (*QUICK, "disturbances.offset_noise_std_m=0.01")
    env = PathTrackingEnv("circle", noisy)

    def episode(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(20):
            out.append(env.step(np.zeros(env.action_space.shape))[0])
        return np.array(out)

    a, b, c = episode(5), episode(5), episode(6)
    assert np.array_equal(a, b)
    assert not np.allclose(a[:, 0], c[:, 0])


class DmEnvTest(test_utils.EnvironmentTestMixin):
    """dm_env's own conformance tests (reset, step, specs, auto-reset after LAST)."""

    def make_object_under_test(self):
        return DmPathTrackingEnv("circle", ("plant=kinematic", "simulation.duration_s=0.3"))


# the mixin is an absltest-style class: run it under pytest through unittest
import unittest  # noqa: E402


class TestDmEnvConformance(DmEnvTest, unittest.TestCase):
    pass


def test_dm_env_discount_is_zero_only_on_termination():
    env = DmPathTrackingEnv("circle", ("plant=kinematic", "simulation.duration_s=0.2"))
    ts = env.reset()
    assert ts.first()
    while not ts.last():
        ts = env.step(np.zeros(env.action_spec().shape))
    assert ts.discount == 1.0  # truncated by the duration
    env = DmPathTrackingEnv("circle", QUICK, max_offset_m=0.2)
    ts = env.reset()
    while not ts.last():
        ts = env.step(-np.ones(env.action_spec().shape))
    assert ts.discount == 0.0
    assert math.isfinite(ts.reward) and ts.reward < 0
