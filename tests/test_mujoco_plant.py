"""The MuJoCo plant against conservation laws, closed forms and the linear models.

Reference numbers come from the equations (equations.md), evaluated here
independently of the plant: the 2-DOF state space with python-control's DC
gain for the steady turn, the 3-DOF roll equation in steady state, the
first-order steering lag, the kinematic differential drive.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from concic.core.errors import InputError, SimulationError
from concic.core.types import Plant, Pose2D, SteerCommand, WheelSpeedCommand, state_to_row
from concic.core.units import GRAVITY_MPS2
from concic.plants import make_plant
from concic.plants.mujoco.tyres import TyreModel
from concic.vehicles import PRESETS, Vehicle

STEER_RAD = math.radians(2.0)
# Steady-state tolerance against the linear 2-DOF model: the MuJoCo vehicle
# carries what that model drops: the casters (their rolling resistance, and
# the side force of a caster whose swivel lags the local velocity), the
# tractive and rolling-resistance forces of a steered unit projected by
# sin(delta) (about 0.035 of a net force near 1 N at 2 degrees), the wheels'
# longitudinal slip, and the O(delta^2) terms of the trigonometry. Each is
# well below 0.5 % of the lateral force at 2 degrees and 1-2 m/s; 1 % is
# twice the largest of them.
STEADY_REL_TOL = 0.01


@pytest.fixture(scope="module")
def plants():
    return {
        name: make_plant("mujoco", PRESETS[name], 0.001)
        for name in ("concic3", "tricycle", "diffdrive")
    }


def linear2_dc_gain(v: Vehicle, speed_mps: float) -> np.ndarray:
    """2-DOF model (equations.md) DC gain: in [delta_f, delta_r, F_w], out [V_w, Omega]."""
    m, i_z = v.mass_kg, v.yaw_inertia_kgm2
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    s = speed_mps
    a_mat = [
        [-(c_f + c_r) / (m * s), (b * c_r - a * c_f) / (m * s) - s],
        [(b * c_r - a * c_f) / (i_z * s), -(a * a * c_f + b * b * c_r) / (i_z * s)],
    ]
    b_mat = [[c_f / m, c_r / m, 1.0 / m], [a * c_f / i_z, -b * c_r / i_z, 0.0]]
    return control.dcgain(control.ss(a_mat, b_mat, np.eye(2), np.zeros((2, 3))))


def test_is_a_plant_with_the_shared_signal_layout(plants):
    p = plants["concic3"]
    assert isinstance(p, Plant)
    assert p.physics_dt_s == 0.001
    assert p.wheel_names == tuple(w.name for w in PRESETS["concic3"].wheels())
    p.reset(Pose2D(1.0, -2.0, 0.5), 1.0)
    out = np.zeros((50, len(p.signal_names)))
    state = p.step(SteerCommand(0.05, -0.05, speed_mps=1.0), 50, out)
    np.testing.assert_allclose(out[-1], state_to_row(state), rtol=0, atol=1e-12)
    assert state.time_s == pytest.approx(0.05)
    assert np.all(np.isfinite(out))


def test_reset_puts_the_vehicle_at_the_pose_and_speed(plants):
    p = plants["concic3"]
    s = p.reset(Pose2D(3.0, 4.0, -2.0), 1.5)
    assert (s.x_m, s.y_m, s.yaw_rad) == pytest.approx((3.0, 4.0, -2.0), abs=1e-12)
    assert s.forward_speed_mps == pytest.approx(1.5, abs=1e-12)
    assert s.lateral_speed_mps == pytest.approx(0.0, abs=1e-12)
    s = p.step(SteerCommand(speed_mps=1.5), 1000)
    # straight ahead along the heading -2 rad
    assert s.x_m - 3.0 == pytest.approx(1.5 * math.cos(-2.0), rel=2e-3)
    assert s.y_m - 4.0 == pytest.approx(1.5 * math.sin(-2.0), rel=2e-3)


@pytest.mark.parametrize("name", ["concic3", "tricycle", "diffdrive"])
def test_static_loads_balance_the_weight(plants, name):
    """Sum of normal loads = M g; their moments about the CG vanish (statics)."""
    p, v = plants[name], PRESETS[name]
    at_reset = p.reset(Pose2D(2.0, 1.0, 2.5), 0.0)
    cmd = WheelSpeedCommand(0.0, 0.0) if name == "diffdrive" else SteerCommand(speed_mps=0.0)
    s = p.step(cmd, 500)
    loads = np.array(s.wheel_load_n)
    # reset starts in the settled posture, whatever the heading: no transient in the loads
    np.testing.assert_allclose(at_reset.wheel_load_n, loads, atol=1e-3 * v.weight_n)
    assert loads.sum() == pytest.approx(v.weight_n, rel=1e-3)
    assert np.all(loads > 0.0)
    x = np.array([w.x_m - (v.caster_trail_m if w.caster else 0.0) for w in v.wheels()])
    y = np.array([w.y_m for w in v.wheels()])
    # contact points may sit a fraction of a millimetre off the nominal point
    assert abs(loads @ x) < 1e-3 * v.weight_n
    assert abs(loads @ y) < 1e-3 * v.weight_n
    # equal vertical springs under a rigid body: the minimum-norm solution of the statics
    # (exact for the determinate tricycle; the builder's contact assumption for the others)
    statics = np.array([np.ones_like(x), x, y])
    expected = np.linalg.pinv(statics) @ [v.weight_n, 0.0, 0.0]
    np.testing.assert_allclose(loads, expected, atol=5e-3 * v.weight_n)


CASES = [
    ("concic3", 1.0, (1.0, 0.0)),
    ("concic3", 2.0, (1.0, 0.0)),
    ("concic3", 1.0, (1.0, -1.0)),
    ("concic3", 2.0, (1.0, -1.0)),
    ("tricycle", 1.0, (1.0, 0.0)),
    ("tricycle", 2.0, (1.0, 0.0)),
]


@pytest.mark.parametrize(("name", "speed", "steer"), CASES)
def test_steady_turn_yaw_rate_matches_linear_2dof_gain(plants, name, speed, steer):
    p, v = plants[name], PRESETS[name]
    d_f, d_r = STEER_RAD * steer[0], STEER_RAD * steer[1]
    p.reset(Pose2D(), speed)
    s = p.step(SteerCommand(d_f, d_r, speed_mps=speed), 4000)
    v_w, omega = linear2_dc_gain(v, speed) @ [d_f, d_r, 0.0]
    assert s.yaw_rate_radps == pytest.approx(omega, rel=STEADY_REL_TOL)
    if abs(v_w) > 0.1 * abs(omega) * v.wheelbase_m:
        assert s.lateral_speed_mps == pytest.approx(v_w, rel=STEADY_REL_TOL)
    else:
        # counter-phase with a close to b: V_w is the small residual of two nearly cancelling
        # axle terms (1.2e-4 m/s at 1 m/s), so a relative error means nothing; judge it, as
        # concic.analysis.compare's reference scales do, against the crab speed V |delta_f| the same
        # steer would give in phase.
        assert abs(s.lateral_speed_mps - v_w) <= STEADY_REL_TOL * speed * abs(d_f)
    assert s.forward_speed_mps == pytest.approx(speed, rel=1e-3)


def test_in_phase_steering_translates_without_yaw(plants):
    """delta_f = delta_r: a crab motion, V_w = V tan(delta) to first order, nearly no yaw."""
    p, v = plants["concic3"], PRESETS["concic3"]
    p.reset(Pose2D(), 1.0)
    s = p.step(SteerCommand(STEER_RAD, STEER_RAD, speed_mps=1.0), 4000)
    v_w, omega = linear2_dc_gain(v, 1.0) @ [STEER_RAD, STEER_RAD, 0.0]
    assert s.lateral_speed_mps == pytest.approx(v_w, rel=STEADY_REL_TOL)
    kinematic_yaw = 1.0 * STEER_RAD / v.wheelbase_m
    assert abs(s.yaw_rate_radps - omega) < 0.01 * kinematic_yaw


def test_roll_in_a_left_turn_leans_out_by_the_3dof_steady_roll(plants):
    """3-DOF roll equation at steady state: (M_s g h - K_phi) phi = M_s h V Omega; phi < 0 left.

    What the linear equation leaves out is second order in phi (about 5e-3 rad here: 2e-5
    relative), and the sprung body's yaw-rate term (I_z - I_y) Omega^2 phi vanishes for its
    inertia (I_y = I_z); with the measured V (the speed loop holds it to 1e-3) the
    balance must hold to 2e-3 (measured 4e-4)."""
    p, v = plants["concic3"], PRESETS["concic3"]
    p.reset(Pose2D(), 2.0)
    s = p.step(SteerCommand(3 * STEER_RAD, -3 * STEER_RAD, speed_mps=2.0), 4000)
    assert s.yaw_rate_radps > 0.0  # a left turn
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    v_omega = s.forward_speed_mps * s.yaw_rate_radps
    expected = -ms_h * v_omega / (v.roll_stiffness_nm_per_rad - ms_h * GRAVITY_MPS2)
    assert s.roll_rad < 0.0
    assert s.roll_rad == pytest.approx(expected, rel=2e-3)
    # the IMU's lateral acceleration is the centripetal V Omega (V_w' = 0 in a steady turn)
    assert s.lateral_accel_mps2 == pytest.approx(v_omega, rel=2e-3)


def test_reported_slip_angles_follow_equations_md(plants):
    """beta_i = delta_i - atan2(V_w + x_i Omega, V_u - y_i Omega) for the steered units."""
    p, v = plants["concic3"], PRESETS["concic3"]
    p.reset(Pose2D(), 1.5)
    s = p.step(SteerCommand(3 * STEER_RAD, -STEER_RAD, speed_mps=1.5), 3000)
    om, vu, vw = s.yaw_rate_radps, s.forward_speed_mps, s.lateral_speed_mps
    beta_f = s.front_steer_rad - math.atan2(vw + v.cg_to_front_m * om, vu)
    beta_r = s.rear_steer_rad - math.atan2(vw - v.cg_to_rear_m * om, vu)
    assert s.slip_angle_rad[0] == pytest.approx(beta_f, rel=0.01)
    assert s.slip_angle_rad[1] == pytest.approx(beta_r, rel=0.01)
    c = v.cornering_stiffness_front_n_per_rad
    assert s.lateral_force_n[0] == pytest.approx(c * s.slip_angle_rad[0], rel=1e-9)


def test_lateral_disturbance_gives_the_2dof_side_slip(plants):
    p, v = plants["concic3"], PRESETS["concic3"]
    p.reset(Pose2D(), 1.0)
    p.set_disturbance(20.0, 0.0)
    s = p.step(SteerCommand(speed_mps=1.0), 4000)
    p.set_disturbance(0.0, 0.0)
    v_w, _ = linear2_dc_gain(v, 1.0) @ [0.0, 0.0, 20.0]
    assert s.lateral_speed_mps == pytest.approx(v_w, rel=STEADY_REL_TOL)


def test_speed_loop_reaches_and_holds_the_commanded_speed(plants):
    p = plants["concic3"]
    p.reset(Pose2D(), 1.0)
    out = np.zeros((6000, len(p.signal_names)))
    p.step(SteerCommand(0.1, -0.1, speed_mps=1.5), 6000, out)
    v_u = out[:, p.signal_names.index("forward_speed_mps")]
    # double pole at 4 rad/s: settled to 1e-3 after about 3 s
    assert np.all(np.abs(v_u[3000:] - 1.5) < 1.5e-3)
    out2 = np.zeros((3000, len(p.signal_names)))
    p.step(SteerCommand(speed_mps=0.0), 3000, out2)
    assert abs(out2[-1, p.signal_names.index("forward_speed_mps")]) < 5e-3


def test_drive_torque_command_accelerates_per_newton(plants):
    """T per wheel on the two drive units: M V' = 2 T / r - f_r M g (4.11, 4.14), J small.

    Once the slip has built up (the first 0.2 s) the slip and the loads are constant and
    rolling resistance is f_r N (its tanh(V / 0.01 m/s) is 1 to double precision): Newton
    holds to the solver's accuracy, so 2e-3 (measured 1.4e-4), where a 1 % error in torque
    or mass fails."""
    p, v = plants["concic3"], PRESETS["concic3"]
    p.reset(Pose2D(), 1.0)
    torque = 3.0
    s0 = p.step(SteerCommand(drive_torque_nm=(torque, torque)), 200)
    s1 = p.step(SteerCommand(drive_torque_nm=(torque, torque)), 1000)
    accel = (s1.forward_speed_mps - s0.forward_speed_mps) / 1.0
    # wheel spin inertia adds 2 J / r^2 to the translating mass
    m_eff = v.mass_kg + 2 * v.wheel_inertia_kgm2 / v.wheel_radius_m**2
    m_eff += 2 * 0.5 * 0.02 * v.unsprung_mass_kg  # caster wheels' spin (disc, 2 % each)
    expected = (2 * torque / v.wheel_radius_m - v.rolling_resistance * v.weight_n) / m_eff
    assert accel == pytest.approx(expected, rel=2e-3)


def test_steering_follows_first_order_lag_and_limit(plants):
    p, v = plants["concic3"], PRESETS["concic3"]
    tau = v.steer_lag_s
    p.reset(Pose2D(), 1.0)
    out = np.zeros((500, len(p.signal_names)))
    p.step(SteerCommand(0.2, -0.1, speed_mps=1.0), 500, out)
    t = 0.001 * np.arange(1, 501)
    i_f = p.signal_names.index("front_steer_rad")
    i_r = p.signal_names.index("rear_steer_rad")
    # the servo behind the lag filter adds 2/omega = 2 ms: bracket by lag(t - 4 ms) and lag(t)
    for col, cmd in ((i_f, 0.2), (i_r, -0.1)):
        upper = np.abs(cmd) * (1 - np.exp(-t / tau))
        lower = np.abs(cmd) * (1 - np.exp(-np.maximum(t - 0.004, 0) / tau))
        got = np.abs(out[:, col])
        assert np.all(got[20:] <= upper[20:] + 1e-3 * abs(cmd))
        assert np.all(got[20:] >= lower[20:] - 1e-3 * abs(cmd))
    s = p.step(SteerCommand(2.0, -2.0, speed_mps=1.0), 1000)
    assert s.front_steer_rad == pytest.approx(v.max_steer_rad, rel=5e-3)
    assert s.rear_steer_rad == pytest.approx(-v.max_steer_rad, rel=5e-3)


def test_diffdrive_turns_at_the_kinematic_rate(plants):
    """Thesis 7.4: V = r (w_R + w_L) / 2, Omega = r (w_R - w_L) / (2 d)."""
    p, v = plants["diffdrive"], PRESETS["diffdrive"]
    r, d = v.wheel_radius_m, v.half_track_m
    p.reset(Pose2D(), 1.0)
    w_l, w_r = 12.0, 14.5
    s = p.step(WheelSpeedCommand(w_l, w_r), 3000)
    assert s.wheel_speed_radps[:2] == pytest.approx((w_l, w_r), rel=1e-3)
    # longitudinal slip s = T/(r k) and the casters' drag make the ground speed a little lower
    assert s.forward_speed_mps == pytest.approx(r * (w_l + w_r) / 2, rel=0.01)
    assert s.yaw_rate_radps == pytest.approx(r * (w_r - w_l) / (2 * d), rel=0.02)
    with pytest.raises(InputError, match="WheelSpeedCommand"):
        p.step(SteerCommand(speed_mps=1.0))


@pytest.mark.parametrize("name", ["concic3", "tricycle", "diffdrive"])
def test_random_commands_for_two_seconds_raise_no_warning(plants, name):
    p, v = plants[name], PRESETS[name]
    rng = np.random.default_rng(20261214)
    p.reset(Pose2D(), 1.0)
    for _ in range(20):
        if name == "diffdrive":
            w = rng.uniform(-1.0, 2.0, 2) / v.wheel_radius_m
            cmd = WheelSpeedCommand(float(w[0]), float(w[1]))
        else:
            d = rng.uniform(-v.max_steer_rad, v.max_steer_rad, 2)
            cmd = SteerCommand(float(d[0]), float(d[1]), speed_mps=float(rng.uniform(0, 2.0)))
        s = p.step(cmd, 100)  # raises SimulationError on any MuJoCo warning
    assert s.time_s == pytest.approx(2.0)
    assert np.all(np.isfinite(state_to_row(s)))


def test_divergence_raises_simulation_error_with_time(plants):
    p = plants["concic3"]
    p.reset(Pose2D(), 1.0)
    p.step(SteerCommand(speed_mps=1.0), 250)
    p.set_disturbance(1e30, 0.0)
    try:
        with pytest.raises(SimulationError, match="mjWARN_BADQACC") as err:
            p.step(SteerCommand(speed_mps=1.0), 100)
    finally:
        p.set_disturbance(0.0, 0.0)
    assert err.value.time_s == pytest.approx(0.251, abs=1e-9)


def test_torque_command_needs_one_torque_per_driven_wheel(plants):
    p = plants["concic3"]
    p.reset(Pose2D(), 0.0)
    with pytest.raises(InputError, match="drive_torque_nm"):
        p.step(SteerCommand(drive_torque_nm=(1.0,)))


def test_saturating_tyres_never_exceed_mu_n(plants):
    """Option TyreModel(saturate=True): |F_y| <= mu N on every wheel, even in a skid."""
    v = PRESETS["concic3"].replace(tyre_friction_coefficient=0.1)
    p = make_plant("mujoco", v, 0.001, tyre=TyreModel(saturate=True))
    p.reset(Pose2D(), 2.0)
    out = np.zeros((1500, len(p.signal_names)))
    # coasting (no drive torque), so the lateral force has the friction circle to itself
    p.step(SteerCommand(0.6, -0.6, drive_torque_nm=(0.0, 0.0)), 1500, out)
    names = p.signal_names
    for w in p.wheel_names:
        f_y = out[:, names.index(f"lateral_force_n/{w}")]
        load = out[:, names.index(f"wheel_load_n/{w}")]
        assert np.all(np.abs(f_y) <= 0.1 * load + 1e-9)
    # the cap binds: where the linear tyre would give C |beta| >> mu N, the force sits at mu N
    # (less the small longitudinal slip force of the coasting wheel)
    f_y = np.abs(out[:, names.index("lateral_force_n/front")])
    load = out[:, names.index("wheel_load_n/front")]
    linear = v.cornering_stiffness_front_n_per_rad * np.abs(
        out[:, names.index("slip_angle_rad/front")]
    )
    k = int(np.argmax(linear / load))
    assert linear[k] > 5 * 0.1 * load[k]
    assert f_y[k] > 0.9 * 0.1 * load[k]


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"speed_loop_bandwidth_radps": 0.0}, "speed_loop_bandwidth_radps"),
        ({"wheel_speed_bandwidth_radps": -1.0}, "wheel_speed_bandwidth_radps"),
    ],
)
def test_bad_options_are_refused_with_input_error(options, field):
    with pytest.raises(InputError, match=field):
        make_plant("mujoco", PRESETS["concic3"], 0.001, **options)


@pytest.mark.parametrize("dt", [0.0, -0.001, 0.05, float("nan")])
def test_bad_physics_step_is_refused_with_input_error(dt):
    with pytest.raises(InputError, match="physics_dt_s"):
        make_plant("mujoco", PRESETS["concic3"], dt)


def test_layout_without_mujoco_model_is_refused(monkeypatch):
    # every layout has a model now (models/car/); take the car's away to check the refusal
    from concic.plants.mujoco import model as model_module

    monkeypatch.delitem(model_module.TEMPLATES, PRESETS["car_us"].layout)
    with pytest.raises(InputError, match="layout"):
        make_plant("mujoco", PRESETS["car_us"], 0.001)


def test_same_commands_give_bitwise_identical_runs(plants):
    p = plants["tricycle"]
    runs = []
    for _ in range(2):
        p.reset(Pose2D(0.5, 0.0, 0.3), 1.2)
        out = np.zeros((800, len(p.signal_names)))
        p.step(SteerCommand(0.2, speed_mps=1.5), 400, out[:400])
        p.step(SteerCommand(-0.1, speed_mps=0.8), 400, out[400:])
        runs.append(out)
    assert np.array_equal(runs[0], runs[1])


def test_tipped_over_vehicle_raises_simulation_error(plants):
    p = plants["concic3"]
    p.reset(Pose2D(), 0.0)
    tilt = math.radians(70.0)
    p.data.joint("base").qpos[2] = 0.6  # clear of the floor
    p.data.joint("base").qpos[3:7] = [math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0]
    with pytest.raises(SimulationError, match="tipped over") as err:
        p.step(SteerCommand(speed_mps=0.0), 10)
    assert err.value.time_s == pytest.approx(0.001)


def test_the_python_fallback_loop_gives_the_compiled_loops_numbers():
    """Forced off the ctypes loop, the plant steps in Python with the same kernels: same rows."""
    from concic.plants.mujoco.plant import COMPILED_LOOP_AVAILABLE, MujocoPlant

    assert COMPILED_LOOP_AVAILABLE  # this machine loads libmujoco: the comparison means something
    vehicle = PRESETS["concic3"]
    rows = []
    for compiled in (True, False):
        plant = MujocoPlant(vehicle, 0.001, compiled_loop=compiled)
        plant.reset(Pose2D(0.0, 0.0, 0.2), 1.0)
        plant.set_disturbance(lateral_force_n=5.0)
        out = np.empty((200, len(plant.signal_names)))
        for k in range(4):
            cmd = SteerCommand(0.1 * (k + 1), -0.05, speed_mps=1.2)
            plant.step(cmd, 50, out[50 * k : 50 * (k + 1)])
        rows.append(out)
    assert np.all(np.isfinite(rows[0])) and np.ptp(rows[0][:, 5]) > 0.01  # it turned
    np.testing.assert_array_equal(rows[0], rows[1])


def test_libmujoco_is_looked_for_under_each_platforms_name(tmp_path):
    from concic.plants.mujoco.plant import libmujoco_candidates

    for name in ("libmujoco.so.4.1.0", "libmujoco.4.1.0.dylib", "mujoco.dll", "other.so"):
        (tmp_path / name).write_text("")
    names = {
        platform: [p.name for p in libmujoco_candidates(tmp_path, "4.1.0", platform)]
        for platform in ("linux", "darwin", "win32")
    }
    assert names == {
        "linux": ["libmujoco.so.4.1.0"],
        "darwin": ["libmujoco.4.1.0.dylib"],
        "win32": ["mujoco.dll"],
    }


def test_warning_counters_are_the_bindings_live_view():
    """A MuJoCo warning raised during a step stops the run naming it (read via data.warning)."""
    from concic.plants.mujoco.plant import MujocoPlant

    plant = MujocoPlant(PRESETS["concic3"], 0.001)
    plant.reset(Pose2D(), 1.0)
    plant.step(SteerCommand(0.0, 0.0, speed_mps=1.0), 5)
    # a bad velocity: MuJoCo warns (mjWARN_BADQVEL) and resets the data to a finite state, so
    # only the warning counter can tell the run what happened
    plant.data.qvel[0] = np.nan
    with pytest.raises(SimulationError, match="MuJoCo warning mjWARN_BADQVEL") as info:
        plant.step(SteerCommand(0.0, 0.0, speed_mps=1.0), 5)
    assert info.value.time_s == pytest.approx(0.006)
    assert np.all(np.isfinite(plant.data.qvel))
