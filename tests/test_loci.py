"""Pole-zero and eigenvalue loci: roll cancellation (5.18), pole splitting, critical speed."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from concic.analysis.loci import (
    eigen_loci,
    first_complex_speed,
    parse_speeds,
    pole_zero_loci,
    rhp_crossing_speed,
    roll_cancellation,
    split_speed_mps,
)
from concic.cli import main
from concic.core.units import GRAVITY_MPS2
from concic.dynamics.linear import linear2, linear3
from concic.vehicles import PRESETS

NEAR_CANCEL = 0.05  # a zero within 5 % of the pole's magnitude: the pair contributes little


def invariant_zeros(a_mat, b_col, out_index):
    """Finite generalised eigenvalues of the Rosenbrock pencil [[A, b], [c, 0]] - s diag(I, 0)."""
    n = a_mat.shape[0]
    c_row = np.zeros(n)
    c_row[out_index] = 1.0
    big = np.block([[a_mat, b_col[:, None]], [c_row[None, :], np.zeros((1, 1))]])
    e = np.zeros((n + 1, n + 1))
    e[:n, :n] = np.eye(n)
    w = scipy.linalg.eigvals(big, e)
    return np.sort_complex(w[np.isfinite(w)])


def same_roots(got, want, rtol=1e-6):
    """Multisets of complex roots equal within rtol of the largest (order-free)."""
    got, want = list(np.asarray(got)), list(np.asarray(want))
    if len(got) != len(want):
        return False
    scale = max(1.0, *(abs(w) for w in want))
    for w in want:
        i = int(np.argmin([abs(g - w) for g in got]))
        if abs(got[i] - w) > rtol * scale:
            return False
        got.pop(i)
    return True


def f_roots(v):
    """Roots of F(s) = I_x s^2 + D_phi s + (K_phi - M_s g h) (5.18), quadratic formula."""
    i_x, d = v.roll_inertia_kgm2, v.roll_damping_nms_per_rad
    k = v.roll_stiffness_nm_per_rad - v.sprung_mass_kg * GRAVITY_MPS2 * v.roll_arm_m
    disc = complex(d * d - 4 * i_x * k)
    return np.array([(-d + disc**0.5) / (2 * i_x), (-d - disc**0.5) / (2 * i_x)])


def test_zeros_and_poles_agree_with_rosenbrock_pencil():
    v = PRESETS["concic3"]
    speeds = np.array([0.4, 1.7])
    loci = pole_zero_loci(v, speeds)
    assert {(lo.model, lo.output) for lo in loci} == {
        ("2dof", "lateral_speed_mps"),
        ("2dof", "yaw_rate_radps"),
        ("3dof", "lateral_speed_mps"),
        ("3dof", "yaw_rate_radps"),
        ("3dof", "roll_rad"),
    }
    out_index = {"lateral_speed_mps": 0, "yaw_rate_radps": 1, "roll_rad": 3}
    for lo in loci:
        builder = linear2 if lo.model == "2dof" else linear3
        col = 0 if lo.input == "front_steer_rad" else 1
        for s, poles, zeros in zip(speeds, lo.poles, lo.zeros, strict=True):
            a_mat, b_mat = builder(v, float(s))
            want = invariant_zeros(a_mat, b_mat[:, col], out_index[lo.output])
            assert same_roots(zeros, want)
            assert same_roots(poles, np.linalg.eigvals(a_mat))


def test_concic3_roll_pair_nearly_cancelled_car_us_not():
    # At each vehicle's nominal speed (concic3 1 m/s, car_us 20 m/s).
    c3 = roll_cancellation(PRESETS["concic3"], 1.0)
    assert max(d for per in c3.values() for d in per.values()) < NEAR_CANCEL
    car = roll_cancellation(PRESETS["car_us"], 20.0)["front_steer_rad"]
    assert min(car.values()) > NEAR_CANCEL
    # ... over concic3's whole speed range the yaw-rate zero pair sits on the roll poles.
    for s in (0.2, 1.0, 2.0):
        per = roll_cancellation(PRESETS["concic3"], s)
        assert all(d["yaw_rate_radps"] < NEAR_CANCEL / 5 for d in per.values())


def test_cancellation_gap_scales_with_roll_number_and_vanishes_at_h_zero():
    base = PRESETS["concic3"]
    gaps = []
    for h in (0.12, 0.06):
        v = base.replace(roll_arm_m=h)
        gaps.append(roll_cancellation(v, 1.0)["front_steer_rad"]["yaw_rate_radps"])
    # N_roll ~ h^2: halving h quarters the roll number, and (to first order) the gap.
    assert gaps[0] / gaps[1] == pytest.approx(4.0, rel=0.1)
    flat = base.replace(roll_arm_m=0.0)
    assert max(roll_cancellation(flat, 1.0)["front_steer_rad"].values()) < 1e-9
    # Decoupled roll: the 3-DOF poles are F's roots plus the 2-DOF poles (5.13)-(5.18).
    poles3 = np.sort_complex(np.linalg.eigvals(linear3(flat, 1.0)[0]))
    want = np.sort_complex(
        np.concatenate([f_roots(flat), np.linalg.eigvals(linear2(flat, 1.0)[0])])
    )
    assert np.allclose(poles3, want)
    # with concic3's small roll number the roll poles stay within a few % of F's roots
    poles = np.linalg.eigvals(linear3(base, 1.0)[0])
    root = f_roots(base)[0]
    assert np.min(np.abs(poles - root)) / abs(root) < base.roll_number / 2


def _discriminant_root(v):
    """Speed where the discriminant of (5.16) vanishes, found numerically."""
    m, i_z, a, b = v.mass_kg, v.yaw_inertia_kgm2, v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad

    def disc(speed):
        p2 = m * i_z * speed**2
        p1 = i_z * speed * (c_f + c_r) + m * speed * (a * a * c_f + b * b * c_r)
        p0 = c_f * c_r * (a + b) ** 2 + m * speed**2 * (b * c_r - a * c_f)
        return (p1 * p1 - 4 * p2 * p0) / speed**2

    return brentq(disc, 0.1, 200.0)


def test_understeer_real_poles_split_into_complex_pair():
    v = PRESETS["car_us"]
    split = _discriminant_root(v)
    assert split_speed_mps(v) == pytest.approx(split, rel=1e-9)
    speeds = np.linspace(2.0, 40.0, 77)  # 0.5 m/s steps
    eig = eigen_loci(v, speeds).eig_2dof
    below, above = speeds < split, speeds > split
    assert np.all(np.abs(eig[below].imag) < 1e-9)
    assert np.all(np.abs(eig[above].imag) > 0)
    # A complex pair keeps a common real part; the pair moves toward the imaginary axis.
    assert np.allclose(eig[above, 0].real, eig[above, 1].real)
    assert np.all(np.diff(eig[above, 0].real) > 0)
    seen = first_complex_speed(speeds, eig)
    assert split < seen <= split + 0.5
    # The oversteer car's poles never split (its discriminant stays positive).
    assert split_speed_mps(PRESETS["car_os"]) is None


def test_oversteer_pole_crosses_into_rhp_at_critical_speed():
    v = PRESETS["car_os"]
    critical = math.sqrt(-1.0 / v.stability_factor_s2_per_m2)
    speeds = np.linspace(40.0, 60.0, 21)
    eig = eigen_loci(v, speeds)
    for arr in (eig.eig_2dof, eig.eig_3dof):
        top = np.max(arr.real, axis=1)
        assert np.all(top[speeds < critical] < 0) and np.all(top[speeds > critical] > 0)
        # Constant term of P(s) is F(0) times that of (5.16): the 3-DOF model crosses there too.
        assert rhp_crossing_speed(speeds, arr) == pytest.approx(critical, rel=2e-3)
    # The understeer car never crosses.
    us = eigen_loci(PRESETS["car_us"], speeds)
    assert rhp_crossing_speed(speeds, us.eig_2dof) is None


def test_velocity_constant_approaches_eigenvalues_at_speed():
    """Thesis obs. 2 of 5.4: lambda_v, lambda_y converge toward the true eigenvalues (1/V)."""
    v = PRESETS["car_us"]
    eig = eigen_loci(v, np.array([40.0]))
    speed = 40.0
    assert eig.velocity_constant_per_s[0] == pytest.approx(
        -(v.cornering_stiffness_front_n_per_rad + v.cornering_stiffness_rear_n_per_rad)
        / (v.mass_kg * speed)
    )
    assert eig.velocity_constant_per_s[0] == pytest.approx(eig.eig_2dof[0, 0].real, rel=0.2)


def test_velocity_constant_and_yaw_eigenvalue_are_the_trace_of_the_2dof_matrix():
    """lambda_v = -(C_f + C_r)/(M V) and lambda_y = -(a^2 C_f + b^2 C_r)/(I_z V) are the
    diagonal of the 2-DOF A (5.19)-(5.22), so at every speed the two eigenvalues sum to
    lambda_v + lambda_y (the trace), and above the split speed the complex pair's common
    real part is their mean: the closed forms, not the loci's own numbers, fix both."""
    v = PRESETS["car_us"]
    speeds = np.array([5.0, 10.0, 20.0, 40.0])
    eig = eigen_loci(v, speeds)
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    lam_v = -(c_f + c_r) / (v.mass_kg * speeds)
    lam_y = -(a * a * c_f + b * b * c_r) / (v.yaw_inertia_kgm2 * speeds)
    assert eig.velocity_constant_per_s == pytest.approx(lam_v, rel=1e-12)
    assert eig.yaw_eigenvalue_per_s == pytest.approx(lam_y, rel=1e-12)
    total = eig.eig_2dof.sum(axis=1)
    assert total.real == pytest.approx(lam_v + lam_y, rel=1e-9)
    assert np.abs(total.imag).max() < 1e-9
    above = speeds > split_speed_mps(v)
    assert above.any() and not above.all()  # both sides of the split are checked
    for pair, mean in zip(eig.eig_2dof[above], 0.5 * (lam_v + lam_y)[above], strict=True):
        assert pair.real == pytest.approx([mean, mean], rel=1e-9)


def test_cli_writes_csv_and_figures(tmp_path, capsys):
    out = tmp_path / "loci"
    assert main(["loci", "--vehicle", "car_os", "--speeds", "45:55:6", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "critical speed" in text
    names = {p.name for p in out.iterdir()}
    assert {"pole_zero_loci.csv", "eigen_loci.csv", "eigen_loci.png"} <= names
    assert {"pz_front_steer_yaw_rate_radps.png", "pz_front_steer_roll_rad.png"} <= names
    with (out / "eigen_loci.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["speed_mps"]) for r in rows] == pytest.approx([45, 47, 49, 51, 53, 55])
    r0 = rows[0]
    assert float(r0["velocity_constant_per_s"]) == pytest.approx(-230000 / (1500 * 45))
    # the 2-DOF eigenvalues in the CSV are the roots of (5.16)
    v = PRESETS["car_os"]
    a_mat = linear2(v, 45.0)[0]
    want = sorted(np.linalg.eigvals(a_mat).real)
    assert [float(r0["eig_2dof_1_real"]), float(r0["eig_2dof_2_real"])] == pytest.approx(want)
    with (out / "pole_zero_loci.csv").open() as fh:
        pz_rows = list(csv.DictReader(fh))
    assert {r["kind"] for r in pz_rows} == {"pole", "zero"}


@pytest.mark.parametrize(
    "spec", ["1:2", "2:1:10", "0:2:10", "-1:2:5", "a:b:c", "1:2:1", "1:2:2.5", "1:inf:4", ""]
)
def test_bad_speed_ranges(capsys, spec, tmp_path):
    assert main(["loci", "--vehicle", "concic3", f"--speeds={spec}", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--speeds" in err and "START:STOP:N" in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_parse_speeds_inclusive():
    assert parse_speeds("0.5:2:4") == pytest.approx([0.5, 1.0, 1.5, 2.0])


def test_unknown_vehicle_and_diffdrive(capsys):
    assert main(["loci", "--vehicle", "nosuch"]) == 2
    assert "--vehicle" in capsys.readouterr().err
    assert main(["loci", "--vehicle", "diffdrive"]) == 2
    assert "layout" in capsys.readouterr().err
