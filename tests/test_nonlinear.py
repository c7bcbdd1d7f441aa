"""Nonlinear models of chapter 4: linearisation, loads, wheels, casters, kinematic limit.

Jacobians are central finite differences of the nonlinear right-hand sides at
a constant-speed straight-line operating point; the reference is the linear
model of ``concic.dynamics.linear`` (itself checked against (5.16) and DC
gains in test_linear.py). Rolling resistance is set to zero there: the linear
models assume no longitudinal force, and with f_r = 0 straight coasting is an
exact equilibrium.
"""

from __future__ import annotations

import itertools
import math

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from concic.core.units import GRAVITY_MPS2
from concic.dynamics import kinematic as kin
from concic.dynamics import linear as lin
from concic.dynamics import nonlinear as nl
from concic.dynamics.constraints import lateral_residuals, no_slip_residuals
from concic.vehicles import PRESETS

STEERED = ("concic3", "tricycle", "car_us", "car_os")
LAT2 = [nl.I_VW, nl.I_OMEGA]
LAT3 = [nl.I_VW, nl.I_OMEGA, nl.I_P, nl.I_PHI]


def _jacobians(f, x0, u0, rel=1e-6):
    x0, u0 = np.asarray(x0, float), np.asarray(u0, float)
    jx = np.zeros((len(x0), len(x0)))
    ju = np.zeros((len(x0), len(u0)))
    for i in range(len(x0)):
        h = rel * max(1.0, abs(x0[i]))
        e = np.zeros_like(x0)
        e[i] = h
        jx[:, i] = (f(x0 + e, u0) - f(x0 - e, u0)) / (2 * h)
    for i in range(len(u0)):
        e = np.zeros_like(u0)
        e[i] = rel
        ju[:, i] = (f(x0, u0 + e) - f(x0, u0 - e)) / (2 * rel)
    return jx, ju


def _steered_columns(v, b_lin):
    """Linear B restricted to the axles the layout steers (the others get 0 in the model)."""
    cols = b_lin.copy()
    if "rear" not in v.steered_axles:
        cols[:, 1] = 0.0
    return cols


def _no_roll_resistance(name):
    return PRESETS[name].replace(rolling_resistance=0.0)


def _scale(a_lin):
    return np.max(np.abs(a_lin))


@pytest.mark.parametrize("name", STEERED)
@pytest.mark.parametrize("speed_factor", [1.0, 2.0])
def test_bicycle2_jacobian_is_linear2(name, speed_factor):
    v = _no_roll_resistance(name)
    speed = v.nominal_speed_mps * speed_factor
    p = nl.BicycleParams(v)
    x0 = np.zeros(6)
    x0[nl.I_VU] = speed
    jx, ju = _jacobians(lambda x, u: nl.bicycle2(0.0, x, u, p), x0, np.zeros(6))
    a2, b2 = lin.linear2(v, speed)
    assert_allclose(jx[np.ix_(LAT2, LAT2)], a2, rtol=1e-6, atol=1e-7 * _scale(a2))
    assert_allclose(ju[LAT2, :2], b2, rtol=1e-6, atol=1e-7 * _scale(b2))
    # Forward speed decouples from the lateral states at this point.
    assert_allclose(jx[nl.I_VU, LAT2], 0.0, atol=1e-6)


@pytest.mark.parametrize("name", STEERED)
def test_bicycle3_jacobian_is_linear3(name):
    v = _no_roll_resistance(name)
    speed = v.nominal_speed_mps
    p = nl.BicycleParams(v)
    x0 = np.zeros(8)
    x0[nl.I_VU] = speed
    jx, ju = _jacobians(lambda x, u: nl.bicycle3(0.0, x, u, p), x0, np.zeros(6))
    a3, b3 = lin.linear3(v, speed)
    assert_allclose(jx[np.ix_(LAT3, LAT3)], a3, rtol=1e-6, atol=1e-7 * _scale(a3))
    assert_allclose(ju[LAT3, :2], b3, rtol=1e-6, atol=1e-7 * _scale(b3))
    # The disturbance inputs enter as linear.disturbance_matrix says.
    assert_allclose(ju[LAT3, 4:6], lin.disturbance_matrix(v, True), rtol=1e-6, atol=1e-12)


def _four_wheel_point(p, speed):
    names = nl.four_wheel_state_names(p)
    x0 = np.zeros(len(names))
    x0[nl.I_VU] = speed
    for k, i in enumerate(p.spinning):
        x0[8 + k] = speed / p.radius_m[i]  # rolling without slip
    return x0, np.zeros(len(nl.four_wheel_input_names(p)))


@pytest.mark.parametrize("name", STEERED)
def test_four_wheel_without_wheel_inertia_jacobian_is_linear3(name):
    v = _no_roll_resistance(name)
    speed = v.nominal_speed_mps
    p = nl.FourWheelParams(v, wheel_inertia=False)
    x0, u0 = _four_wheel_point(p, speed)
    jx, ju = _jacobians(lambda x, u: nl.four_wheel(0.0, x, u, p), x0, u0)
    a3, b3 = lin.linear3(v, speed)
    assert_allclose(jx[np.ix_(LAT3, LAT3)], a3, rtol=1e-6, atol=1e-7 * _scale(a3))
    b_expected = _steered_columns(v, b3)
    assert_allclose(ju[LAT3, :2], b_expected, rtol=1e-6, atol=1e-7 * _scale(b3))


@pytest.mark.parametrize("name", STEERED)
def test_four_wheel_with_wheel_inertia_jacobian(name):
    """Equals linear3, plus the one physical term the bicycle cannot have.

    A spinning wheel off the centre line (y_i != 0) has longitudinal slip when
    the body yaws, ``kappa_i = (r omega_i - (V - y_i Omega)) / sqrt(V^2 + v_eps^2)``,
    so its slip force adds a yaw damping
    ``dOmega'/dOmega = -sum(C_x,i y_i^2) / (I_z sqrt(V^2 + v_eps^2))``.
    It vanishes on concic3, whose wheels are on the centre line.
    """
    v = _no_roll_resistance(name)
    speed = v.nominal_speed_mps
    p = nl.FourWheelParams(v, wheel_inertia=True)
    x0, u0 = _four_wheel_point(p, speed)
    jx, ju = _jacobians(lambda x, u: nl.four_wheel(0.0, x, u, p), x0, u0)
    a3, b3 = lin.linear3(v, speed)
    opts = p.tyre
    wheels = [w for w in v.wheels() if not w.caster]
    c_x = [opts.longitudinal_stiffness_ratio * w.cornering_stiffness_n_per_rad for w in wheels]
    damping = -sum(c * w.y_m**2 for c, w in zip(c_x, wheels, strict=True)) / (
        v.yaw_inertia_kgm2 * math.hypot(speed, opts.longitudinal_slip_speed_mps)
    )
    expected = a3.copy()
    expected[1, 1] += damping
    if name == "concic3":
        assert damping == 0.0
    else:
        assert abs(damping) > 1e-3 * abs(a3[1, 1])  # the term is real, not rounding
    assert_allclose(jx[np.ix_(LAT3, LAT3)], expected, rtol=1e-6, atol=1e-7 * _scale(a3))
    assert_allclose(ju[LAT3, :2], _steered_columns(v, b3), rtol=1e-6, atol=1e-7 * _scale(b3))


def test_four_wheel_concic3_reduces_to_bicycle3_anywhere():
    """Free casters carry no side force, so with f_r = 0 the body rates are the bicycle's."""
    v = _no_roll_resistance("concic3")
    p4 = nl.FourWheelParams(v, wheel_inertia=False)
    pb = nl.BicycleParams(v)
    rng = np.random.default_rng(7)
    n4 = len(nl.four_wheel_state_names(p4))
    for _ in range(20):
        xb = np.concatenate([rng.normal(size=3), [rng.uniform(0.3, 2.0)], rng.normal(0, 0.2, 4)])
        ub = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.normal(0, 50, 2), rng.normal(0, 5, 2)])
        x4 = np.concatenate([xb, rng.uniform(-0.3, 0.3, n4 - 8)])  # any caster angles
        # four_wheel takes torques per driven wheel (front, rear units), the bicycle forces.
        u4 = np.concatenate([ub[:2], ub[2:4] * v.wheel_radius_m, ub[4:]])
        assert_allclose(nl.four_wheel(0.0, x4, u4, p4)[:8], nl.bicycle3(0.0, xb, ub, pb), atol=1e-9)


def test_car_loads_are_412_413_under_acceleration():
    v = PRESETS["car_us"]
    p = nl.FourWheelParams(v, wheel_inertia=False)
    x0, u0 = _four_wheel_point(p, 15.0)
    u0[2:4] = 800.0  # rear-wheel drive torques (N m)
    dx = nl.four_wheel(0.0, x0, u0, p)
    out = nl.four_wheel_outputs(0.0, x0, u0, p)
    a_u = dx[nl.I_VU]  # straight: V_w Omega = 0
    assert a_u > 0
    w, wb, h = v.weight_n, v.wheelbase_m, v.cg_height_m
    front = w * v.cg_to_rear_m / wb - w * a_u * h / (GRAVITY_MPS2 * wb)
    rear = w * v.cg_to_front_m / wb + w * a_u * h / (GRAVITY_MPS2 * wb)
    loads = out["wheel_load_n"]
    assert sum(loads[:2]) == pytest.approx(front, rel=1e-12)
    assert sum(loads[2:]) == pytest.approx(rear, rel=1e-12)
    assert loads[0] == pytest.approx(loads[1])  # no lateral transfer, as in the thesis
    # Newton along U: drive minus rolling resistance f_r N over all wheels.
    traction = 2 * 800.0 / v.wheel_radius_m
    assert v.mass_kg * a_u == pytest.approx(traction - v.rolling_resistance * w, rel=1e-9)


def test_spin_at_standstill_accelerates_at_torque_over_inertia():
    """(4.14)/(4.17) with no slip yet: J omega' = T."""
    v = PRESETS["concic3"]
    p = nl.FourWheelParams(v, wheel_inertia=True)
    x0, u0 = _four_wheel_point(p, 0.0)
    u0[2] = 0.5  # front unit torque
    dx = nl.four_wheel(0.0, x0, u0, p)
    assert dx[8] == pytest.approx(0.5 / v.wheel_inertia_kgm2)
    assert dx[9] == 0.0
    assert dx[nl.I_VU] == 0.0  # no slip force yet, and nothing moves


def _hold_speed(f, params, speed, steer, n_force_inputs):
    """Closed loop for a steady turn: drive force proportional to the speed error."""

    def rhs(t, x):
        force = 5000.0 * params.vehicle.mass_kg * (speed - x[nl.I_VU])
        u = [*steer, *([force / n_force_inputs] * n_force_inputs), 0.0, 0.0]
        return f(t, x, u, params)

    return rhs


def test_steady_left_turn_of_bicycle3_rolls_out():
    """equations.md: in a steady left turn the body leans out, phi < 0.

    Steady (4.29): (M_s g h - K_phi) phi = M_s h a_y with a_y = V Omega.
    """
    v = PRESETS["concic3"]
    p = nl.BicycleParams(v)
    x0 = np.zeros(8)
    x0[nl.I_VU] = 1.0
    delta = 0.1
    rhs = _hold_speed(nl.bicycle3, p, 1.0, (delta, 0.0), 2)
    sol = solve_ivp(rhs, (0, 4.0), x0, method="LSODA", rtol=1e-9, atol=1e-12)
    x = sol.y[:, -1]
    om, phi, vu = x[nl.I_OMEGA], x[nl.I_PHI], x[nl.I_VU]
    assert om > 0  # left turn
    assert phi < 0
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    expected = ms_h * vu * om / (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad)
    assert phi == pytest.approx(expected, rel=1e-3)
    # yaw rate at the linear steady gain up to the linearisation's second-order terms
    # (1 - cos delta, tan and atan of the slips): relative error <= delta^2 = 1e-2 (measured
    # 2.7e-3; the same bound test_compare's steer sweep shows)
    assert om == pytest.approx(delta * lin.steady_yaw_rate_gain(v, 1.0), rel=delta**2)


def test_caster_settles_with_its_contact_rolling_along_the_heading():
    """In a steady turn gamma' = 0: the contact, trail behind the pivot, has no side slip."""
    v = PRESETS["concic3"]
    p = nl.FourWheelParams(v, wheel_inertia=False)
    x0, _ = _four_wheel_point(p, 1.0)
    torque_share = 2  # front and rear drive units

    def rhs(t, x):
        force = 5000.0 * v.mass_kg * (1.0 - x[nl.I_VU])
        u = [0.2, -0.1, *([force * v.wheel_radius_m / torque_share] * 2), 0.0, 0.0]
        return nl.four_wheel(t, x, u, p)

    sol = solve_ivp(rhs, (0, 5.0), x0, method="LSODA", rtol=1e-9, atol=1e-12)
    x = sol.y[:, -1]
    vu, vw, om = x[nl.I_VU], x[nl.I_VW], x[nl.I_OMEGA]
    assert om > 0.2
    trail = v.caster_trail_m
    for k, i in enumerate(p.casters):
        gamma = x[8 + k]
        pivot = np.array([vu - p.y_m[i] * om, vw + p.x_m[i] * om])
        heading = np.array([math.cos(gamma), math.sin(gamma)])
        normal = np.array([-math.sin(gamma), math.cos(gamma)])
        # contact velocity = pivot velocity + Omega z x (-trail heading)
        contact = pivot - trail * om * normal
        assert contact @ normal == pytest.approx(0.0, abs=1e-7)
        assert contact @ heading > 0  # trailing, not flipped


def test_no_slip_residuals_vanish_on_kinematic_motion():
    v = PRESETS["concic3"]
    rng = np.random.default_rng(3)
    for _ in range(10):
        speed = rng.uniform(0.1, 2.0)
        d_f, d_r = rng.uniform(-0.6, 0.6, 2)
        vw, om = kin.body_velocities(v, speed, d_f, d_r)
        assert_allclose(lateral_residuals(v, speed, vw, om, d_f, d_r), 0.0, atol=1e-12)
        w_f = speed / (v.wheel_radius_m * math.cos(d_f))
        w_r = speed / (v.wheel_radius_m * math.cos(d_r))
        res = no_slip_residuals(v, speed, vw, om, d_f, d_r, w_f, w_r)
        assert_allclose(res, 0.0, atol=1e-12)
    # and not on a sliding one
    assert abs(lateral_residuals(v, 1.0, 0.1, 0.0, 0.0, 0.0)[0]) == pytest.approx(0.1)


def _steer(t):
    s = math.sin(1.5 * t)
    return 0.15 * s, -0.05 * s


def _dynamic_vs_kinematic(factor):
    """Max position error against the kinematic model and max no-slip residual."""
    base = _no_roll_resistance("concic3")
    v = base.replace(
        cornering_stiffness_front_n_per_rad=base.cornering_stiffness_front_n_per_rad * factor,
        cornering_stiffness_rear_n_per_rad=base.cornering_stiffness_rear_n_per_rad * factor,
    )
    p = nl.BicycleParams(v)
    x0 = np.zeros(6)
    x0[nl.I_VU] = 1.0

    def rhs(t, x):
        return nl.bicycle2(t, x, [*_steer(t), 0.0, 0.0, 0.0, 0.0], p)

    t_end = 4.0
    with np.errstate(over="ignore"):  # Radau's numerical Jacobian probes the pose columns hard
        dyn = solve_ivp(
            rhs, (0, t_end), x0, method="Radau", rtol=1e-10, atol=1e-12, dense_output=True
        )

    def kin_rhs(t, pose):
        vu = dyn.sol(t)[nl.I_VU]  # the kinematic model rides at the dynamic model's speed
        vw, om = kin.body_velocities(v, vu, *_steer(t))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return [vu * c - vw * s, vu * s + vw * c, om]

    ts = np.linspace(0, t_end, 81)
    ref = solve_ivp(kin_rhs, (0, t_end), [0, 0, 0], t_eval=ts, rtol=1e-11, atol=1e-13)
    xs = dyn.sol(ts)
    pos_err = np.max(np.hypot(xs[0] - ref.y[0], xs[1] - ref.y[1]))
    res = max(
        np.max(np.abs(lateral_residuals(v, *xs[3:6, k], *_steer(t)))) for k, t in enumerate(ts)
    )
    return pos_err, res


def test_dynamic_bicycle_converges_to_kinematic_as_stiffness_grows():
    factors = [1.0, 10.0, 100.0, 1000.0]
    errs, residuals = zip(*(_dynamic_vs_kinematic(k) for k in factors), strict=True)
    assert all(b < a for a, b in itertools.pairwise(errs)), errs
    assert all(b < a for a, b in itertools.pairwise(residuals)), residuals
    # First order in 1/C: each decade of stiffness takes off one decade of error.
    for series in (errs, residuals):
        ratios = np.array(series[:-1]) / np.array(series[1:])
        assert np.all((ratios > 8.0) & (ratios < 12.0)), ratios
    assert errs[0] > 1e-3  # the soft tyre really does slip (the test can fail)


@pytest.mark.parametrize("roll", [True, False])
def test_python_control_linearize_agrees(roll):
    """The same check through python-control's own linearize on the I/O-system views."""
    v = _no_roll_resistance("car_us")
    speed = 25.0
    p = nl.BicycleParams(v)
    sys_ = nl.bicycle_iosystem(p, roll)
    x0 = np.zeros(sys_.nstates)
    x0[nl.I_VU] = speed
    lin_sys = control.linearize(sys_, x0, np.zeros(sys_.ninputs))
    idx = LAT3 if roll else LAT2
    a_ref, b_ref = (lin.linear3 if roll else lin.linear2)(v, speed)
    assert_allclose(lin_sys.A[np.ix_(idx, idx)], a_ref, rtol=1e-4, atol=1e-6 * _scale(a_ref))
    assert_allclose(lin_sys.B[idx, :2], b_ref, rtol=1e-4, atol=1e-6 * _scale(b_ref))
    p4 = nl.FourWheelParams(v, wheel_inertia=False)
    sys4 = nl.four_wheel_iosystem(p4)
    x4, u4 = _four_wheel_point(p4, speed)
    lin4 = control.linearize(sys4, x4, u4)
    a3, _ = lin.linear3(v, speed)
    assert_allclose(lin4.A[np.ix_(LAT3, LAT3)], a3, rtol=1e-4, atol=1e-6 * _scale(a3))


def _skid_state(n, speed=2.0):
    x = np.zeros(n)
    x[nl.I_VU] = speed
    x[nl.I_VW] = 0.3
    x[nl.I_OMEGA] = -0.5
    return x


def test_friction_limit_option_bicycle():
    """|F_y| <= mu N in a skid, consistent with the loads and Newton along U."""
    v = PRESETS["concic3"]
    sat = nl.BicycleParams(v, tyre=nl.TyreOptions(saturate_lateral=True))
    lin_tyre = nl.BicycleParams(v)
    x = _skid_state(8)
    u = np.array([0.6, -0.4, 30.0, 30.0, 0.0, 0.0])
    out = nl.bicycle3_outputs(0.0, x, u, sat)
    loads, forces, slips = (
        np.array(out[k]) for k in ("wheel_load_n", "lateral_force_n", "slip_angle_rad")
    )
    mu = v.tyre_friction_coefficient
    stiff = np.array([v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad])
    assert np.all(np.abs(stiff * slips) > mu * loads)  # the linear tyres would exceed friction
    assert_allclose(np.abs(forces), mu * loads, rtol=1e-12)
    assert np.all(np.sign(forces) == np.sign(slips))
    # Newton along U with these forces, and the loads (4.12)-(4.13) at that a_u.
    dx = nl.bicycle3(0.0, x, u, sat)
    a_u = dx[nl.I_VU] - x[nl.I_VW] * x[nl.I_OMEGA]
    deltas = np.array(u[:2])
    roll = np.tanh(np.array(out["wheel_speed_radps"]) * v.wheel_radius_m / 0.01)
    fx = u[2:4] - v.rolling_resistance * loads * roll
    f_u = np.sum(fx * np.cos(deltas) - forces * np.sin(deltas))
    assert v.mass_kg * a_u == pytest.approx(f_u, rel=1e-9)
    k = v.mass_kg * v.cg_height_m / v.wheelbase_m
    assert loads[0] == pytest.approx(v.weight_n * v.cg_to_rear_m / v.wheelbase_m - k * a_u)
    # In the linear range the option changes nothing.
    x_small = np.zeros(8)
    x_small[nl.I_VU] = 1.0
    u_small = np.array([0.02, 0.0, 5.0, 5.0, 0.0, 0.0])
    assert_allclose(
        nl.bicycle3(0.0, x_small, u_small, sat), nl.bicycle3(0.0, x_small, u_small, lin_tyre)
    )


def test_friction_limit_option_four_wheel():
    v = PRESETS["car_us"]
    p = nl.FourWheelParams(v, wheel_inertia=False, tyre=nl.TyreOptions(saturate_lateral=True))
    n = len(nl.four_wheel_state_names(p))
    x = _skid_state(n, speed=15.0)
    x[nl.I_VW] = 3.0
    u = np.array([0.4, 0.0, 100.0, 100.0, 0.0, 0.0])
    out = nl.four_wheel_outputs(0.0, x, u, p)
    loads, forces = np.array(out["wheel_load_n"]), np.array(out["lateral_force_n"])
    mu = v.tyre_friction_coefficient
    assert np.all(np.abs(forces) <= mu * loads * (1 + 1e-12))
    assert np.any(np.isclose(np.abs(forces), mu * loads, rtol=1e-12))
    assert sum(loads) == pytest.approx(v.weight_n)
