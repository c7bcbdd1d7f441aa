"""Chapter 5 characterisation: closed forms, python-control cross-checks, CLI contract."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from concic.analysis.characterize import characterize, path_loop_bandwidth_radps
from concic.cli import main
from concic.core.units import GRAVITY_MPS2
from concic.vehicles import PRESETS

KEYS = {
    "vehicle",
    "speed_mps",
    "roll_number",
    "stability_factor_s2_per_m2",
    "steer_class",
    "velocity_constant_per_s",
    "yaw_eigenvalue_per_s",
    "yaw_number",
    "eigenvalues_2dof",
    "eigenvalues_3dof",
    "transfer_functions",
    "recommended_model",
}


def run_json(capsys, *argv) -> dict:
    assert main(["characterize", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def poly_5_16(v, speed):
    """(5.16) times M I_z V^2, written out here from equations.md."""
    m, i_z, a, b = v.mass_kg, v.yaw_inertia_kgm2, v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    return [
        m * i_z * speed**2,
        i_z * speed * (c_f + c_r) + m * speed * (a * a * c_f + b * b * c_r),
        c_f * c_r * (a + b) ** 2 + m * speed**2 * (b * c_r - a * c_f),
    ]


def test_concic3_numbers_match_vehicles_md(capsys):
    data = run_json(capsys, "--vehicle", "concic3", "--speed", "1")
    assert KEYS <= set(data)
    assert "characteristic_speed_mps" in data and "critical_speed_mps" not in data
    assert data["roll_number"] == pytest.approx(0.1499, abs=1e-4)
    assert data["stability_factor_s2_per_m2"] == pytest.approx(2.68e-3, rel=1e-3)
    assert data["steer_class"] == "understeer"
    eig = [re for re, im in data["eigenvalues_2dof"]]
    assert eig == pytest.approx([-62.34, -46.70], abs=0.01)  # vehicles.md, sorted ascending


def test_oversteer_reports_critical_speed(capsys):
    data = run_json(capsys, "--vehicle", "car_os", "--speed", "20")
    assert "critical_speed_mps" in data and "characteristic_speed_mps" not in data
    assert data["critical_speed_mps"] == pytest.approx(50.5, abs=0.1)  # vehicles.md
    assert data["steer_class"] == "oversteer"


@pytest.mark.parametrize("name,speed", [("concic3", 0.7), ("car_us", 25.0), ("car_os", 30.0)])
def test_eigenvalues_match_5_16_and_transfer_function_poles(name, speed):
    v = PRESETS[name]
    c = characterize(v, speed)
    roots = sorted(np.roots(poly_5_16(v, speed)), key=lambda z: (z.real, z.imag))
    got2 = [complex(re, im) for re, im in c.eigenvalues_2dof]
    assert np.allclose(got2, roots, rtol=1e-9)
    # The 3-DOF eigenvalues are the poles of every 3-DOF transfer function.
    got3 = np.array([complex(re, im) for re, im in c.eigenvalues_3dof])
    for outs in c.transfer_functions.values():
        for entry in outs.values():
            den_roots = np.roots(entry["3dof"]["den"])
            assert np.allclose(np.sort_complex(den_roots), np.sort_complex(got3), rtol=1e-7)
    assert all(a <= b for a, b in zip(c.eigenvalues_3dof, c.eigenvalues_3dof[1:], strict=False))


def test_neutral_steer_eigenvalues_are_velocity_constant_and_yaw_eigenvalue():
    base = PRESETS["concic3"]
    # a C_f = b C_r makes the 2-DOF A triangular (5.24)-(5.25).
    neutral = base.replace(
        cornering_stiffness_rear_n_per_rad=base.cg_to_front_m
        * base.cornering_stiffness_front_n_per_rad
        / base.cg_to_rear_m
    )
    speed = 1.3
    c = characterize(neutral, speed)
    eig = sorted(re for re, _ in c.eigenvalues_2dof)
    assert eig == pytest.approx(sorted([c.velocity_constant_per_s, c.yaw_eigenvalue_per_s]))
    m = neutral.mass_kg
    c_f = neutral.cornering_stiffness_front_n_per_rad
    c_r = neutral.cornering_stiffness_rear_n_per_rad
    assert c.velocity_constant_per_s == pytest.approx(-(c_f + c_r) / (m * speed))
    assert c.yaw_number == pytest.approx(c.yaw_eigenvalue_per_s / c.velocity_constant_per_s)


def test_yaw_number_symmetric_closed_form():
    v = PRESETS["concic3"].replace(cg_to_front_m=0.4, cg_to_rear_m=0.4)  # a = b, C_f = C_r
    c = characterize(v, 1.0)
    assert c.yaw_number == pytest.approx(v.mass_kg * v.wheelbase_m**2 / (4 * v.yaw_inertia_kgm2))


@pytest.mark.parametrize("name,speed", [("concic3", 1.0), ("car_us", 20.0), ("tricycle", 1.5)])
def test_dc_gains_closed_forms(name, speed):
    v = PRESETS[name]
    tfs = characterize(v, speed).transfer_functions
    front = tfs["front_steer_rad"]
    yaw = (speed / v.wheelbase_m) / (1 + v.stability_factor_s2_per_m2 * speed**2)
    assert front["yaw_rate_radps"]["3dof"]["dc_gain"] == pytest.approx(yaw, rel=1e-9)
    assert front["yaw_rate_radps"]["2dof"]["dc_gain"] == pytest.approx(yaw, rel=1e-9)
    # Textbook steady sideslip, front steer: beta = (b/L - M a V^2/(C_r L^2)) delta/(1 + A_s V^2)
    big_l, c_r = v.wheelbase_m, v.cornering_stiffness_rear_n_per_rad
    beta = (v.cg_to_rear_m / big_l - v.mass_kg * v.cg_to_front_m * speed**2 / (c_r * big_l**2)) / (
        1 + v.stability_factor_s2_per_m2 * speed**2
    )
    for model in ("3dof", "2dof"):  # in a steady turn phi'' = 0: roll cannot change V_w, Omega
        assert front["lateral_speed_mps"][model]["dc_gain"] == pytest.approx(speed * beta, rel=1e-9)
    # Steady roll eq: M_s h V Omega = (M_s g h - K_phi) phi.  Left turn -> body leans out, phi < 0.
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    roll = ms_h * speed * yaw / (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad)
    assert front["roll_rad"]["3dof"]["dc_gain"] == pytest.approx(roll, rel=1e-9)
    assert roll < 0
    assert ("rear_steer_rad" in tfs) == (name == "concic3")


def test_transfer_function_polynomials_reproduce_state_space_response():
    v = PRESETS["car_us"]
    speed = 15.0
    tfs = characterize(v, speed).transfer_functions
    sys3 = control.ss(*_abcd3(v, speed))
    for w in (0.3, 4.0, 40.0):
        resp = np.asarray(sys3(1j * w))  # outputs x inputs
        for col, inp in enumerate(("front_steer_rad",)):
            for out_name, row in (("lateral_speed_mps", 0), ("yaw_rate_radps", 1), ("roll_rad", 3)):
                e = tfs[inp][out_name]["3dof"]
                g = np.polyval(e["num"], 1j * w) / np.polyval(e["den"], 1j * w)
                assert g == pytest.approx(resp[row, col], rel=1e-7)


def _abcd3(v, speed):
    from concic.dynamics.linear import linear3

    a_mat, b_mat = linear3(v, speed)
    return a_mat, b_mat[:, :1], np.eye(4), np.zeros((4, 1))


def test_path_loop_bandwidth_is_kinematic_lqr_closed_loop():
    """The docstring's claim, checked with python-control's LQR on the spatial slow subsystem."""
    v = PRESETS["car_us"]
    big_l, speed = v.wheelbase_m, 12.0
    # Per unit distance: e_d' = e_theta, e_theta' = delta / L; q1/R = 1/L^2, q2 = 0.
    a_s = np.array([[0.0, 1.0], [0.0, 0.0]])
    b_s = np.array([[0.0], [1.0 / big_l]])
    k, _, _ = control.lqr(a_s, b_s, np.diag([1.0 / big_l**2, 0.0]), np.array([[1.0]]))
    # In time, d/dt = V d/ds.
    closed = speed * (a_s - b_s @ k)
    poles = np.linalg.eigvals(closed)
    omega_n = math.sqrt(abs(np.prod(poles)))
    zeta = -np.sum(poles).real / (2 * omega_n)
    assert omega_n == pytest.approx(path_loop_bandwidth_radps(v, speed), rel=1e-6)
    assert zeta == pytest.approx(1 / math.sqrt(2), rel=1e-6)
    # and omega_n is the -3 dB bandwidth of the offset loop (reference r entering as k_1 r).
    dc = speed**2 * k[0, 0] / big_l
    mag = abs(dc / ((1j * omega_n) ** 2 - np.sum(poles) * 1j * omega_n + np.prod(poles)))
    assert mag == pytest.approx(1 / math.sqrt(2), rel=1e-6)


def test_recommendations_follow_roll_number_and_time_scales():
    r = characterize(PRESETS["concic3"], 1.0).recommendation
    assert r.model == "kinematic"  # 46.7 1/s against V/L = 1.25 rad/s
    assert r.velocity_constant_ratio == pytest.approx((7000 / 150) / (1 / 0.8))
    r2 = characterize(PRESETS["concic3"], 2.0).recommendation
    assert r2.model == "2dof"  # velocity constant halves, bandwidth doubles: 9.3x < 10x
    # Small roll number: the 2-DOF yaw-rate response barely differs from the 3-DOF one.
    assert r.response_mismatch_2dof_vs_3dof["yaw_rate_radps"] < 0.01
    r3 = characterize(PRESETS["car_us"], 20.0).recommendation
    assert r3.model == "3dof"
    assert r3.response_mismatch_2dof_vs_3dof["lateral_speed_mps"] > 0.1
    r_os = characterize(PRESETS["car_os"], 55.0).recommendation  # above critical 50.5 m/s
    assert r_os.model == "3dof"
    slow = characterize(PRESETS["concic3"], 2.0, path_bandwidth_radps=0.5).recommendation
    assert slow.model == "kinematic" and slow.path_loop_bandwidth_source == "given"


def test_text_report_leads_with_recommendation(capsys):
    assert main(["characterize", "--vehicle", "concic3", "--speed", "1"]) == 0
    out = capsys.readouterr().out
    assert "ASSUMED" in out
    assert out.splitlines()[2] == "Recommended model: kinematic"
    assert "0.1499" in out and "-46.70" in out


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--vehicle", "nosuch", "--speed", "1"], "--vehicle"),
        (["--vehicle", "concic3", "--speed", "0"], "--speed"),
        (["--vehicle", "concic3", "--speed", "-2"], "--speed"),
        (["--vehicle", "concic3", "--speed", "fast"], "--speed"),
        (["--vehicle", "concic3", "--speed", "nan"], "--speed"),
        (["--vehicle", "concic3", "--path-bandwidth", "0"], "--path-bandwidth"),
        (["--vehicle", "diffdrive"], "layout"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, needle):
    assert main(["characterize", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err
