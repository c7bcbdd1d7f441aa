"""Independent reference computations shared by the thesis-claim tests (tests/test_claims_*).

Nothing here calls the code under test: the linearised steering loops are written from
equations.md (the 2-DOF tyre model, the plant's first-order steering lag) and evaluated by
eigen-decomposition, so a run can be held to them.
"""

from __future__ import annotations

import math

import numpy as np

E0_M, TH0_RAD, SPEED_MPS = 0.2, math.pi / 8.0, 1.0  # figure 7.7's case (section 7.2.3)


def lag_loop_matrix(vehicle, gain: np.ndarray, speed_mps: float = SPEED_MPS) -> np.ndarray:
    """Closed loop on [e_d, V_w, Omega, e_theta, delta] of delta_cmd = -gain @ [e_d, V_w,
    Omega, e_theta]: straight path (7.19)-(7.25), the 2-DOF linear tyre model (5.22) and the
    steering lag delta' = (delta_cmd - delta) / tau (6.24)."""
    v, tau = speed_mps, vehicle.steer_lag_s
    a, b = vehicle.cg_to_front_m, vehicle.cg_to_rear_m
    m, iz = vehicle.mass_kg, vehicle.yaw_inertia_kgm2
    cf = vehicle.cornering_stiffness_front_n_per_rad
    cr = vehicle.cornering_stiffness_rear_n_per_rad
    k = np.asarray(gain, dtype=float)
    return np.array(
        [
            [0.0, 1.0, 0.0, v, 0.0],
            [0.0, -(cf + cr) / (m * v), (b * cr - a * cf) / (m * v) - v, 0.0, cf / m],
            [
                0.0,
                (b * cr - a * cf) / (iz * v),
                -(a * a * cf + b * b * cr) / (iz * v),
                0.0,
                a * cf / iz,
            ],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [-k[0] / tau, -k[1] / tau, -k[2] / tau, -k[3] / tau, -1.0 / tau],
        ]
    )


def nonlinear_law_gain(vehicle, g: float, k_1: float = 1.0, k_2: float = 1.0, speed_mps=SPEED_MPS):
    """(7.13)-(7.15) linearised on a straight: delta_0 = (a Omega - V e_theta) / V."""
    a = vehicle.cg_to_front_m
    return np.array([g * k_2, 0.0, -g * k_1 * a / speed_mps, g * k_1])


def proportional_gain(k_offset: float, k_heading: float) -> np.ndarray:
    return np.array([k_offset, 0.0, 0.0, k_heading])


def lag_loop_response(vehicle, gain, t_end_s: float = 30.0, dt_s: float = 1e-3):
    """(t, x(t), delta_cmd(t)) from figure 7.7's initial errors, by the eigenvectors."""
    a_cl = lag_loop_matrix(vehicle, gain)
    lam, vec = np.linalg.eig(a_cl)
    x0 = np.array([E0_M, 0.0, 0.0, TH0_RAD, 0.0])
    c = np.linalg.solve(vec, x0)
    t = np.arange(0.0, t_end_s, dt_s)
    x = ((np.exp(np.outer(t, lam)) * c) @ vec.T).real
    cmd = -(x[:, :4] @ np.asarray(gain, dtype=float))
    return t, x, cmd


def least_damping_ratio(a_cl: np.ndarray) -> float:
    lam = np.linalg.eigvals(a_cl)
    return float(np.min(-lam.real / np.abs(lam)))


def last_outside_band_s(t: np.ndarray, e: np.ndarray, band_m: float) -> float:
    out = np.flatnonzero(np.abs(e) > band_m)
    if out.size and out[-1] == len(e) - 1:
        return math.inf
    return float(t[out[-1] + 1]) if out.size else 0.0


def sign_changes(e: np.ndarray, band_m: float) -> int:
    """Crossings between excursions beyond +/- band (hysteresis: noise near 0 is not one)."""
    side, count = 0, 0
    for value in e:
        now = 1 if value > band_m else -1 if value < -band_m else 0
        if now and side and now != side:
            count += 1
        if now:
            side = now
    return count


def iae(t: np.ndarray, e: np.ndarray) -> float:
    return float(np.trapezoid(np.abs(e), t))


def effort(t: np.ndarray, delta: np.ndarray) -> float:
    return float(np.trapezoid(delta**2, t))
