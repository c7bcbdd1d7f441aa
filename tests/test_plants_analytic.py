"""Analytical plants behind the Plant protocol: every kind but mujoco.

Construction, reset/step, signal buffers, divergence, determinism, and the
physics each plant must share (steady turn gain, roll sign, speed loop,
tractive acceleration) against closed forms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from concic.core.errors import InputError, SimulationError
from concic.core.types import (
    Plant,
    Pose2D,
    SteerCommand,
    WheelSpeedCommand,
    signal_names,
    state_to_row,
)
from concic.core.units import GRAVITY_MPS2
from concic.dynamics import linear as lin
from concic.plants import PLANT_KINDS, make_plant
from concic.vehicles import PRESETS

KINDS = tuple(k for k in PLANT_KINDS if k != "mujoco")
BICYCLE_KINDS = ("nonlinear3", "nonlinear2", "linear3", "linear2")
DYNAMIC_KINDS = ("nonlinear4w", *BICYCLE_KINDS)


def _supported(kind, name):
    return not (PRESETS[name].layout == "diffdrive" and kind in BICYCLE_KINDS)


CASES = [(k, n) for k in KINDS for n in PRESETS if _supported(k, n)]


def _command(v, steer=0.05, speed=None):
    speed = v.nominal_speed_mps if speed is None else speed
    if v.layout == "diffdrive":
        w = speed / v.wheel_radius_m
        return WheelSpeedCommand(w * (1 - steer), w * (1 + steer))
    return SteerCommand(front_steer_rad=steer, rear_steer_rad=-0.5 * steer, speed_mps=speed)


@pytest.mark.parametrize(("kind", "name"), CASES)
def test_every_kind_builds_resets_and_steps(kind, name):
    v = PRESETS[name]
    plant = make_plant(kind, v, 0.01)
    assert isinstance(plant, Plant)
    s0 = plant.reset(Pose2D(1.0, -2.0, 0.3), v.nominal_speed_mps)
    assert (s0.x_m, s0.y_m, s0.yaw_rad) == (1.0, -2.0, 0.3)
    assert s0.forward_speed_mps == pytest.approx(v.nominal_speed_mps)
    assert s0.wheel_names == plant.wheel_names
    names = signal_names(plant.wheel_names)
    out = np.full((5, len(names)), np.nan)
    s = plant.step(_command(v), 5, out=out)
    assert s.time_s == pytest.approx(0.05)
    assert np.all(np.isfinite(out))
    assert_allclose(out[-1], state_to_row(s), rtol=1e-12, atol=1e-12)
    # It moved forward along its heading.
    assert (s.x_m - 1.0) * math.cos(0.3) + (s.y_m + 2.0) * math.sin(0.3) > 0


@pytest.mark.parametrize("kind", BICYCLE_KINDS)
def test_bicycle_kinds_refuse_diffdrive(kind):
    with pytest.raises(InputError):
        make_plant(kind, PRESETS["diffdrive"], 0.01)


def test_unknown_kind_refused():
    with pytest.raises(InputError) as err:
        make_plant("hover", PRESETS["concic3"])
    assert err.value.field == "kind"


@pytest.mark.parametrize("kind", ["linear3", "linear2"])
def test_linear_plant_needs_a_forward_speed(kind):
    plant = make_plant(kind, PRESETS["concic3"], 0.01)
    with pytest.raises(InputError):
        plant.reset(Pose2D(), 0.0)


def test_command_type_and_torque_count_checked():
    plant = make_plant("nonlinear4w", PRESETS["concic3"], 0.01)
    plant.reset(Pose2D(), 1.0)
    with pytest.raises(InputError):
        plant.step(WheelSpeedCommand(1.0, 1.0))
    with pytest.raises(InputError):
        plant.step(SteerCommand(drive_torque_nm=(1.0,)))  # two driven units
    dd = make_plant("nonlinear4w", PRESETS["diffdrive"], 0.01)
    dd.reset(Pose2D(), 1.0)
    with pytest.raises(InputError):
        dd.step(SteerCommand())
    with pytest.raises(InputError):
        make_plant("nonlinear4w", PRESETS["diffdrive"], 0.01, wheel_inertia=False)


def _run(kind, name, n_ctrl=20, n_sub=5, **options):
    v = PRESETS[name]
    plant = make_plant(kind, v, 0.01, **options)
    plant.reset(Pose2D(), v.nominal_speed_mps)
    names = signal_names(plant.wheel_names)
    out = np.zeros((n_ctrl * n_sub, len(names)))
    for k in range(n_ctrl):
        steer = 0.1 * math.sin(0.5 * k)
        plant.step(_command(v, steer), n_sub, out=out[k * n_sub : (k + 1) * n_sub])
    return out


@pytest.mark.parametrize(
    ("kind", "name"),
    [(k, "concic3") for k in KINDS]
    + [
        ("nonlinear4w", "diffdrive"),
        ("kinematic", "diffdrive"),
    ],
)
def test_deterministic(kind, name):
    assert np.array_equal(_run(kind, name), _run(kind, name))


@pytest.mark.parametrize(
    ("kind", "name"),
    [(k, "concic3") for k in DYNAMIC_KINDS]
    + [
        ("nonlinear4w", "diffdrive"),
    ],
)
def test_non_finite_state_raises_simulation_error(kind, name):
    v = PRESETS[name]
    plant = make_plant(kind, v, 0.01)
    plant.reset(Pose2D(), v.nominal_speed_mps)
    plant.step(_command(v), 3)
    plant.set_disturbance(lateral_force_n=math.inf)
    with pytest.raises(SimulationError) as err:
        plant.step(_command(v), 3)
    assert err.value.time_s == pytest.approx(0.03, abs=0.011)


def test_kinematic_non_finite_raises():
    v = PRESETS["concic3"]
    plant = make_plant("kinematic", v, 0.01)
    plant.reset(Pose2D(), 1.0)
    with pytest.raises(SimulationError):
        plant.step(SteerCommand(drive_torque_nm=(math.inf, math.inf)), 3)
    dd = make_plant("kinematic", PRESETS["diffdrive"], 0.01)
    dd.reset(Pose2D(), 1.0)
    with pytest.raises(SimulationError):
        dd.step(WheelSpeedCommand(math.inf, math.inf), 3)


def test_linear_oversteer_car_diverges_above_critical_speed_only():
    """car_os: stable at 40 m/s, unstable at 120 m/s (critical 50.5 m/s)."""
    v = PRESETS["car_os"]
    for speed, diverges in ((40.0, False), (120.0, True)):
        plant = make_plant("linear2", v, 0.05, steer_lag=False)
        plant.reset(Pose2D(), speed)
        plant.set_disturbance(lateral_force_n=1000.0)
        plant.step(SteerCommand(), 2)
        plant.set_disturbance()
        if diverges:
            with pytest.raises(SimulationError) as err:
                for _ in range(100):
                    plant.step(SteerCommand(), 10)
            assert "speed" in err.value.reason
        else:
            for _ in range(40):
                s = plant.step(SteerCommand(), 10)
            assert abs(s.lateral_speed_mps) < 1e-3


@pytest.mark.parametrize("kind", DYNAMIC_KINDS)
def test_steady_left_turn_gain_and_roll_sign(kind):
    """Omega = delta (V/L)/(1 + A_s V^2); roll phi = M_s h a_y / (M_s g h - K_phi) < 0."""
    v = PRESETS["concic3"]
    plant = make_plant(kind, v, 0.01)
    plant.reset(Pose2D(), 1.0)
    delta = 0.04
    for _ in range(30):
        s = plant.step(SteerCommand(front_steer_rad=delta, speed_mps=1.0), 10)
    gain = (1.0 / v.wheelbase_m) / (1.0 + v.stability_factor_s2_per_m2)
    assert s.forward_speed_mps == pytest.approx(1.0, abs=2e-3)
    assert s.yaw_rate_radps == pytest.approx(delta * gain * s.forward_speed_mps, rel=5e-3)
    assert s.lateral_accel_mps2 == pytest.approx(s.forward_speed_mps * s.yaw_rate_radps, rel=2e-3)
    if kind.endswith("2"):
        assert s.roll_rad == 0.0
    else:
        ms_h = v.sprung_mass_kg * v.roll_arm_m
        expected = ms_h * s.lateral_accel_mps2 / (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad)
        assert s.roll_rad < 0
        assert s.roll_rad == pytest.approx(expected, rel=1e-3)


def test_kinematic_steady_turn():
    v = PRESETS["concic3"]
    plant = make_plant("kinematic", v, 0.01)
    plant.reset(Pose2D(), 1.0)
    for _ in range(30):
        s = plant.step(SteerCommand(front_steer_rad=0.04, speed_mps=1.0), 10)
    assert s.yaw_rate_radps == pytest.approx(s.forward_speed_mps * math.tan(0.04) / 0.8)


@pytest.mark.parametrize("kind", [*DYNAMIC_KINDS[:3], "kinematic"])
def test_speed_loop_reaches_reference(kind):
    v = PRESETS["concic3"]
    plant = make_plant(kind, v, 0.01)
    plant.reset(Pose2D(), 1.0)
    for _ in range(40):
        s = plant.step(SteerCommand(speed_mps=1.5), 10)
    assert s.forward_speed_mps == pytest.approx(1.5, abs=1e-3)


@pytest.mark.parametrize(
    ("kind", "options", "extra_mass"),
    [
        ("nonlinear3", {}, 0.0),
        ("nonlinear4w", {"wheel_inertia": False}, 0.0),
        # the spinning units add J / r^2 each to the inertia the torque accelerates
        ("nonlinear4w", {}, 2 * 0.0056 / 0.075**2),
    ],
)
def test_drive_torque_acceleration(kind, options, extra_mass):
    """(M + sum J/r^2) a = sum T/r - f_r W, straight ahead."""
    v = PRESETS["concic3"]
    plant = make_plant(kind, v, 0.01, **options)
    plant.reset(Pose2D(), 1.0)
    torque = 2.0
    cmd = SteerCommand(drive_torque_nm=(torque, torque))
    s1 = plant.step(cmd, 20)  # let the wheel slip build up
    s2 = plant.step(cmd, 50)
    accel = (s2.forward_speed_mps - s1.forward_speed_mps) / 0.5
    expected = (2 * torque / v.wheel_radius_m - v.rolling_resistance * v.weight_n) / (
        v.mass_kg + extra_mass
    )
    assert accel == pytest.approx(expected, rel=2e-3)


@pytest.mark.parametrize("kind", ["nonlinear2", "nonlinear3", "nonlinear4w"])
def test_side_force_response_matches_linear_steady_state(kind):
    """A small constant side force and yaw moment: steady V_w, Omega = -A^-1 E d.

    The bicycles differ from the linear model only by the trigonometry of slip angles of
    at most 4e-3 rad (relative O(beta^2) = 2e-5): 1e-4 (measured 8e-6). The four-wheel model
    adds the casters and the wheels' longitudinal slip: 1e-2 (measured 1.5e-3)."""
    v = PRESETS["concic3"]
    plant = make_plant(kind, v, 0.01)
    plant.reset(Pose2D(), 1.0)
    force, moment = 20.0, 3.0
    plant.set_disturbance(force, moment)
    for _ in range(30):
        s = plant.step(SteerCommand(speed_mps=1.0), 10)
    a2, _ = lin.linear2(v, s.forward_speed_mps)
    expected = -np.linalg.solve(a2, lin.disturbance_matrix(v, False) @ [force, moment])
    rtol = 1e-2 if kind == "nonlinear4w" else 1e-4
    assert_allclose([s.lateral_speed_mps, s.yaw_rate_radps], expected, rtol=rtol)


def test_nonlinear4w_diffdrive_follows_wheel_speeds():
    """Wheel servos: V = r (w_R + w_L) / 2, Omega = r (w_R - w_L) / (2 d), up to tyre slip."""
    v = PRESETS["diffdrive"]
    plant = make_plant("nonlinear4w", v, 0.01)
    plant.reset(Pose2D(), 1.0)
    w_l, w_r = 12.0, 14.0
    for _ in range(30):
        s = plant.step(WheelSpeedCommand(w_l, w_r), 10)
    r, d = v.wheel_radius_m, v.half_track_m
    assert s.forward_speed_mps == pytest.approx(r * (w_r + w_l) / 2, rel=5e-3)
    assert s.yaw_rate_radps == pytest.approx(r * (w_r - w_l) / (2 * d), rel=2e-2)
    assert_allclose(s.wheel_speed_radps[:2], [w_l, w_r], rtol=5e-3)


def test_steer_command_clipped_to_limit():
    v = PRESETS["concic3"]
    plant = make_plant("nonlinear2", v, 0.01, steer_lag=False)
    plant.reset(Pose2D(), 1.0)
    s = plant.step(SteerCommand(front_steer_rad=2.0, rear_steer_rad=-2.0, speed_mps=1.0), 1)
    assert (s.front_steer_rad, s.rear_steer_rad) == (v.max_steer_rad, -v.max_steer_rad)


def test_front_steered_layout_ignores_rear_command():
    v = PRESETS["car_us"]
    plant = make_plant("linear3", v, 0.01)
    plant.reset(Pose2D(), 20.0)
    s = plant.step(SteerCommand(front_steer_rad=0.0, rear_steer_rad=0.1, speed_mps=20.0), 20)
    assert s.rear_steer_rad == 0.0 and s.yaw_rate_radps == 0.0


def test_four_wheel_reports_every_contact():
    v = PRESETS["concic3"]
    plant = make_plant("nonlinear4w", v, 0.01)
    s = plant.reset(Pose2D(), 1.0)
    assert s.wheel_names == tuple(w.name for w in v.wheels())
    assert sum(s.wheel_load_n) == pytest.approx(v.weight_n)


@pytest.mark.parametrize("name", ["concic3", "car_us"])
def test_model_hierarchy_agrees_in_gentle_driving(name):
    """Wheel inertia matters little at low accelerations (thesis 4.2), and the bicycle
    is accurate when V >> d Omega: over a gentle weave the three models' paths agree
    to 1e-3 of the distance driven."""
    v = PRESETS[name]
    speed = v.nominal_speed_mps
    paths = []
    for kind, opts in (
        ("nonlinear4w", {}),
        ("nonlinear4w", {"wheel_inertia": False}),
        ("nonlinear3", {}),
    ):
        plant = make_plant(kind, v, 0.01, **opts)
        plant.reset(Pose2D(), speed)
        xy = []
        for k in range(60):
            cmd = SteerCommand(front_steer_rad=0.05 * math.sin(0.2 * k), speed_mps=speed)
            s = plant.step(cmd, 5)
            xy.append((s.x_m, s.y_m))
        paths.append(np.array(xy))
    distance = 3.0 * speed
    assert np.max(np.abs(paths[1][:, 1])) > 0.01 * distance  # it did weave
    for other in paths[1:]:
        assert np.max(np.hypot(*(paths[0] - other).T)) < 1e-3 * distance


@pytest.mark.parametrize("kind", ["nonlinear3", "kinematic", "mujoco"])
def test_a_torque_command_needs_one_torque_per_driven_wheel_on_every_plant(kind) -> None:
    vehicle = PRESETS["concic3"]
    plant = make_plant(kind, vehicle, 0.001)
    plant.reset(Pose2D(), 1.0)
    driven = [w.name for w in vehicle.wheels() if w.driven]
    with pytest.raises(InputError, match=f"needs {len(driven)} torques .*{driven[-1]}.*got 1"):
        plant.step(SteerCommand(drive_torque_nm=(1.0,)))
    plant.step(SteerCommand(drive_torque_nm=(0.5,) * len(driven)))  # the right count is taken
