"""Every controller on every vehicle with its defaults (issue 10): the reproducers of the
crashes and of the gains sized for CONCIC III only, each checked against physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from concic.controllers import resolve_controller
from concic.controllers.base import loop_damping
from concic.controllers.pure_pursuit import PurePursuitController
from concic.paths import make_path
from concic.run.runner import run_scenario
from concic.run.scenario import scenario_from_mapping
from concic.vehicles import PRESETS


def _scenario(vehicle: str, controller: str, path: dict, speed: float, duration: float, **extra):
    data = {
        "name": "robust",
        "plant": extra.pop("plant", "nonlinear3"),
        "vehicle": {"preset": vehicle, "overrides": extra.pop("overrides", {})},
        "path": path,
        "speed": {"speed_mps": speed},
        "initial": {"offset_m": extra.pop("offset_m", 0.0)},
        "controller": {"name": controller, "params": extra.pop("params", {})},
        "simulation": {"duration_s": duration},
    }
    return scenario_from_mapping(data, "test")


def test_projection_hint_beyond_an_open_paths_ends():
    """A hint behind the start (a car's rear axle at t = 0, s - b < -1.5 m) or past the end
    (a preview point) used to leave the search window empty. The nearest point of an open
    straight line is the foot of the perpendicular, clamped to the line."""
    line = make_path({"shape": "line", "length_m": 10.0}, "t")
    assert line.project(0.3, 0.2, s_hint=-6.0) == pytest.approx(0.3, abs=1e-9)
    assert line.project(-2.0, 0.2, s_hint=-6.0) == pytest.approx(0.0, abs=1e-12)
    assert line.project(9.7, -0.1, s_hint=25.0) == pytest.approx(9.7, abs=1e-9)
    assert line.project(12.0, 0.0, s_hint=25.0) == pytest.approx(10.0, abs=1e-12)


@pytest.mark.parametrize("vehicle", ["car_us", "car_os"])
def test_pure_pursuit_on_a_car_from_the_start_of_an_open_path(vehicle):
    lane = {"shape": "lane_change", "width_m": 1.0, "change_length_m": 20.0, "lead_in_m": 2.0}
    result = run_scenario(
        _scenario(vehicle, "pure_pursuit", lane, 10.0, 1.0), record=False, figures=False
    )
    assert result.status == "completed"


def test_preview_reaches_past_the_end_of_an_open_path():
    """V T = 20 m/s x 0.3 s = 6 m of preview on a 12 m line: the last seconds look past it."""
    line = {"shape": "line", "length_m": 12.0}
    result = run_scenario(
        _scenario("car_us", "preview", line, 20.0, 0.6), record=False, figures=False
    )
    assert result.status in ("completed", "left_path")
    assert result.end_time_s > 0.55  # it drove to the end of the line, not crashed at t = 0


def test_default_lookahead_is_the_wheelbase_for_concic3_and_grows_with_a_cars_speed():
    ctrl = PurePursuitController()
    line = make_path({"shape": "line", "length_m": 10.0}, "t")
    v3 = PRESETS["concic3"]
    ctrl.reset(v3, line)
    for speed in (0.2, 1.0, 2.0):
        assert ctrl.lookahead_m(speed) == pytest.approx(v3.wheelbase_m, rel=1e-12)
    car = PRESETS["car_us"]
    ctrl.reset(car, line)
    for speed in (10.0, 20.0, 30.0):
        # omega_n = sqrt(2) V / l_d of the linearised loop stays below 1 / T
        assert math.sqrt(2.0) * speed / ctrl.lookahead_m(speed) <= 1.0 / _response_s(car, speed) * (
            1 + 1e-9
        )


def _response_s(v, speed: float) -> float:
    """Steering lag + the slowest 2-DOF time constant, from numpy's eigenvalues."""
    from concic.dynamics.linear import linear2

    a2, _ = linear2(v, speed)
    return v.steer_lag_s - 1.0 / np.max(np.linalg.eigvals(a2).real)


def test_lqr_schedule_spans_the_scenarios_speeds_not_the_vehicles():
    """Raising the vehicle's max_speed_mps must not change a 1 m/s run: the schedule's grid
    is from the scenario's speeds (issue 10: 21 mm RMS at 2 m/s max became 69 mm at 100)."""
    circle = {"shape": "circle", "radius_m": 3.0}
    runs = [
        run_scenario(
            _scenario(
                "concic3",
                "lqr",
                circle,
                1.0,
                6.0,
                offset_m=0.1,
                overrides={"max_speed_mps": top},
            ),
            record=False,
            figures=False,
        )
        for top in (2.0, 40.0, 100.0)
    ]
    for other in runs[1:]:
        np.testing.assert_allclose(other.offset_m, runs[0].offset_m, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["proportional", "nonlinear"])
@pytest.mark.parametrize("vehicle", ["car_us", "car_os"])
def test_guarded_default_gains_keep_the_damping_on_a_car_at_speed(name, vehicle):
    """With the thesis's default gains a car at 20 m/s left the path; guarded, each design
    speed's linearised loop (2-DOF model + steering lag, assembled here with python-control)
    is stable and, up to the car's nominal speed, keeps at least 0.8 of min(0.35, its
    kinematic damping); and a run converges."""
    import control

    from concic.dynamics.linear import linear2

    car = PRESETS[vehicle]
    line = make_path({"shape": "line", "length_m": 100.0}, "t")
    ctrl = resolve_controller(name, {})
    ctrl.reset(car, line)
    speeds, scales = ctrl.guard
    assert np.any(scales < 1.0)
    a = car.cg_to_front_m
    for speed, (s_d, s_t) in zip(speeds, scales, strict=True):
        if name == "proportional":
            p = ctrl.params
            gain = np.array([s_d * p.k_offset_rad_per_m, 0.0, 0.0, s_t * p.k_heading])
            kin = np.array([p.k_offset_rad_per_m, 0.0, 0.0, p.k_heading])
        else:
            p = ctrl.params
            gain = p.g * np.array([s_d * p.k_2, 0.0, -s_t * p.k_1 * a / speed, s_t * p.k_1])
            kin = p.g * np.array([p.k_2, 0.0, -p.k_1 * a / speed, p.k_1])
        a2, b2 = linear2(car, speed)
        tau = car.steer_lag_s
        plant = np.zeros((5, 5))  # [e_d, V_w, Omega, e_theta, delta]
        plant[0, 1], plant[0, 3], plant[3, 2] = 1.0, speed, 1.0
        plant[1:3, 1:3], plant[1:3, 4], plant[4, 4] = a2, b2[:, 0], -1.0 / tau
        sys = control.ss(plant, np.eye(5)[:, [4]] / tau, np.eye(5), 0)
        closed = control.feedback(sys, np.append(gain, 0.0).reshape(1, 5), sign=-1)
        _, zeta, poles = control.damp(closed, doprint=False)
        assert np.max(poles.real) < 0.0  # stable at every design speed
        if speed <= car.nominal_speed_mps:  # past it an oversteering car may not get there
            target = min(0.35, loop_damping(car, speed, kin, True))
            assert np.min(zeta) >= 0.8 * target - 1e-9
    lane = {
        "shape": "lane_change",
        "width_m": 1.0,
        "change_length_m": 60.0,
        "lead_in_m": 2.0,
        "lead_out_m": 200.0,
    }
    result = run_scenario(
        _scenario(vehicle, name, lane, 20.0, 12.0, offset_m=0.27), record=False, figures=False
    )
    assert result.status == "completed"
    offset = np.abs(result.offset_m)
    # a slow loop now, but a stable one: it stays within the lane change's width of the path
    # and the offset shrinks once the path runs straight (from 62 m, t = 3.1 s)
    assert np.max(offset) < 1.0
    straight = result.time_s > 3.1
    assert np.mean(offset[straight][-1000:]) < 0.5 * np.max(offset[straight][:1000])


def test_guard_leaves_concic3_and_the_thesis_gains_alone():
    line = make_path({"shape": "line", "length_m": 10.0}, "t")
    for vehicle in ("concic3", "tricycle"):
        for name in ("proportional", "nonlinear"):
            ctrl = resolve_controller(name, {})
            ctrl.reset(PRESETS[vehicle], line)
            assert np.all(ctrl.guard[1] == 1.0)
    hunting = resolve_controller("nonlinear", {"g": 2.0})
    hunting.reset(PRESETS["car_us"], line)
    assert hunting.guard is None  # a gain the user set is used as given
