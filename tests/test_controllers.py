"""Steering, differential-drive and speed controllers in closed loop on the analytical plants.

Reference numbers come from closed forms of the linearised kinematic loops
(derived in each controller's docstring and restated here), not from runs:

* proportional (CG reference, kinematic bicycle, no lag):
  s^2 + V (b k_d + k_theta) / L s + V^2 k_d / L
* nonlinear (7.13)-(7.15): the a*Omega term with Omega = V delta / L scales
  both gains by 1 / (1 - g K_1 a / L); otherwise as proportional with
  k_d = g K_2, k_theta = g K_1
* pure pursuit: s^2 + (2 V / l_d) s + 2 V^2 / l_d^2
* Stanley: eigenvalues -k V / (v_soft + V) and -V / L
* differential drive: s^2 + k_heading s + V k_offset
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from concic.controllers import resolve_controller
from concic.controllers.speed import curvature_speed_limit, s_curve_braking_distance_m
from concic.core.errors import InputError
from concic.core.types import Observation, SteerCommand, VehicleState, WheelSpeedCommand
from concic.dynamics.kinematic import body_velocities
from concic.paths import make_path
from concic.plants import make_plant
from concic.run.closed_loop import simulate
from concic.run.inputs import SPEED_REF_MAX_JERK_MPS3
from concic.vehicles import PRESETS

V3 = PRESETS["concic3"]
DD = PRESETS["diffdrive"]
E0, TH0, SPEED = 0.2, math.pi / 8, 1.0  # the thesis's figure 7.7 case
CONTROL_DT = 0.02
PHYSICS_DT = {"kinematic": 0.01, "nonlinear3": 0.002}
LINE = make_path({"shape": "line", "length_m": 40.0}, "test")

STEERING = {  # name -> parameters used in the tests (the defaults unless said)
    "proportional": {},
    "nonlinear": {},
    "pure_pursuit": {},
    "stanley": {},
}


# --- closed forms ------------------------------------------------------------------


def char_poly(name: str, params: dict, speed: float) -> np.ndarray:
    """Monic characteristic polynomial of the linearised, lag-free kinematic loop (e_d, e_theta)."""
    ctrl = resolve_controller(name, params)
    p = ctrl.params
    a, b, wb = V3.cg_to_front_m, V3.cg_to_rear_m, V3.wheelbase_m
    if name in ("proportional", "nonlinear"):
        if name == "proportional":
            kd, kt = p.k_offset_rad_per_m, p.k_heading
        else:
            scale = 1.0 / (1.0 - p.g * p.k_1 * a / wb)
            kd, kt = p.g * p.k_2 * scale, p.g * p.k_1 * scale
        return np.array([1.0, speed * (b * kd + kt) / wb, speed**2 * kd / wb])
    if name == "pure_pursuit":
        ctrl.reset(V3, LINE)  # the default look-ahead comes from the vehicle
        ld = ctrl.lookahead_m(speed)
        return np.array([1.0, 2 * speed / ld, 2 * speed**2 / ld**2])
    if name == "stanley":
        l1, l2 = p.k_per_s * speed / (p.softening_speed_mps + speed), speed / wb
        return np.array([1.0, l1 + l2, l1 * l2])
    if name == "diffdrive":
        return np.array([1.0, p.k_heading_per_s, speed * p.k_offset_per_ms])
    raise AssertionError(name)


def lag_loop_gain(name: str, speed: float = SPEED) -> np.ndarray:
    """K with delta_cmd = -K [e_d, V_w, Omega, e_theta], each law linearised on a straight
    from its docstring's formula (not from its code): proportional [k_d, 0, 0, k_theta];
    nonlinear delta_0 = (a Omega - V e_theta) / V, so [g K_2, 0, -g K_1 a / V, g K_1];
    pure pursuit delta = -(2 L / l_d^2)(y + l_d e_theta) with the rear-axle offset
    y = e_d - b e_theta; Stanley -k_h e_theta - k (e_d + a e_theta) / (v_soft + V)."""
    ctrl = resolve_controller(name, STEERING[name])
    p = ctrl.params
    a, b, wb = V3.cg_to_front_m, V3.cg_to_rear_m, V3.wheelbase_m
    if name == "proportional":
        return np.array([p.k_offset_rad_per_m, 0.0, 0.0, p.k_heading])
    if name == "nonlinear":
        return np.array([p.g * p.k_2, 0.0, -p.g * p.k_1 * a / speed, p.g * p.k_1])
    if name == "pure_pursuit":
        ctrl.reset(V3, LINE)  # the default look-ahead comes from the vehicle
        ld = ctrl.lookahead_m(speed)
        c = 2.0 * wb / ld**2
        return np.array([c, 0.0, 0.0, c * (ld - b)])
    if name == "stanley":
        c = p.k_per_s / (p.softening_speed_mps + speed)
        return np.array([c, 0.0, 0.0, p.k_heading + c * a])
    raise AssertionError(name)


def lag_loop_matrix(name: str, kind: str, speed: float = SPEED) -> np.ndarray:
    """Closed-loop matrix on [e_d, e_theta, delta] (kinematic plant: V_w = V b delta / L,
    Omega = V delta / L, equations.md's no-slip constraints) or on [e_d, V_w, Omega,
    e_theta, delta] (nonlinear3: the linear tyre model of equations.md), both with the
    plant's first-order steering lag delta' = (delta_cmd - delta) / tau."""
    k, v, tau = lag_loop_gain(name, speed), speed, V3.steer_lag_s
    a_, b, wb = V3.cg_to_front_m, V3.cg_to_rear_m, V3.wheelbase_m
    if kind == "kinematic":
        on_delta = k[1] * v * b / wb + k[2] * v / wb  # V_w and Omega are delta's here
        return np.array(
            [
                [0.0, v, v * b / wb],
                [0.0, 0.0, v / wb],
                [-k[0] / tau, -k[3] / tau, -(1.0 + on_delta) / tau],
            ]
        )
    m, iz = V3.mass_kg, V3.yaw_inertia_kgm2
    cf, cr = V3.cornering_stiffness_front_n_per_rad, V3.cornering_stiffness_rear_n_per_rad
    a_mat = np.array(
        [
            [0.0, 1.0, 0.0, v, 0.0],
            [0.0, -(cf + cr) / (m * v), (b * cr - a_ * cf) / (m * v) - v, 0.0, cf / m],
            [
                0.0,
                (b * cr - a_ * cf) / (iz * v),
                -(a_ * a_ * cf + b * b * cr) / (iz * v),
                0.0,
                a_ * cf / iz,
            ],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [-k[0] / tau, -k[1] / tau, -k[2] / tau, -k[3] / tau, -1.0 / tau],
        ]
    )
    return a_mat


def linear_last_time_s(name: str, kind: str, row: str = "e_d", level: float = 0.01) -> float:
    """Last time |e_d| (or |e_theta|) >= level of the linear lag loop from the figure 7.7 state
    (e_d = 0.2 m, e_theta = pi/8, no steer, no slip): x(t) = sum c_i v_i exp(lambda_i t),
    V c = x(0), from the eigenvalues and eigenvectors, evaluated on a 1 ms grid."""
    a_cl = lag_loop_matrix(name, kind)
    lam, vec = np.linalg.eig(a_cl)
    assert np.max(lam.real) < 0.0
    heading = 1 if kind == "kinematic" else 3
    x0 = np.zeros(a_cl.shape[0])
    x0[0], x0[heading] = E0, TH0
    weights = np.linalg.solve(vec, x0) * vec[0 if row == "e_d" else heading]
    times = np.arange(0.0, 20.0, 0.001)
    signal = (np.exp(np.outer(times, lam)) @ weights).real
    return float(times[np.flatnonzero(np.abs(signal) >= level)[-1] + 1])


# --- runs -----------------------------------------------------------------------------


@cache
def run(kind: str, name: str, params: tuple = (), vehicle: str = "concic3", duration: float = 16.0):
    vehicle_ = PRESETS[vehicle]
    plant = make_plant(kind, vehicle_, PHYSICS_DT[kind])
    ctrl = resolve_controller(name, dict(params))
    return simulate(
        plant,
        ctrl,
        LINE,
        vehicle_,
        duration_s=duration,
        control_dt_s=CONTROL_DT,
        speed_mps=SPEED,
        initial_offset_m=E0,
        initial_heading_error_rad=TH0,
    )


def iae(trace) -> float:
    return float(np.trapezoid(np.abs(trace.offset_m), trace.time_s))


def overshoot_m(trace) -> float:
    return float(max(0.0, -np.min(trace.offset_m)))  # e_d(0) > 0: overshoot is e_d < 0


def sign_changes(e: np.ndarray, band: float = 0.02) -> int:
    """Crossings between excursions beyond +/- band (hysteresis: noise near 0 is not one)."""
    side, count = 0, 0
    for v in e:
        now = 1 if v > band else -1 if v < -band else 0
        if now and side and now != side:
            count += 1
        if now:
            side = now
    return count


# --- figure 7.7 case: every controller converges --------------------------------------------


@pytest.mark.parametrize("kind", ["kinematic", "nonlinear3"])
@pytest.mark.parametrize("name", list(STEERING))
def test_fig_7_7_case_converges_within_justified_time(kind, name):
    """The run's last 1 cm time is the linear lag loop's (eigenvalues and eigenvectors, for
    the exact initial state, plant lag included) to within 10 %, test_lqr's margin, here for
    what the linear loop leaves out: sin/cos of the 22.5 degree heading error (cos = 0.92),
    the control step's hold (a mean delay of 0.01 s, 10 % of the lag) and Stanley's first
    commands at the steer limit. Measured: within 3.5 % for every case. Scaling a law's
    steer by 0.8 or 1.2 moves the time by 12-56 % (proportional, nonlinear, pure pursuit);
    Stanley's scaled as a whole moves by under 3 % (its slow pole is near -V / L), but a
    20 % error in k or in k_heading alone fails it (checked by editing stanley.py locally)."""
    t_lin = linear_last_time_s(name, kind)
    assert 1.0 < t_lin < 14.0  # the run below covers it, and it is not trivially short
    trace = run(kind, name, tuple(STEERING[name].items()))
    t_run = float(trace.time_s[np.flatnonzero(np.abs(trace.offset_m) >= 0.01)[-1]])
    assert 0.9 * t_lin <= t_run <= 1.1 * t_lin, (
        f"{name} on {kind}: last 1 cm at {t_run:.2f} s, linear loop {t_lin:.2f} s"
    )
    after = trace.time_s >= 1.1 * t_lin
    assert np.all(np.abs(trace.offset_m[after]) < 0.01)
    # it converged rather than drifted off: the heading is under 0.02 rad from 10 % past the
    # linear loop's own 0.02 rad time, and steering stays within limits
    after = trace.time_s >= 1.1 * linear_last_time_s(name, kind, "e_theta", 0.02)
    assert np.all(np.abs(trace.heading_error_rad[after]) < 0.02)
    assert np.all(np.abs(trace.command("front_steer_rad")) <= V3.max_steer_rad + 1e-12)


def test_differential_drive_converges_from_the_same_errors():
    trace = run("kinematic", "diffdrive", (), "diffdrive")
    # the wheel-speed mean holds the commanded speed: V = r (w_R + w_L) / 2
    w = trace.command("left_wheel_radps") + trace.command("right_wheel_radps")
    assert np.allclose(0.5 * DD.wheel_radius_m * w, SPEED, atol=1e-9)
    # lag-free kinematic plant, linear law: on a straight the errors obey exactly
    # e_d' = V sin(e_theta), e_theta' = Omega = -(k_offset e_d + k_heading e_theta); its 1 cm
    # time, integrated here, is the run's to within the control step's sampling and hold
    # (3 steps; a 5 % error in either gain moves it by 0.23-0.27 s)
    p = resolve_controller("diffdrive", {}).params

    def exact(t, x):
        return [
            SPEED * math.sin(x[1]),
            -(p.k_offset_per_ms * x[0] + p.k_heading_per_s * x[1]),
        ]

    ts = np.arange(0.0, 16.0, 0.001)
    ref = solve_ivp(exact, (0.0, 16.0), [E0, TH0], t_eval=ts, rtol=1e-10, atol=1e-12).y[0]
    t_ref = ts[np.flatnonzero(np.abs(ref) > 0.01)[-1]]
    t_run = trace.time_s[np.flatnonzero(np.abs(trace.offset_m) > 0.01)[-1]]
    assert t_run == pytest.approx(t_ref, abs=3 * CONTROL_DT)
    assert np.all(np.abs(trace.offset_m[trace.time_s >= t_ref + 3 * CONTROL_DT]) < 0.01)


# --- nonlinear law against proportional (thesis 7.2.3) ---------------------------------------


@pytest.mark.parametrize("kind", ["kinematic", "nonlinear3"])
def test_nonlinear_beats_proportional_on_offset_and_overshoot(kind):
    nonlinear = run(kind, "nonlinear", (("g", 0.6), ("k_1", 1.0), ("k_2", 1.0)))
    # the thesis's proportional law (7.14 without a*Omega) with the same g, K_1, K_2
    prop = run(kind, "proportional", (("k_offset_rad_per_m", 0.6), ("k_heading", 0.6)))
    assert iae(nonlinear) < 0.8 * iae(prop)
    assert overshoot_m(nonlinear) < 0.6 * overshoot_m(prop)


@pytest.mark.parametrize("kind", ["kinematic", "nonlinear3"])
def test_nonlinear_law_hunts_at_high_gain(kind):
    hunting = run(kind, "nonlinear", (("g", 2.0),))
    calm = run(kind, "nonlinear", (("g", 0.6),))
    assert sign_changes(hunting.offset_m) >= 2
    assert sign_changes(calm.offset_m) <= 1  # the count separates the two
    # why: at g = 2, g K_1 a / L = 0.95 and the a*Omega feedback multiplies the gain by 20


# --- linearisation of the real controller code against the closed forms ------------------------


def _observation(vehicle, e_d, e_th, speed, delta, s=10.0) -> Observation:
    """The state at (e_d, e_theta) on LINE, moving as the no-slip constraints say for delta."""
    pose = LINE.offset_pose(s, e_d, e_th)
    vw, om = body_velocities(vehicle, speed, delta, 0.0)
    state = VehicleState(
        0.0, pose.x_m, pose.y_m, pose.yaw_rad, speed, vw, om, front_steer_rad=delta
    )
    errors = LINE.errors(pose, s_hint=s)
    return Observation(0.0, state, errors, (), speed, LINE.length_m)


def _rates(ctrl, vehicle, z, speed) -> np.ndarray:
    """(e_d', e_theta') of the lag-free kinematic loop; delta solved from its algebraic loop."""
    if vehicle.layout == "diffdrive":
        cmd = ctrl(_observation(vehicle, z[0], z[1], speed, 0.0))
        assert isinstance(cmd, WheelSpeedCommand)
        r, d = vehicle.wheel_radius_m, vehicle.half_track_m
        vu = 0.5 * r * (cmd.left_wheel_radps + cmd.right_wheel_radps)
        om = 0.5 * r * (cmd.right_wheel_radps - cmd.left_wheel_radps) / d
        vw = 0.0
    else:
        delta = 0.0
        for _ in range(200):  # the nonlinear law reads Omega = V tan(delta) / L: a contraction
            cmd = ctrl(_observation(vehicle, z[0], z[1], speed, delta))
            assert isinstance(cmd, SteerCommand)
            if abs(cmd.front_steer_rad - delta) < 1e-15:
                break
            delta = cmd.front_steer_rad
        vu = speed
        vw, om = body_velocities(vehicle, speed, delta, 0.0)
    th = z[1]
    return np.array([vu * math.sin(th) + vw * math.cos(th), om])


def closed_loop_eigenvalues(name, params, speed, vehicle=V3) -> np.ndarray:
    ctrl = resolve_controller(name, params)
    ctrl.reset(vehicle, LINE)
    h = 1e-6
    jac = np.zeros((2, 2))
    for j in range(2):
        dz = np.zeros(2)
        dz[j] = h
        jac[:, j] = (_rates(ctrl, vehicle, dz, speed) - _rates(ctrl, vehicle, -dz, speed)) / (2 * h)
    return np.sort_complex(np.linalg.eigvals(jac))


@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("lookahead", [0.5, 1.2])
def test_pure_pursuit_linearisation_natural_frequency_and_damping(speed, lookahead):
    eig = closed_loop_eigenvalues("pure_pursuit", {"lookahead_m": lookahead}, speed)
    wn = math.sqrt(2.0) * speed / lookahead
    zeta = 1.0 / math.sqrt(2.0)
    expected = np.sort_complex(
        np.array([complex(-zeta * wn, s * wn * math.sqrt(1 - zeta**2)) for s in (-1, 1)])
    )
    assert np.allclose(eig, expected, rtol=1e-5, atol=1e-6)
    assert np.abs(eig[0]) == pytest.approx(wn, rel=1e-5)
    assert -eig[0].real / np.abs(eig[0]) == pytest.approx(zeta, rel=1e-5)


@pytest.mark.parametrize(
    "name, params",
    [
        ("proportional", {}),
        ("proportional", {"k_offset_rad_per_m": 1.5, "k_heading": 0.3}),
        ("nonlinear", {}),
        ("nonlinear", {"g": 1.2, "k_1": 0.7, "k_2": 1.4}),
        ("stanley", {}),
        ("stanley", {"k_per_s": 4.0, "softening_speed_mps": 0.5}),
    ],
)
@pytest.mark.parametrize("speed", [0.5, 1.5])
def test_steering_linearisations_match_closed_forms(name, params, speed):
    eig = closed_loop_eigenvalues(name, params, speed)
    expected = np.sort_complex(np.roots(char_poly(name, params, speed)).astype(complex))
    assert np.allclose(eig, expected, rtol=1e-5, atol=1e-6)
    assert np.all(eig.real < 0)


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5])
def test_differential_drive_linearisation_matches_closed_form(speed):
    eig = closed_loop_eigenvalues("diffdrive", {}, speed, DD)
    expected = np.sort_complex(np.roots(char_poly("diffdrive", {}, speed)).astype(complex))
    assert np.allclose(eig, expected, rtol=1e-4, atol=1e-4)  # a double pole: sqrt(h) accuracy


def test_differential_drive_feedforward_holds_a_circle_and_without_it_the_offset_is_closed_form():
    r_path = 3.0
    path = make_path({"shape": "circle", "radius_m": r_path}, "test")

    def steady(params):
        plant = make_plant("kinematic", DD, 0.01)
        trace = simulate(
            plant, resolve_controller("diffdrive", params), path, DD,
            duration_s=12.0, control_dt_s=CONTROL_DT, speed_mps=SPEED,
        )  # fmt: skip
        return trace.offset_m[trace.time_s > 9.0]

    assert np.max(np.abs(steady({}))) < 1e-4
    # without feedforward: V / (R - e) = -k_offset e  =>  k e^2 - k R e - V = 0, outer root;
    # k is set here, so the number is this closed form's, not the controller default's
    for k in (2.25, 4.0):  # loop poles s^2 + 3 s + V k: settled to < 1e-5 m after 9 s
        e_ss = (r_path - math.sqrt(r_path**2 + 4 * SPEED / k)) / 2
        got = steady({"feedforward": False, "k_offset_per_ms": k})
        assert got == pytest.approx(e_ss, abs=1e-4)


# --- limits and guards -------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(STEERING))
@pytest.mark.parametrize("speed", [0.0, 1.0])
def test_steer_limits_and_zero_speed(name, speed):
    ctrl = resolve_controller(name, {})
    ctrl.reset(V3, LINE)
    for e_d, e_th in [(5.0, 1.0), (-5.0, -1.0), (0.3, -2.5)]:
        cmd = ctrl(_observation(V3, e_d, e_th, speed, 0.0))
        assert math.isfinite(cmd.front_steer_rad)
        assert abs(cmd.front_steer_rad) <= V3.max_steer_rad
        assert cmd.rear_steer_rad == 0.0
    # steering corrects: left of the path and parallel -> steer right (negative)
    assert ctrl(_observation(V3, 0.1, 0.0, max(speed, 0.5), 0.0)).front_steer_rad < 0.0


def test_diffdrive_wheel_speed_limit_turns_first():
    ctrl = resolve_controller("diffdrive", {"max_wheel_speed_radps": 20.0})
    ctrl.reset(DD, LINE)
    cmd = ctrl(_observation(DD, 3.0, 1.5, 1.5, 0.0))  # huge errors ask a huge yaw rate
    assert max(abs(cmd.left_wheel_radps), abs(cmd.right_wheel_radps)) <= 20.0 + 1e-9
    assert cmd.right_wheel_radps < cmd.left_wheel_radps  # turning right, toward the path


# --- curvature speed regulation ------------------------------------------------------------------

A_LAT, A_ACC, A_DEC, V_MAX = 0.6, 0.5, 1.0, 1.5
EASED_U_TURN = {
    "shape": "composite",
    "segments": [
        {"type": "line", "length_m": 5.0},
        {"type": "clothoid", "length_m": 1.0, "end_curvature_per_m": 1 / 1.5},
        {"type": "arc", "radius_m": 1.5, "turn_deg": 100.0},
        {"type": "clothoid", "length_m": 1.0, "end_curvature_per_m": 0.0},
        {"type": "line", "length_m": 6.0},
    ],
}


def test_curvature_speed_limit_closed_forms():
    circle = make_path({"shape": "circle", "radius_m": 2.0}, "test")
    kw = {"preview_m": 1.0, "max_speed_mps": 5.0, "max_lateral_accel_mps2": 0.5}
    assert curvature_speed_limit(circle, 1.0, **kw) == pytest.approx(1.0)  # sqrt(a R)
    assert curvature_speed_limit(LINE, 1.0, **kw) == 5.0
    assert curvature_speed_limit(circle, 1.0, **kw, min_speed_mps=1.5) == 1.5
    # braking-aware: the nearest curved point d ahead allows sqrt(a R + 2 a_dec d)
    path = make_path(
        {"shape": "composite", "segments": [
            {"type": "line", "length_m": 3.0}, {"type": "arc", "radius_m": 2.0, "turn_deg": 90},
        ]}, "test",
    )  # fmt: skip
    v = curvature_speed_limit(path, 2.0, **{**kw, "preview_m": 2.0}, max_decel_mps2=1.0)
    # (the table ramps curvature up over its first 2 cm node spacing: 0.7 % on v here)
    assert v == pytest.approx(math.sqrt(0.5 * 2.0 + 2 * 1.0 * 1.0), rel=1e-2)
    assert v >= math.sqrt(0.5 * 2.0 + 2 * 1.0 * 1.0)


@cache
def regulated_run():
    path = make_path(EASED_U_TURN, "test")
    ctrl = resolve_controller(
        "speed_regulated",
        {
            "steering": "stanley",
            "max_speed_mps": V_MAX,
            "max_lateral_accel_mps2": A_LAT,
            "max_accel_mps2": A_ACC,
            "max_decel_mps2": A_DEC,
            "preview_m": 2.0,
        },
    )
    plant = make_plant("kinematic", V3, 0.01)
    trace = simulate(plant, ctrl, path, V3, duration_s=25.0, control_dt_s=CONTROL_DT, speed_mps=1.0)
    return path, trace


def test_speed_regulation_respects_lateral_and_longitudinal_bounds():
    path, trace = regulated_run()
    assert trace.stop_reason == "path_end"
    v_cmd = trace.command("speed_mps")
    kappa = np.abs([path.curvature(float(s)) for s in trace.s_m])
    # the command never asks more than the bound allows where the vehicle is
    assert np.all(v_cmd**2 * kappa <= A_LAT * (1 + 1e-9))
    # and its rate stays within the acceleration bounds
    rate = np.diff(v_cmd) / CONTROL_DT
    assert np.max(rate) <= A_ACC + 1e-9 and np.min(rate) >= -A_DEC - 1e-9
    # and, by default, the runner's speed reference jerk bound: an S-curve, no ramp corners
    jerk = np.diff(rate) / CONTROL_DT
    assert np.max(np.abs(jerk)) <= SPEED_REF_MAX_JERK_MPS3 + 1e-9
    assert np.max(np.abs(jerk)) > 0.99 * SPEED_REF_MAX_JERK_MPS3  # the bound is what shapes it
    # the vehicle's own speed too: braking is planned V * speed_lag_s early for the speed loop
    v = trace.state("forward_speed_mps")
    assert np.max(v**2 * kappa) <= 1.005 * A_LAT
    # the bound is active (not met by crawling): on the arc the speed reaches sqrt(a R)
    on_arc = kappa > 1 / 1.5 - 1e-9
    assert np.max(v_cmd[on_arc]) == pytest.approx(math.sqrt(A_LAT * 1.5), rel=1e-3)
    # straights run at the max speed: the command lands on it and holds it, passing it by
    # less than the jerk-limited approach's resolution j dt^2 (a rate step j dt for a step dt)
    assert v_cmd[-1] == pytest.approx(V_MAX)
    assert V_MAX <= np.max(v_cmd) <= V_MAX + SPEED_REF_MAX_JERK_MPS3 * CONTROL_DT**2
    # Stanley holds the front axle on the path; on the arc the CG then runs inside by
    # R - sqrt(R^2 - L^2 + b^2) = 0.164 m (no-slip geometry)
    a, b = V3.cg_to_front_m, V3.cg_to_rear_m
    inside = 1.5 - math.sqrt(1.5**2 - (a + b) ** 2 + b**2)
    assert np.max(np.abs(trace.offset_m)) < inside + 0.01


def test_speed_regulated_defaults_to_the_runner_jerk_bound():
    ctrl = resolve_controller("speed_regulated", {})
    assert ctrl.params.max_jerk_mps3 == SPEED_REF_MAX_JERK_MPS3
    with pytest.raises(InputError, match="max_jerk_mps3"):
        resolve_controller("speed_regulated", {"max_jerk_mps3": 0.0})


@pytest.mark.parametrize("dv", [0.3, 1.8])  # a triangle (dv < a^2 / j = 1) and a trapezoid
def test_s_curve_braking_distance_equals_the_integrated_profile(dv):
    """The jerk-limited deceleration profile integrated on a 20000-cell grid: a rises at j to
    a_peak = min(a, sqrt(j dv)), holds, falls at j; v = v0 - integral a, s = integral v."""
    v0, a, j = 2.0, 1.0, 1.0
    peak = min(a, math.sqrt(j * dv))
    t_ramp = peak / j
    t_hold = (dv - peak * t_ramp) / peak
    n = 20000
    dt = (2 * t_ramp + t_hold) / n
    t = (np.arange(n) + 0.5) * dt
    decel = np.minimum.reduce([j * t, np.full_like(t, peak), j * (2 * t_ramp + t_hold - t)])
    v = v0 - np.cumsum(decel) * dt
    assert v[-1] == pytest.approx(v0 - dv, abs=1e-6)
    distance = float(np.sum(v + 0.5 * decel * dt) * dt)
    expected = s_curve_braking_distance_m(np.array(v0), np.array(v0 - dv), a, j)
    assert float(expected) == pytest.approx(distance, rel=1e-6)


def test_speed_regulator_composes_with_differential_drive():
    circle = make_path({"shape": "circle", "radius_m": 2.0}, "test")
    ctrl = resolve_controller(
        "speed_regulated",
        {"steering": "diffdrive", "max_speed_mps": 1.5, "max_lateral_accel_mps2": 0.5},
    )
    trace = simulate(
        make_plant("kinematic", DD, 0.01), ctrl, circle, DD,
        duration_s=8.0, control_dt_s=CONTROL_DT, speed_mps=1.5,
    )  # fmt: skip
    w = trace.command("left_wheel_radps") + trace.command("right_wheel_radps")
    v = 0.5 * DD.wheel_radius_m * w
    assert v[-1] == pytest.approx(1.0, rel=1e-6)  # sqrt(0.5 * 2)
    assert np.min(np.diff(v)) >= -2.0 * CONTROL_DT - 1e-9  # default decel bound 2 m/s^2


def test_speed_regulated_refuses_bad_inner_parameters():
    from concic.core.errors import InputError

    with pytest.raises(InputError) as info:
        resolve_controller(
            "speed_regulated", {"steering": "nonlinear", "steering_params": {"g": -1}}
        )
    assert info.value.field == "params.steering_params.g"
    with pytest.raises(InputError) as info:
        resolve_controller("speed_regulated", {"steering": "no_such"})
    assert info.value.field == "params.steering"


def test_the_sign_of_the_yaw_rate_term_is_the_one_that_reproduces_the_thesis():
    # equations.md: with the opposite sign on a*Omega neither thesis result holds
    from concic.controllers.base import steer_command
    from concic.controllers.nonlinear import NonlinearController, NonlinearParams

    class FlippedSign(NonlinearController):
        def __call__(self, obs):
            p, e, st = self.params, obs.errors, obs.state
            v, th = st.forward_speed_mps, e.heading_error_rad
            a = self.vehicle.cg_to_front_m
            d0 = math.atan2(-a * st.yaw_rate_radps - v * math.sin(th), v * math.cos(th))
            return steer_command(obs, self.vehicle, p.g * (p.k_1 * d0 - p.k_2 * e.offset_m))

    def flipped(g):
        return simulate(
            make_plant("nonlinear3", V3, PHYSICS_DT["nonlinear3"]),
            FlippedSign(NonlinearParams(g=g)), LINE, V3, duration_s=16.0,
            control_dt_s=CONTROL_DT, speed_mps=SPEED, initial_offset_m=E0,
            initial_heading_error_rad=TH0,
        )  # fmt: skip

    prop = run("nonlinear3", "proportional", ())
    low = flipped(0.6)
    assert iae(low) > iae(prop) and overshoot_m(low) > overshoot_m(prop)
    assert sign_changes(flipped(2.0).offset_m) < 2
