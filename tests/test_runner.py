"""The runner against closed forms: a kinematic stand-in plant, steady states of the
disturbances, the measurement model, speed regulation, failure handling, determinism."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _standin import KinematicStandIn
from scipy.linalg import expm

from concic.io.recording import read_series
from concic.run.metrics import settling_time_s
from concic.run.runner import run_scenario
from concic.run.scenario import scenario_from_mapping
from concic.vehicles import PRESETS


def make(**sections) -> object:
    """A scenario from BASE-like sections (dicts replace whole sections)."""
    data = {
        "name": "runner_case",
        "plant": "nonlinear2",
        "vehicle": {"preset": "tricycle"},
        "path": {"shape": "line", "length_m": 100.0},
        "speed": {"speed_mps": 1.0},
        "controller": {"name": "proportional"},
        "simulation": {"duration_s": 4.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
    }
    data.update(sections)
    return scenario_from_mapping(data, "test_runner")


def prop(k_d: float, k_th: float) -> dict:
    return {"name": "proportional", "params": {"k_offset_rad_per_m": k_d, "k_heading": k_th}}


def standin(scenario) -> KinematicStandIn:
    return KinematicStandIn(scenario.vehicle, scenario.simulation.physics_dt_s)


def test_small_errors_follow_the_linearised_closed_loop() -> None:
    """Proportional steering on the kinematic bicycle, CG reference, straight path:
    e_d' = V e_th + (V b / L) delta, e_th' = V delta / L, delta = -(k_d e_d + k_th e_th)."""
    k_d, k_th, speed = 0.8, 0.9, 1.0
    scenario = make(
        initial={"offset_m": 0.05, "heading_error_rad": 0.02},
        controller=prop(k_d, k_th),
        simulation={"duration_s": 6.0, "physics_dt_s": 0.001, "control_dt_s": 0.001},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    v = scenario.vehicle
    length, b = v.wheelbase_m, v.cg_to_rear_m
    a_open = np.array([[0.0, speed], [0.0, 0.0]])
    b_in = np.array([[speed * b / length], [speed / length]])
    a_cl = a_open - b_in @ np.array([[k_d, k_th]])
    x0 = np.array([0.05, 0.02])
    for t in (0.5, 1.0, 2.0, 4.0, 6.0):
        expected = expm(a_cl * t) @ x0
        i = round(t / 0.001)
        assert result.time_s[i] == pytest.approx(t)
        assert result.offset_m[i] == pytest.approx(expected[0], abs=1e-3 * 0.05 + 2e-4)
        assert result.heading_error_rad[i] == pytest.approx(expected[1], abs=5e-4)


def test_steering_offset_leaves_the_closed_form_offset() -> None:
    """A misaligned front steer delta_0 settles where k_d e_d = delta_0 (e_th = 0).

    Exact at steady state: driving straight needs zero net steer, so the command is
    -delta_0 = -(k_d e_d + k_th 0). The loop's poles (s^2 + V (b k_d + k_th)/L s + V^2 k_d / L)
    have real part -1.0 1/s, so after 25 s the transient is below 1e-10 of the offset."""
    k_d, delta_0 = 1.0, 0.02
    scenario = make(
        controller=prop(k_d, 1.2),
        disturbances={"steer_offset_rad": delta_0},
        simulation={"duration_s": 25.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    assert result.offset_m[-1] == pytest.approx(delta_0 / k_d, rel=1e-6)
    assert abs(result.heading_error_rad[-1]) < 1e-6 * delta_0
    # the steering the plant saw is the command plus the offset: zero net at steady state
    assert abs(result.signal("front_steer_rad")[-1]) < 1e-4


def test_biased_offset_measurement_moves_the_vehicle_by_minus_the_bias() -> None:
    """The loop settles where the measured offset, true + bias, is zero: exactly -bias
    (same loop and settling as the steering-offset case)."""
    bias = 0.05
    scenario = make(
        disturbances={"offset_bias_m": bias},
        controller=prop(1.0, 1.2),
        simulation={"duration_s": 25.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    assert result.offset_m[-1] == pytest.approx(-bias, rel=1e-6)
    assert result.measured_offset_m[-1] == pytest.approx(0.0, abs=1e-6 * bias)


def test_measurement_delay_is_whole_control_steps_of_the_true_errors() -> None:
    steps = 7
    scenario = make(
        initial={"offset_m": 0.2},
        disturbances={"measurement_delay_s": steps * 0.01},
        simulation={"duration_s": 3.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    n_sub = 10
    true_at_control = result.offset_m[::n_sub][: len(result.measured_offset_m)]
    measured = result.measured_offset_m
    np.testing.assert_allclose(measured[steps:], true_at_control[:-steps], atol=1e-9)
    np.testing.assert_allclose(measured[:steps], true_at_control[0], atol=1e-9)


def test_sensor_noise_has_the_asked_statistics() -> None:
    sigma, bias = 0.01, 0.003
    scenario = make(
        disturbances={"offset_noise_std_m": sigma, "offset_bias_m": bias},
        simulation={"duration_s": 20.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
        seed=11,
    )
    result = run_scenario(scenario, plant=standin(scenario))
    true = result.offset_m[::10][: len(result.measured_offset_m)]
    noise = result.measured_offset_m - true
    n = len(noise)
    assert n == 2000
    # sample mean and std within 4 standard errors of the asked values
    assert abs(noise.mean() - bias) < 4 * sigma / math.sqrt(n)
    assert abs(noise.std() - sigma) < 4 * sigma / math.sqrt(2 * n)


def test_same_scenario_and_seed_give_identical_numbers() -> None:
    noisy = {"offset_noise_std_m": 0.005, "heading_noise_std_rad": 0.002}
    runs = [
        run_scenario(
            make(
                plant="nonlinear3",
                initial={"offset_m": 0.2, "heading_error_deg": 10.0},
                disturbances=noisy,
                seed=seed,
                simulation={"duration_s": 2.0},
            )
        )
        for seed in (5, 5, 6)
    ]
    a, b, c = runs
    assert np.array_equal(a.signals, b.signals)
    assert np.array_equal(a.offset_m, b.offset_m)
    assert np.array_equal(a.measured_offset_m, b.measured_offset_m)
    assert not np.array_equal(a.measured_offset_m, c.measured_offset_m)
    assert not np.array_equal(a.signals, c.signals)  # the noise reaches the vehicle


def test_lateral_pulse_pushes_left_and_nothing_moves_before_it() -> None:
    """Open loop (zero gains) on the dynamic bicycle: a +F pulse (to the left) at t = 1 s."""
    scenario = make(
        controller=prop(0.0, 0.0),
        disturbances={"pulses": [{"start_s": 1.0, "duration_s": 0.2, "force_n": 200.0}]},
        simulation={"duration_s": 2.0},
    )
    result = run_scenario(scenario)
    before = result.time_s < 1.0
    assert np.max(np.abs(result.offset_m[before])) < 1e-12
    during = (result.time_s > 1.0) & (result.time_s <= 1.2)
    lateral = result.signal("lateral_speed_mps")
    assert np.all(lateral[during] > 0.0)
    # in the first physics step of the pulse the tyres only start to build up force: from
    # rest, V_w' = F / M - V_w / tau with tau = M V / sum C = 14 ms (the yaw coupling enters
    # at second order in dt), so over the step dt the mean V_w' is (F / M) (1 - e^-x) / x,
    # x = dt / tau = 0.07: 3.4 % below F / M (measured within 1.2e-4 of it)
    v = scenario.vehicle
    i0 = int(np.searchsorted(result.time_s, 1.0 - 1e-9))
    assert result.time_s[i0] == pytest.approx(1.0)
    dt = result.time_s[i0 + 1] - result.time_s[i0]
    accel0 = (lateral[i0 + 1] - lateral[i0]) / dt
    sum_c = v.cornering_stiffness_front_n_per_rad + v.cornering_stiffness_rear_n_per_rad
    x = dt * sum_c / (v.mass_kg * scenario.speed.speed_mps)
    expected = 200.0 / v.mass_kg * (1.0 - math.exp(-x)) / x
    assert accel0 == pytest.approx(expected, rel=2e-3)
    assert result.offset_m[-1] > 0.0


def test_curvature_speed_regulation_holds_the_lateral_acceleration() -> None:
    """On a 3 m arc, v -> sqrt(a_lat R) and the measured lateral acceleration -> a_lat."""
    a_lat, radius = 0.5, 3.0
    scenario = make(
        plant="nonlinear2",
        vehicle={"preset": "concic3"},
        path={
            "shape": "composite",
            "segments": [
                {"type": "line", "length_m": 4.0},
                {"type": "arc", "radius_m": radius, "turn_deg": 300.0},
            ],
        },
        speed={
            "mode": "curvature",
            "max_speed_mps": 1.8,
            "min_speed_mps": 0.3,
            "max_lateral_accel_mps2": a_lat,
            "max_accel_mps2": 0.5,
            "max_decel_mps2": 0.5,
            "preview_m": 2.0,
        },
        controller={"name": "nonlinear"},
        simulation={"duration_s": 18.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
    )
    result = run_scenario(scenario)
    assert result.status == "completed", result.reason
    ref = result.speed_ref_mps
    # never changes faster than the acceleration bounds allow
    assert np.max(np.abs(np.diff(ref))) <= 0.5 * 0.01 + 1e-12
    assert ref[0] == pytest.approx(1.8)
    on_arc = result.s_m > 4.0 + 6.0  # well into the arc
    expected_v = math.sqrt(a_lat * radius)
    assert ref[-1] == pytest.approx(expected_v, rel=1e-6)
    v = result.signal("forward_speed_mps")[on_arc]
    assert np.median(v) == pytest.approx(expected_v, rel=0.03)
    a_y = result.signal("lateral_accel_mps2")[on_arc]
    assert np.median(a_y) == pytest.approx(a_lat, rel=0.06)


def test_interrupted_run_leaves_recording_and_summary(tmp_path: Path) -> None:
    scenario = make(initial={"offset_m": 0.1}, simulation={"duration_s": 5.0})

    def stop(t: float) -> None:
        if t >= 1.0:
            raise KeyboardInterrupt

    result = run_scenario(scenario, out_dir=tmp_path, figures=False, on_control_step=stop)
    assert result.status == "interrupted"
    assert result.end_time_s == pytest.approx(1.0, abs=0.011)
    assert "t = 1.0" in result.reason
    summary = json.loads((result.run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert summary["end_time_s"] == pytest.approx(result.end_time_s)
    series = read_series(result.run_dir / "run.rrd")
    t, offset = series["errors/offset_m"]
    assert t[-1] == pytest.approx(result.end_time_s)
    np.testing.assert_array_equal(offset, result.offset_m)


@pytest.mark.parametrize(
    ("controller", "words", "status"),
    [
        # issue 10: an exception is a bug, not vehicle instability: status error
        ("_standin:FailingController", "RuntimeError", "error"),
        ("_standin:NanController", "", "diverged"),
    ],
)
def test_failing_run_is_marked_with_its_status_and_time(
    tmp_path: Path, controller: str, words: str, status: str
) -> None:
    scenario = make(controller={"name": controller}, simulation={"duration_s": 5.0})
    result = run_scenario(scenario, out_dir=tmp_path, figures=True)
    assert result.status == status
    assert words in result.reason
    assert result.end_time_s == pytest.approx(1.0, abs=0.011)
    assert np.all(np.isfinite(result.signals))
    summary = json.loads((result.run_dir / "summary.json").read_text())
    assert summary["status"] == status and summary["reason"] == result.reason
    series = read_series(result.run_dir / "run.rrd")
    assert series["body/pose/x_m"][0][-1] == pytest.approx(result.end_time_s)
    # the vehicle drove straight at 1 m/s until it failed
    assert series["body/pose/x_m"][1][-1] == pytest.approx(result.end_time_s, rel=0.02)


def test_python_api_returns_arrays_and_writes_nothing(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    scenario = make(initial={"offset_m": 0.1}, simulation={"duration_s": 1.0})
    result = run_scenario(scenario)
    assert list(tmp_path.iterdir()) == []
    assert result.run_dir is None
    n = len(result.time_s)
    assert n == 1001
    assert result.signals.shape == (n, len(result.signal_names))
    for arr in (result.offset_m, result.heading_error_rad, result.front_steer_cmd_rad):
        assert arr.shape == (n,)
    np.testing.assert_allclose(np.diff(result.control_time_s), 0.01)
    assert result.summary["status"] == "completed"


def test_effort_and_settling_metrics_against_closed_forms() -> None:
    """Constant steer (offset only, zero gains) gives int delta^2 = delta_0^2 T exactly."""
    delta_0, duration = 0.03, 3.0
    scenario = make(
        controller=prop(0.0, 0.0),
        disturbances={"steer_offset_rad": delta_0},
        simulation={"duration_s": duration},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    # the stand-in's steer is 0 at t = 0 and delta_0 from the first step on: the trapezoid
    # over the physics rows gives delta_0^2 (T - dt / 2)
    dt = scenario.simulation.physics_dt_s
    expected = delta_0**2 * (duration - 0.5 * dt)
    assert result.summary["integral_steer_sq_rad2s"] == pytest.approx(expected, rel=1e-9)
    # the stand-in drives a circle of radius R_rear = L / tan(delta_0) (rear-axle centre)
    v = PRESETS["tricycle"]
    yaw_rate = result.signal("yaw_rate_radps")[-1]
    assert yaw_rate == pytest.approx(math.tan(delta_0) / v.wheelbase_m, rel=1e-9)

    t = np.linspace(0.0, 5.0, 5001)
    e = 0.2 * np.exp(-t)
    assert settling_time_s(t, e, 0.02) == pytest.approx(math.log(10.0), abs=1e-3)
    assert settling_time_s(t, 0.2 * np.ones_like(t), 0.02) is None


def test_leaving_the_path_stops_the_run_at_the_closed_form_time() -> None:
    """Zero gains, heading error th_0 on a straight line: e_d = V t sin th_0 exactly."""
    heading, limit = 0.1, 0.05
    scenario = make(
        initial={"heading_error_rad": heading},
        controller=prop(0.0, 0.0),
        simulation={"duration_s": 5.0, "max_offset_m": limit},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    assert result.status == "left_path"
    crossing = limit / (1.0 * math.sin(heading))
    # the run stops at the first control instant past the crossing
    assert crossing <= result.end_time_s < crossing + 0.01 + 1e-9
    np.testing.assert_allclose(result.offset_m, result.time_s * math.sin(heading), atol=1e-9)
    assert "max_offset_m" in result.reason


def test_steady_side_wind_is_balanced_by_the_tyres() -> None:
    """A steady side force F acting `arm` ahead of the CG, straight path, closed loop: once
    settled the axle forces balance it, F_f cos(delta) + F_r + F = 0 and
    a F_f cos(delta) - b F_r + arm F = 0 (no yaw acceleration)."""
    force, arm = 80.0, 0.2
    scenario = make(
        plant="nonlinear2",
        vehicle={"preset": "concic3"},
        controller=prop(1.0, 1.2),
        disturbances={"side_wind_n": force, "side_wind_arm_m": arm},
        simulation={"duration_s": 20.0},
    )
    result = run_scenario(scenario)
    v = scenario.vehicle
    f_f = result.signal("lateral_force_n/front")[-1]
    f_r = result.signal("lateral_force_n/rear")[-1]
    c = math.cos(result.signal("front_steer_rad")[-1])
    assert abs(result.signal("yaw_rate_radps")[-1]) < 1e-5
    assert f_f * c + f_r + force == pytest.approx(0.0, abs=0.01 * force)
    assert v.cg_to_front_m * f_f * c - v.cg_to_rear_m * f_r + arm * force == pytest.approx(
        0.0, abs=0.01 * force * v.wheelbase_m
    )
    # and the wind pushed the vehicle to the left of the path before the loop caught it
    assert np.max(result.offset_m) > 0.0


def test_speed_profile_along_distance_follows_its_closed_form() -> None:
    """v(s) = 0.5 + 0.1 s (m/s) on the stand-in (speed held exactly): ds/dt = v(s) gives
    s(t) = 5 (exp(0.1 t) - 1).

    The command is sampled at the control instants and held for dt_c = 10 ms, so the
    vehicle runs at v(s(t_k)) >= v(s(t)) - 0.1 v dt_c and never ahead of the profile.
    The shortfall e = s_exact - s then obeys e' <= 0.1 e + 0.1 dt_c v(t), with
    v(t) = 0.5 exp(0.1 t): e(t) <= 0.05 dt_c t exp(0.1 t), relative to s(t)
    1e-2 dt_c t exp(0.1 t) / (exp(0.1 t) - 1) (1.1e-3 at 2 s, 1.5e-3 at 8 s)."""
    control_dt = 0.01
    scenario = make(
        speed={"mode": "profile", "along": "distance", "points": [[0.0, 0.5], [10.0, 1.5]]},
        simulation={"duration_s": 8.0, "physics_dt_s": 0.001, "control_dt_s": control_dt},
    )
    result = run_scenario(scenario, plant=standin(scenario))
    for t in (2.0, 5.0, 8.0):
        i = round(t / 0.001)
        growth = math.exp(0.1 * t)
        exact = 5.0 * (growth - 1.0)
        shortfall = 1e-2 * control_dt * t * growth / (growth - 1.0)
        assert exact * (1.0 - shortfall) <= result.s_m[i] <= exact * (1.0 + 1e-9)
    np.testing.assert_allclose(
        result.speed_ref_mps, 0.5 + 0.1 * result.s_m[::10][: len(result.speed_ref_mps)], atol=1e-9
    )


def test_a_dropped_result_frees_its_buffers_without_the_cycle_collector() -> None:
    # a reference cycle (run -> flush -> loop -> run) kept every run's ~10 MB of buffers
    # until the cyclic GC ran, so the next run faulted in fresh pages instead of reusing them
    import gc
    import weakref

    scenario = make(initial={"offset_m": 0.1}, simulation={"duration_s": 0.5})
    gc.collect()
    gc.disable()
    try:
        result = run_scenario(scenario)
        buffer = result.signals if result.signals.base is None else result.signals.base
        alive = weakref.ref(buffer)
        del result, buffer
        assert alive() is None
    finally:
        gc.enable()
