"""Linear 2-DOF / 3-DOF / sixth-order models against closed forms and python-control.

The closed forms are written out here from equations.md ((5.16), A_s, the
steady roll balance), independently of ``concic.dynamics.linear``.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from concic.core.units import GRAVITY_MPS2
from concic.dynamics import linear as lin
from concic.vehicles import PRESETS

STEERED = ("concic3", "tricycle", "car_us", "car_os")


def _poly_516(v, speed):
    """(5.16) times M I_z V^2, from equations.md."""
    m, i_z = v.mass_kg, v.yaw_inertia_kgm2
    a, b, wb = v.cg_to_front_m, v.cg_to_rear_m, v.wheelbase_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    return np.array(
        [
            m * i_z * speed**2,
            i_z * speed * (c_f + c_r) + m * speed * (a * a * c_f + b * b * c_r),
            c_f * c_r * wb**2 + m * speed**2 * (b * c_r - a * c_f),
        ]
    )


@pytest.mark.parametrize("name", STEERED)
@pytest.mark.parametrize("speed", [0.5, 1.0, 5.0, 20.0, 45.0])
def test_2dof_characteristic_polynomial_is_516(name, speed):
    v = PRESETS[name]
    a_mat, _ = lin.linear2(v, speed)
    expected = _poly_516(v, speed)
    assert_allclose(np.poly(a_mat) * expected[0], expected, rtol=1e-10)
    assert_allclose(lin.characteristic_polynomial_2dof(v, speed), expected, rtol=1e-12)


def test_concic3_eigenvalues_at_1mps():
    """vehicles.md: -46.70 and -62.34 1/s."""
    eig = np.sort(np.linalg.eigvals(lin.linear2(PRESETS["concic3"], 1.0)[0]).real)
    assert_allclose(eig, [-62.34, -46.70], atol=0.005)


@pytest.mark.parametrize("name", STEERED)
@pytest.mark.parametrize("speed", [1.0, 10.0, 30.0])
def test_eigenvalues_are_roots_of_516(name, speed):
    v = PRESETS[name]
    c2, c1, c0 = _poly_516(v, speed)
    disc = complex(c1 * c1 - 4 * c2 * c0)
    roots = np.array([(-c1 + np.sqrt(disc)) / (2 * c2), (-c1 - np.sqrt(disc)) / (2 * c2)])
    eig = np.linalg.eigvals(lin.linear2(v, speed)[0])
    assert_allclose(np.sort_complex(eig), np.sort_complex(roots), rtol=1e-9)


def test_neutral_steer_eigenvalues_are_velocity_and_yaw_constants():
    """a C_f = b C_r decouples (5.24)-(5.26): lambda_v and lambda_y, both ~ 1/V."""
    v = PRESETS["concic3"].replace(cg_to_front_m=0.40, cg_to_rear_m=0.40)
    for speed in (0.5, 1.0, 2.0):
        lam_v = -(7000.0) / (150.0 * speed)
        lam_y = -(0.16 * 3500 * 2) / (18.0 * speed)
        eig = np.sort(np.linalg.eigvals(lin.linear2(v, speed)[0]).real)
        assert_allclose(eig, np.sort([lam_v, lam_y]), rtol=1e-12)
        # yaw number (5.35) = M L^2 / (4 I_z) for a = b, C_f = C_r
        assert lam_y / lam_v == pytest.approx(150.0 * 0.8**2 / (4 * 18.0))


def test_car_os_unstable_above_critical_speed():
    v = PRESETS["car_os"]
    v_crit = math.sqrt(-1.0 / v.stability_factor_s2_per_m2)
    below = np.linalg.eigvals(lin.linear2(v, 0.98 * v_crit)[0]).real.max()
    above = np.linalg.eigvals(lin.linear2(v, 1.02 * v_crit)[0]).real.max()
    assert below < 0 < above


@pytest.mark.parametrize(
    ("name", "speeds"),
    [
        ("concic3", [0.5, 1.0, 2.0]),
        ("tricycle", [0.5, 1.0, 2.0]),
        ("car_us", [10.0, 30.06, 40.0]),
        ("car_os", [10.0, 30.0, 45.0]),
    ],
)
def test_steady_yaw_rate_gain(name, speeds):
    """(V/L)/(1 + A_s V^2) against python-control's DC gain, 2-DOF and 3-DOF."""
    v = PRESETS[name]
    m, wb = v.mass_kg, v.wheelbase_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    a_s = m * (v.cg_to_rear_m * c_r - v.cg_to_front_m * c_f) / (wb**2 * c_f * c_r)
    for speed in speeds:
        expected = (speed / wb) / (1.0 + a_s * speed**2)
        for ss in (lin.linear2_ss(v, speed), lin.linear3_ss(v, speed), lin.linear6_ss(v, speed)):
            gain = control.dcgain(ss[ss.output_labels.index("yaw_rate_radps"), 0])
            assert gain == pytest.approx(expected, rel=1e-9)
        assert lin.steady_yaw_rate_gain(v, speed) == pytest.approx(expected, rel=1e-12)


def test_characteristic_speed_halves_the_kinematic_yaw_gain():
    v = PRESETS["car_us"]
    speed = 30.06
    ss = lin.linear2_ss(v, speed)
    gain = control.dcgain(ss[ss.output_labels.index("yaw_rate_radps"), 0])
    assert gain == pytest.approx(0.5 * speed / v.wheelbase_m, rel=1e-3)


@pytest.mark.parametrize("name", STEERED)
def test_steady_left_turn_rolls_the_body_out(name):
    """equations.md: phi > 0 toward +W, so in a steady left turn phi < 0.

    Steady roll balance of (4.43): (M_s g h - K_phi) phi = M_s h a_y.
    """
    v = PRESETS[name]
    speed = v.nominal_speed_mps
    ss = lin.linear3_ss(v, speed)
    outs = ss.output_labels
    g = control.dcgain(ss)  # per radian of front steer (left)
    yaw, roll, a_y = (
        g[outs.index(k)] for k in ("yaw_rate_radps", "roll_rad", "lateral_accel_mps2")
    )
    assert yaw > 0 and a_y > 0
    assert roll < 0
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    assert roll == pytest.approx(ms_h * a_y / (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad))
    assert a_y == pytest.approx(speed * yaw)  # steady: a_y = V Omega


def test_3dof_reduces_to_2dof_without_sprung_coupling():
    """With h = 0 the roll mode decouples and the lateral-yaw block is the 2-DOF model."""
    v = PRESETS["car_us"].replace(roll_arm_m=0.0)
    a3, b3 = lin.linear3(v, 20.0)
    a2, b2 = lin.linear2(v, 20.0)
    assert_allclose(a3[:2, :2], a2, rtol=1e-12)
    assert_allclose(b3[:2], b2, rtol=1e-12)
    assert_allclose(a3[:2, 2:], 0.0, atol=1e-12)


def test_roll_mode_is_the_common_factor_for_concic3():
    """The 3-DOF poles are the 2-DOF poles plus, nearly, the roots of F(s) (5.18)."""
    v = PRESETS["concic3"]
    eig3 = np.linalg.eigvals(lin.linear3(v, 1.0)[0])
    eig2 = np.linalg.eigvals(lin.linear2(v, 1.0)[0])
    f_roots = np.roots(
        [
            v.roll_inertia_kgm2,
            v.roll_damping_nms_per_rad,
            v.roll_stiffness_nm_per_rad - v.sprung_mass_kg * GRAVITY_MPS2 * v.roll_arm_m,
        ]
    )
    for lam in np.concatenate([eig2, f_roots]):
        assert np.min(np.abs(eig3 - lam)) < 0.2 * abs(lam)


def test_steer_lag_adds_poles_at_minus_one_over_tau():
    v = PRESETS["concic3"]
    a6, _ = lin.linear6(v, 1.0)
    eig6 = np.linalg.eigvals(a6)
    eig3 = np.linalg.eigvals(lin.linear3(v, 1.0)[0])
    expected = np.concatenate([eig3, [-1 / v.steer_lag_s] * 2])
    assert_allclose(np.sort_complex(eig6), np.sort_complex(expected), rtol=1e-6)


@pytest.mark.parametrize("speed", [0.2, 1.0, 2.0])
def test_steer_modes(speed):
    """Steady turn of the 2-DOF model with both axles steered (equations.md):
    moments a F_f = b F_r and forces F_f + F_r = M V Omega give F_f = M V Omega b / L,
    F_r = M V Omega a / L; subtracting the two slip equations,
    (delta_f - delta_r) - L Omega / V = M V Omega (b / C_f - a / C_r) / L, so
    Omega = (V / L) (delta_f - delta_r) / (1 + A_s V^2) exactly: 2 (V / L) / (1 + A_s V^2)
    per radian of counter-phase steer."""
    v = PRESETS["concic3"]
    ss = lin.linear2_ss(v, speed, "counter")
    gain = control.dcgain(ss[ss.output_labels.index("yaw_rate_radps"), 0])
    a_s = v.stability_factor_s2_per_m2
    assert gain == pytest.approx(2 * speed / v.wheelbase_m / (1 + a_s * speed**2), rel=1e-9)
    # in phase: the vehicle crabs, Omega = 0 steady for a = b (neutral)
    neutral = v.replace(cg_to_front_m=0.4, cg_to_rear_m=0.4)
    ss = lin.linear2_ss(neutral, speed, "both")
    g = control.dcgain(ss)
    assert g[ss.output_labels.index("yaw_rate_radps")] == pytest.approx(0.0, abs=1e-12)
    # Omega = 0 and zero slip at both axles: V_w = V delta
    assert g[ss.output_labels.index("lateral_speed_mps")] == pytest.approx(speed, rel=1e-9)


def test_disturbance_matrix_matches_force_balance():
    v = PRESETS["car_us"]
    e2 = lin.disturbance_matrix(v, roll=False)
    assert_allclose(e2, np.diag([1 / v.mass_kg, 1 / v.yaw_inertia_kgm2]))
    # 3-DOF: a lateral force F at the CG gives M A_w + M_s h p' = F, M_s h A_w + I_x p' = 0.
    e3 = lin.disturbance_matrix(v, roll=True)
    ms_h, m, i_x = v.sprung_mass_kg * v.roll_arm_m, v.mass_kg, v.roll_inertia_kgm2
    a_w, p_dot = e3[0, 0], e3[2, 0]
    assert m * a_w + ms_h * p_dot == pytest.approx(1.0)
    assert ms_h * a_w + i_x * p_dot == pytest.approx(0.0, abs=1e-15)


def test_linear_models_refuse_zero_speed():
    with pytest.raises(ValueError):
        lin.linear2(PRESETS["concic3"], 0.0)
