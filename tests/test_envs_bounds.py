"""The environments' observation bounds are finite, hold through whole episodes, and say so
when a physical value passes one."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from _scenarios import spinning_car
from scipy import signal

from concic.envs.bounds import SPEED_LOOP_PEAK
from concic.envs.gym_env import PathTrackingEnv

# (scenario, overrides, env options): every steering layout the env offers, three plants,
# a noisy and biased sensor, an agent-commanded speed, a car at 15 m/s
CASES = {
    "concic3 double steer, kinematic, agent speed": (
        "circle",
        ("plant=kinematic", "simulation.duration_s=6.0"),
        {"speed_command": True, "max_offset_m": 0.5},
    ),
    "tricycle, nonlinear3, noisy biased sensor": (
        "fig7_7_nonlinear",
        (
            "simulation.duration_s=4.0",
            "disturbances.offset_noise_std_m=0.01",
            "disturbances.offset_bias_m=0.02",
            "disturbances.heading_noise_std_rad=0.01",
        ),
        {"max_offset_m": 0.4},
    ),
    "car_us, nonlinear3, 15 m/s lane change": (
        "double_lane_change",
        (
            "plant=nonlinear3",
            "vehicle.preset=car_us",
            "speed.speed_mps=15",
            "path.width_m=3.5",
            "path.change_length_m=30",
            "path.hold_m=20",
            "path.lead_in_m=10",
            "path.lead_out_m=30",
            "simulation.duration_s=4.0",
        ),
        {"max_offset_m": 1.0},
    ),
    "concic3 on MuJoCo, agent speed": (
        "circle",
        ("simulation.duration_s=3.0",),
        {"speed_command": True, "max_offset_m": 0.5},
    ),
}


def _policies(env: PathTrackingEnv, seed: int):
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    yield "lqr", env.policy_action
    yield "random", lambda: rng.uniform(-1.0, 1.0, shape)
    # full lock and full speed, switching every 0.5 s: the extremes the bounds are argued from
    k = [0]

    def bang() -> np.ndarray:
        k[0] += 1
        return np.full(shape, 1.0 if (k[0] // 50) % 2 == 0 else -1.0)

    yield "bang-bang", bang


@pytest.mark.parametrize("case", list(CASES))
def test_observations_stay_inside_the_space_up_to_termination(case: str) -> None:
    scenario, overrides, options = CASES[case]
    env = PathTrackingEnv(scenario, overrides, **options)
    low, high = env.observation_space.low, env.observation_space.high
    assert np.all(np.isfinite(low)) and np.all(np.isfinite(high))
    ends = set()
    for name, policy in _policies(env, seed=3):
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs) and "clipped" not in info
        while True:
            obs, _, terminated, truncated, info = env.step(policy())
            # contains() alone would also pass a clipped value: nothing may need clipping here
            assert "clipped" not in info, (case, name, info)
            assert "diverged" not in info, (case, name, info)
            assert env.observation_space.contains(obs), (case, name, obs, high)
            if terminated or truncated:
                ends.add(info["stop_reason"])
                break
    # the random and bang-bang policies leave the path: the terminal observation, already
    # past max_offset_m, is inside the space too
    assert "max_offset" in ends


def test_the_speed_overshoots_the_top_speed_but_not_its_bound() -> None:
    """The bounds are not vacuous: a bang-bang agent drives the speed past the vehicle's top
    speed (the PI loop overshoots) yet stays under the bound, and the terminal offset passes
    max_offset_m but stays under its bound."""
    env = PathTrackingEnv(
        "circle",
        ("plant=kinematic", "simulation.duration_s=10.0", "initial.speed_mps=0.0"),
        speed_command=True,
        max_offset_m=50.0,
    )
    v_top = env.task.vehicle.max_speed_mps
    env.reset(seed=0)
    speeds = []
    for k in range(1000):
        # full speed for 4 s, stop for 4 s, full again: the largest reference steps
        a = np.zeros(env.action_space.shape)
        a[-1] = 1.0 if (k // 400) % 2 == 0 else -1.0
        obs, *_ = env.step(a)
        speeds.append(obs[2])
    peak, dip = max(speeds), min(speeds)
    assert peak > 1.02 * v_top  # overshoot: a bound at max_speed_mps would be wrong
    assert peak <= SPEED_LOOP_PEAK * v_top
    assert dip < 0.0  # the stop undershoots into reverse
    assert dip >= -(SPEED_LOOP_PEAK - 1.0) * v_top


def test_the_speed_bound_is_the_l1_norm_of_the_speed_loops_impulse_response() -> None:
    """SPEED_LOOP_PEAK against scipy: with both poles at -w, T(s) = (2ws + w^2)/(s + w)^2; a
    reference in [0, v] = v/2 + [-v/2, v/2] gives V_u <= v/2 (T(0) + ||h||_1)."""
    w = 4.0
    t = np.linspace(0.0, 20.0 / w, 200_001)
    _, h = signal.impulse(([2 * w, w**2], [1.0, 2 * w, w**2]), T=t)
    l1 = np.trapezoid(np.abs(h), t)
    assert SPEED_LOOP_PEAK == pytest.approx(0.5 * (1.0 + l1), rel=1e-6)


def test_a_spinning_car_is_clipped_and_reported_not_hidden() -> None:
    """An oversteering car above its critical speed (car_os: sqrt(-1/K) = 50.4 m/s) on the
    linear model slides sideways faster than any no-slip bound: the value is clipped to the
    bound and the raw one reported in info."""
    env = PathTrackingEnv(
        "circle",
        spinning_car(10.0),
        max_offset_m=5000.0,
    )
    v = env.task.vehicle
    stability = v.stability_factor_s2_per_m2
    assert stability < 0 and math.sqrt(-1.0 / stability) < 58.0
    env.reset(seed=0)
    name = "lateral_speed_mps"
    j = env.task.observation_names.index(name)
    for _ in range(1000):
        obs, _, terminated, truncated, info = env.step(np.full(env.action_space.shape, 0.01))
        assert env.observation_space.contains(obs)
        if "clipped" in info:
            break
        assert not (terminated or truncated)
    raw = info["clipped"][name]
    assert abs(raw) > env.observation_space.high[j]
    assert obs[j] == math.copysign(env.observation_space.high[j], raw)


def test_check_env_passes_on_a_straight_path_too() -> None:
    """A straight path's curvature is 0 throughout: its bound must still give the box a
    width (gymnasium warns on a degenerate one)."""
    from gymnasium.utils.env_checker import check_env

    env = PathTrackingEnv("straight_lateral_pulse", ("plant=kinematic", "simulation.duration_s=1"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    assert np.all(env.observation_space.high > env.observation_space.low)


def test_check_env_passes_with_warnings_as_errors() -> None:
    from gymnasium.utils.env_checker import check_env

    env = PathTrackingEnv("circle", ("plant=kinematic", "simulation.duration_s=1.0"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_the_dm_env_observation_spec_is_bounded_like_the_gymnasium_space() -> None:
    from concic.envs.dm_env_env import DmPathTrackingEnv

    overrides = ("plant=kinematic", "simulation.duration_s=1.0")
    spec = DmPathTrackingEnv("circle", overrides).observation_spec()
    space = PathTrackingEnv("circle", overrides).observation_space
    np.testing.assert_array_equal(spec.minimum, space.low)
    np.testing.assert_array_equal(spec.maximum, space.high)


def test_an_initial_offset_outside_the_episode_limit_is_refused_in_one_line() -> None:
    from concic.core.errors import InputError

    with pytest.raises(InputError, match=r"initial\.offset_m: must be inside"):
        PathTrackingEnv("circle", ("plant=kinematic",), max_offset_m=0.05)


def test_a_non_finite_action_is_refused_by_name_not_taken_for_divergence() -> None:
    from concic.core.errors import InputError

    env = PathTrackingEnv("circle", ("plant=kinematic", "simulation.duration_s=1.0"))
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"action: value: must be finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    obs, *_ = env.step(np.array([0.0, 0.0], dtype=np.float32))  # the episode goes on
    assert np.all(np.isfinite(obs))
