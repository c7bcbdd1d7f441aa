"""Chapter 1-5 claims of docs/thesis-claims.md that had no test: vehicle characterisation.

References: closed forms from equations.md (2-DOF steady turn, static axle loads),
numpy's eigenvalues and python-control's step responses of the linear models.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from concic.analysis.characterize import (
    PASSENGER_CAR_CORNERING_COEFFICIENT_PER_RAD,
    characterize,
    cornering_coefficients_per_rad,
)
from concic.dynamics.linear import linear2, linear3
from concic.vehicles import PRESETS, Layout

G = 9.81


def test_cornering_coefficients_of_the_car_presets():
    """Line 2164 (section 5.4, obs. 4, fig 5.9): passenger-car cornering coefficients lie
    "approximately between (5.7-11.5 N/N/rad)". CONTRADICTED by the current car presets
    (vehicles.md's public textbook-style sets), which give 12.6-20.0: car_us 110 000 N/rad
    on the front axle's static load 1500 g 1.6/2.7 = 8720 N is 12.6, 120 000 on 5995 N is
    20.0; car_os 16.6 and 14.2. The computation is checked on every car-layout preset, by hand
    (W b / L at the front, W a / L at the rear)."""
    assert PASSENGER_CAR_CORNERING_COEFFICIENT_PER_RAD == (5.7, 11.5)
    cars = [v for v in PRESETS.values() if v.layout is Layout.CAR]
    assert {"car_us", "car_os"} <= {v.name for v in cars}
    for v in cars:
        w, a, b = v.mass_kg * G, v.cg_to_front_m, v.cg_to_rear_m
        front = v.cornering_stiffness_front_n_per_rad / (w * b / (a + b))
        rear = v.cornering_stiffness_rear_n_per_rad / (w * a / (a + b))
        assert cornering_coefficients_per_rad(v) == pytest.approx((front, rear), rel=1e-12)
    # vehicles.md's numbers for the two shipped cars, by hand
    load_f, load_r = 1500 * G * 1.6 / 2.7, 1500 * G * 1.1 / 2.7
    assert cornering_coefficients_per_rad(PRESETS["car_us"]) == pytest.approx(
        (110_000 / load_f, 120_000 / load_r), rel=1e-9
    )
    assert cornering_coefficients_per_rad(PRESETS["car_os"]) == pytest.approx(
        (145_000 / load_f, 85_000 / load_r), rel=1e-9
    )
    shipped = [c for n in ("car_us", "car_os") for c in cornering_coefficients_per_rad(PRESETS[n])]
    assert min(shipped) == pytest.approx(12.6, abs=0.05) and max(shipped) == pytest.approx(
        20.0, abs=0.05
    )
    assert min(shipped) > PASSENGER_CAR_CORNERING_COEFFICIENT_PER_RAD[1]
    # the number the ledger's command prints: concic characterize --vehicle car_us --json
    report = characterize(PRESETS["car_us"], 20.0).to_dict()["cornering_coefficients_per_rad"]
    assert (report["front"], report["rear"]) == cornering_coefficients_per_rad(PRESETS["car_us"])


@pytest.mark.parametrize("name", ["car_us", "car_os", "concic3"])
def test_turning_radius_at_fixed_steer_grows_for_understeer_and_shrinks_for_oversteer(name):
    """Lines 2068-2071: accelerated at a fixed steering angle, an understeer vehicle's turning
    radius increases, an oversteer one's decreases. R = V / Omega from python-control's DC gain
    of the 2-DOF model against R = L (1 + A_s V^2) / delta (equations.md)."""
    v = PRESETS[name]
    top = (
        0.9 * v.critical_speed_mps
        if v.critical_speed_mps
        else 4.0 * (v.characteristic_speed_mps or 1.0)
    )
    speeds = np.linspace(0.1 * top, top, 12)
    radius = []
    for speed in speeds:
        a_mat, b_mat = linear2(v, speed)
        gain = control.dcgain(control.ss(a_mat, b_mat[:, [0]], [[0.0, 1.0]], 0.0))
        radius.append(speed / float(np.squeeze(gain)))
        assert radius[-1] == pytest.approx(
            v.wheelbase_m * (1 + v.stability_factor_s2_per_m2 * speed**2), rel=1e-9
        )
    steps = np.diff(radius)
    assert np.all(steps > 0) if v.stability_factor_s2_per_m2 > 0 else np.all(steps < 0)


def test_2dof_model_is_more_damped_than_3dof():
    """Line 2009: "the 2-DOF model tends to yield a more damped response. This is more obvious
    when we examine the splitting points of the real poles". On CONCIC III (numpy eigenvalues
    of linear2 / linear3; the roll pair, near the roots of F(s) (5.18), set aside) the 3-DOF
    plane poles split into a complex pair at a lower speed, and above both splits their damping
    ratio is lower."""
    v = PRESETS["concic3"]
    roll_wn = math.sqrt(
        (v.roll_stiffness_nm_per_rad - v.sprung_mass_kg * G * v.roll_arm_m) / v.roll_inertia_kgm2
    )

    def plane(speed: float, model) -> np.ndarray:
        lam = np.linalg.eigvals(model(v, speed)[0])
        if lam.size > 2:  # drop the roll pair: the two closest to F(s)'s natural frequency
            lam = lam[np.argsort(np.abs(np.abs(lam) - roll_wn))[2:]]
        return lam

    def split(model) -> float:
        for speed in np.arange(0.5, 6.0, 0.01):
            if np.max(np.abs(plane(speed, model).imag)) > 1e-9:
                return float(speed)
        raise AssertionError("no split")

    split_2, split_3 = split(linear2), split(linear3)
    assert split_3 < split_2
    for speed in (split_2 + 0.5, 5.0, 8.0):
        zeta = [
            float(np.min(-lam.real / np.abs(lam)))
            for lam in (plane(speed, m) for m in (linear2, linear3))
        ]
        assert zeta[0] > zeta[1], speed


def test_front_and_rear_steer_responses_converge_with_speed():
    """Lines 433-437 (reference [72], quoted): the rear-steered response "differs
    significantly at lower speeds", and "as the speed increases, both transient and steady
    state responses become less dependent on which wheel is steered". REPRODUCED for the
    lateral acceleration a_y = V_w' + V Omega of car_us (2-DOF, python-control step responses,
    delta_f = +1 deg against delta_r = -1 deg, the same turn): the steady a_y = V Omega is
    equal at every speed (the steady yaw gains are equal and opposite, closed form), while the
    transient differs by the initial jump, +C_f delta / M against -C_r delta / M, which shrinks
    against the steady V^2 delta / (L (1 + A_s V^2)) as the speed grows."""
    v = PRESETS["car_us"]
    delta = math.radians(1.0)
    cf, cr, m = (
        v.cornering_stiffness_front_n_per_rad,
        v.cornering_stiffness_rear_n_per_rad,
        v.mass_kg,
    )
    gaps = []
    for speed in (5.0, 10.0, 20.0, 30.0, 40.0):
        a_mat, b_mat = linear2(v, speed)
        c_ay = a_mat[0] + speed * np.array(
            [0.0, 1.0]
        )  # a_y = V_w' + V Omega = A[0] x + B[0] u + V Omega
        out = []
        for col, sign in ((0, 1.0), (1, -1.0)):
            sys = control.ss(
                a_mat, sign * delta * b_mat[:, [col]], c_ay[None, :], sign * delta * b_mat[0, col]
            )
            t = np.linspace(0.0, 12.0 / np.min(np.abs(np.linalg.eigvals(a_mat).real)), 4000)
            out.append(np.asarray(control.step_response(sys, t).outputs).reshape(-1))
        front, rear = out
        steady = speed**2 * delta / (v.wheelbase_m * (1 + v.stability_factor_s2_per_m2 * speed**2))
        assert front[-1] == pytest.approx(steady, rel=1e-3) and rear[-1] == pytest.approx(
            steady, rel=1e-3
        )
        assert front[0] == pytest.approx(cf * delta / m, rel=1e-9)
        assert rear[0] == pytest.approx(-cr * delta / m, rel=1e-9)
        gaps.append(np.sqrt(np.trapezoid((front - rear) ** 2, t) / np.trapezoid(front**2, t)))
    assert np.all(np.diff(gaps) < 0)
    assert gaps[-1] < 0.15 * gaps[0]


def _roll_zero(v, speed: float) -> complex:
    """The upper complex zero of the 3-DOF yaw-rate response to front steer (python-control)."""
    a_mat, b_mat = linear3(v, speed)
    zeros = control.ss(a_mat, b_mat[:, [0]], [[0.0, 1.0, 0.0, 0.0]], 0.0).zeros()
    return complex(zeros[np.argmax(zeros.imag)])


def test_roll_poles_and_zeros_belong_to_the_roll_dynamics():
    """Lines 1984-1986: the (roll) poles that are not on the real axis "are relatively
    insensitive to the magnitude of the vehicle speed"; lines 1995-1999: the complex zeros
    near them "are strong functions of the parameters of the roll dynamics, and are quite
    insensitive to other parameters". On CONCIC III: from 0.5 to 5 m/s the roll pole pair's
    natural frequency moves by under 10 % while the plane poles' scale (1/V) falls tenfold;
    +20 % on C_f, C_r, a, b or M moves the zero pair by under 2 %, +20 % on K_phi or I_x by
    more than 5 % (it follows F(s) (5.18): sqrt((K_phi - M_s g h) / I_x) moves 9 %)."""
    v = PRESETS["concic3"]

    def roll_pole(speed):
        lam = np.linalg.eigvals(linear3(v, speed)[0])
        return lam[np.argmax(lam.imag)]

    assert abs(roll_pole(5.0)) == pytest.approx(abs(roll_pole(0.5)), rel=0.1)
    plane = [np.max(np.abs(np.linalg.eigvals(linear2(v, s)[0]))) for s in (0.5, 5.0)]
    assert plane[0] > 5.0 * plane[1]
    z0 = _roll_zero(v, 1.0)
    for field in (
        "cornering_stiffness_front_n_per_rad",
        "cornering_stiffness_rear_n_per_rad",
        "cg_to_front_m",
        "cg_to_rear_m",
        "mass_kg",
    ):
        moved = _roll_zero(v.replace(**{field: 1.2 * getattr(v, field)}), 1.0)
        assert abs(moved - z0) < 0.02 * abs(z0), field
    for field in ("roll_stiffness_nm_per_rad", "roll_inertia_kgm2"):
        moved = _roll_zero(v.replace(**{field: 1.2 * getattr(v, field)}), 1.0)
        assert abs(moved - z0) > 0.05 * abs(z0), field
