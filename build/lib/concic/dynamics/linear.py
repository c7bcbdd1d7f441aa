"""Linear lateral/yaw(/roll) models at constant forward speed V.

2-DOF (4.44)-(4.45), (5.19)-(5.22); 3-DOF with roll (4.41)-(4.43); the
sixth-order model with first-order steering lag (6.24)-(6.30). Signs follow
``equations.md``: both steering angles counter-clockwise positive, roll
positive toward +W, so a steady left turn rolls the body out (phi < 0).

Each model is an (A, B) pair over the ``STATES_*`` layout below with inputs
``[delta_f, delta_r]``; ``steer_input`` collapses those to front, rear,
in-phase (both) or counter-phase single inputs. ``*_ss`` wrap them as
python-control ``StateSpace`` objects with named signals.
"""

from __future__ import annotations

from enum import StrEnum

import control
import numpy as np

from concic.core.units import GRAVITY_MPS2
from concic.vehicles import Vehicle

STATES_2DOF = ("lateral_speed_mps", "yaw_rate_radps")
STATES_3DOF = ("lateral_speed_mps", "yaw_rate_radps", "roll_rate_radps", "roll_rad")
STATES_6DOF = (*STATES_3DOF, "front_steer_rad", "rear_steer_rad")
INPUTS_2 = ("front_steer_rad", "rear_steer_rad")
INPUTS_CMD = ("front_steer_cmd_rad", "rear_steer_cmd_rad")


class SteerMode(StrEnum):
    FRONT = "front"  # delta_f = u, delta_r = 0
    REAR = "rear"  # delta_f = 0, delta_r = u
    BOTH = "both"  # in phase: delta_f = delta_r = u
    COUNTER = "counter"  # counter phase: delta_f = u, delta_r = -u
    DOUBLE = "double"  # two independent inputs [delta_f, delta_r]


_STEER_MAPS = {
    SteerMode.FRONT: np.array([[1.0], [0.0]]),
    SteerMode.REAR: np.array([[0.0], [1.0]]),
    SteerMode.BOTH: np.array([[1.0], [1.0]]),
    SteerMode.COUNTER: np.array([[1.0], [-1.0]]),
    SteerMode.DOUBLE: np.eye(2),
}


def steer_map(mode: SteerMode | str) -> np.ndarray:
    """Matrix T with [delta_f, delta_r] = T u for the given steering mode."""
    return _STEER_MAPS[SteerMode(mode)].copy()


def _check_speed(speed_mps: float) -> None:
    if not speed_mps > 0.0:
        raise ValueError(f"linear models need a forward speed > 0, got {speed_mps!r} m/s")


def _tyre_terms(v: Vehicle, speed_mps: float) -> tuple[float, float, float, float]:
    """Force and moment derivatives of the linear bicycle (4.37)-(4.40)."""
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    y_v = -(c_f + c_r) / speed_mps  # dF/dV_w
    y_r = (b * c_r - a * c_f) / speed_mps  # dF/dOmega
    n_v = (b * c_r - a * c_f) / speed_mps  # dN/dV_w
    n_r = -(a * a * c_f + b * b * c_r) / speed_mps  # dN/dOmega
    return y_v, y_r, n_v, n_r


def linear2(v: Vehicle, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """2-DOF model (5.19)-(5.22): x = [V_w, Omega], u = [delta_f, delta_r]."""
    _check_speed(speed_mps)
    m, i_z = v.mass_kg, v.yaw_inertia_kgm2
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    y_v, y_r, n_v, n_r = _tyre_terms(v, speed_mps)
    a_mat = np.array([[y_v / m, y_r / m - speed_mps], [n_v / i_z, n_r / i_z]])
    b_mat = np.array([[c_f / m, c_r / m], [a * c_f / i_z, -b * c_r / i_z]])
    return a_mat, b_mat


def linear3(v: Vehicle, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """3-DOF model (4.41)-(4.43): x = [V_w, Omega, p, phi], u = [delta_f, delta_r].

    Written as E x' = A0 x + B0 u, with the sprung mass's inertial coupling
    M_s h in E, then solved for x'.
    """
    _check_speed(speed_mps)
    m = v.mass_kg
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    k_phi, d_phi = v.roll_stiffness_nm_per_rad, v.roll_damping_nms_per_rad
    y_v, y_r, n_v, n_r = _tyre_terms(v, speed_mps)
    mass = _mass_matrix_3dof(v)
    a0 = np.array(
        [
            [y_v, y_r - m * speed_mps, 0.0, 0.0],
            [n_v, n_r, 0.0, 0.0],
            [0.0, -ms_h * speed_mps, -d_phi, ms_h * GRAVITY_MPS2 - k_phi],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    b0 = np.array([[c_f, c_r], [a * c_f, -b * c_r], [0.0, 0.0], [0.0, 0.0]])
    return np.linalg.solve(mass, a0), np.linalg.solve(mass, b0)


def _mass_matrix_3dof(v: Vehicle) -> np.ndarray:
    """E of (4.41)-(4.43) over [V_w, Omega, p, phi]: the sprung mass couples V_w' and p'."""
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    return np.array(
        [
            [v.mass_kg, 0.0, ms_h, 0.0],
            [0.0, v.yaw_inertia_kgm2, 0.0, 0.0],
            [ms_h, 0.0, v.roll_inertia_kgm2, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def disturbance_matrix(v: Vehicle, roll: bool) -> np.ndarray:
    """Input columns of an external lateral force at the CG and a yaw moment.

    Over ``STATES_3DOF`` (``roll=True``) or ``STATES_2DOF``; the force enters
    (4.41)/(4.44) and the moment (4.42)/(4.45) beside the tyre forces.
    """
    if not roll:
        return np.array([[1.0 / v.mass_kg, 0.0], [0.0, 1.0 / v.yaw_inertia_kgm2]])
    rhs = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    return np.linalg.solve(_mass_matrix_3dof(v), rhs)


def with_steer_lag(
    a_mat: np.ndarray, b_mat: np.ndarray, tau_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Append first-order steering lag delta' = (delta_cmd - delta)/tau (6.24)-(6.30).

    The steering angles become states after the model's own; inputs become the
    two commanded angles.
    """
    if not tau_s > 0.0:
        raise ValueError(f"steering lag needs tau > 0, got {tau_s!r} s")
    n, m = a_mat.shape[0], b_mat.shape[1]
    a_aug = np.zeros((n + m, n + m))
    a_aug[:n, :n] = a_mat
    a_aug[:n, n:] = b_mat
    a_aug[n:, n:] = -np.eye(m) / tau_s
    b_aug = np.zeros((n + m, m))
    b_aug[n:, :] = np.eye(m) / tau_s
    return a_aug, b_aug


def linear6(v: Vehicle, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """Sixth-order model (6.24)-(6.30): 3-DOF plus steering lag with the vehicle's tau."""
    return with_steer_lag(*linear3(v, speed_mps), v.steer_lag_s)


def lateral_accel_row(a_mat: np.ndarray, b_mat: np.ndarray, speed_mps: float):
    """Output row (C, D) for a_y = V_w' + V Omega, from the first two state rows."""
    c_row = a_mat[0].copy()
    c_row[1] += speed_mps
    return c_row, b_mat[0].copy()


def _ss(a_mat, b_mat, states, mode: SteerMode | str, inputs, name: str, speed_mps: float):
    t = steer_map(mode)
    b_sel = b_mat @ t
    mode = SteerMode(mode)
    in_names = list(inputs) if mode is SteerMode.DOUBLE else [f"steer_{mode}_rad"]
    c_ay, d_ay = lateral_accel_row(a_mat, b_mat, speed_mps)
    c_mat = np.vstack([np.eye(len(states)), c_ay])
    d_mat = np.vstack([np.zeros((len(states), b_sel.shape[1])), d_ay @ t])
    return control.ss(
        a_mat,
        b_sel,
        c_mat,
        d_mat,
        states=list(states),
        inputs=in_names,
        outputs=[*states, "lateral_accel_mps2"],
        name=name,
    )


def linear2_ss(v: Vehicle, speed_mps: float, mode: SteerMode | str = "front") -> control.StateSpace:
    """python-control view of the 2-DOF model; outputs are the states plus a_y."""
    return _ss(*linear2(v, speed_mps), STATES_2DOF, mode, INPUTS_2, "linear2", speed_mps)


def linear3_ss(v: Vehicle, speed_mps: float, mode: SteerMode | str = "front") -> control.StateSpace:
    """python-control view of the 3-DOF model; outputs are the states plus a_y."""
    return _ss(*linear3(v, speed_mps), STATES_3DOF, mode, INPUTS_2, "linear3", speed_mps)


def linear6_ss(v: Vehicle, speed_mps: float, mode: SteerMode | str = "front") -> control.StateSpace:
    """python-control view of the sixth-order model; inputs are steering commands."""
    return _ss(*linear6(v, speed_mps), STATES_6DOF, mode, INPUTS_CMD, "linear6", speed_mps)


def characteristic_polynomial_2dof(v: Vehicle, speed_mps: float) -> np.ndarray:
    """Coefficients of (5.16), times M I_z V^2, highest power first."""
    m, i_z, V = v.mass_kg, v.yaw_inertia_kgm2, speed_mps
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    return np.array(
        [
            m * i_z * V**2,
            i_z * V * (c_f + c_r) + m * V * (a * a * c_f + b * b * c_r),
            c_f * c_r * v.wheelbase_m**2 + m * V**2 * (b * c_r - a * c_f),
        ]
    )


def steady_yaw_rate_gain(v: Vehicle, speed_mps: float) -> float:
    """Omega/delta_f in a steady turn: (V/L) / (1 + A_s V^2)."""
    return (speed_mps / v.wheelbase_m) / (1.0 + v.stability_factor_s2_per_m2 * speed_mps**2)
