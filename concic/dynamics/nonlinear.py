"""Nonlinear vehicle models of thesis chapter 4, as pure functions ``f(t, x, u, params)``.

* ``bicycle3``: bicycle (telescopic) 3-DOF with roll, (4.26)-(4.33);
* ``bicycle2``: the same without roll, the 2-DOF model (4.34)-(4.36);
* ``four_wheel``: every ground contact of ``Vehicle.wheels()``, with wheel spin
  inertia (4.1)-(4.21) or with it neglected (4.22)-(4.25).

All carry the world pose (X, Y, psi) and the forward speed V_u as states, so
they serve as closed-loop plants; steering may pass through a first-order lag
(``steer_lag_s > 0`` appends ``STEER_STATES``, and the first two inputs become
steering *commands*).

Conventions (``equations.md``): body frame U forward, W left, origin at the CG;
both steering angles counter-clockwise positive; roll phi > 0 toward +W.
Where the OCR'd thesis has a different sign on a rear-steer term, the sign here
is the physical one for counter-clockwise-positive rear steer.

Tyre model, shared by all models (documented assumptions):

* Slip angle (4.9)-(4.10), (4.32)-(4.33) computed in the wheel frame,
  ``beta = -atan(v_lat / max(v_long, v_floor))``: identical to
  ``delta - atan2(V_w + x Omega, V_u - y Omega)`` whenever the wheel rolls
  forward faster than ``v_floor``, and zero for a wheel at rest (no side force
  on a parked vehicle). Forward driving only.
* Lateral force ``F_y = C beta`` (4.7)-(4.8), (4.30)-(4.31), linear.
* Rolling resistance ``F_R = f_r N`` (4.11) along the wheel heading, opposing
  the rolling velocity through a smooth sign ``tanh(v_long / v_roll)``.
* Loads: static split plus longitudinal load transfer (4.12)-(4.13). The
  forward acceleration a_u that sets the transfer depends on the rolling
  resistance, which depends on the loads; the relation is affine, so it is
  solved exactly rather than lagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from concic import GRAVITY_MPS2
from concic.vehicles import Vehicle

POSE_STATES = ("x_m", "y_m", "yaw_rad")
STEER_STATES = ("front_steer_rad", "rear_steer_rad")
STATES_BICYCLE2 = (*POSE_STATES, "forward_speed_mps", "lateral_speed_mps", "yaw_rate_radps")
STATES_BICYCLE3 = (*STATES_BICYCLE2, "roll_rate_radps", "roll_rad")
DISTURBANCE_INPUTS = ("lateral_force_n", "yaw_moment_nm")
INPUTS_BICYCLE = (
    "front_steer_rad",
    "rear_steer_rad",
    "front_drive_force_n",
    "rear_drive_force_n",
    *DISTURBANCE_INPUTS,
)
# Index of each body state, identical for every model in this module.
I_X, I_Y, I_PSI, I_VU, I_VW, I_OMEGA, I_P, I_PHI = range(8)


@dataclass(frozen=True)
class TyreOptions:
    """Low-speed regularisation of the tyre model (see the module docstring)."""

    slip_speed_floor_mps: float = 0.05  # v_floor in the slip-angle denominator
    rolling_speed_scale_mps: float = 0.01  # v_roll of the smooth sign of rolling resistance
    # Longitudinal slip (four-wheel model with wheel inertia): F_x = C_x kappa with
    # kappa = (r omega - v_long) / sqrt(v_long^2 + v_eps^2); C_x = ratio * C_wheel.
    longitudinal_stiffness_ratio: float = 1.0
    longitudinal_slip_speed_mps: float = 0.1  # v_eps: keeps kappa finite at standstill


@dataclass(frozen=True)
class BicycleParams:
    """Parameters of ``bicycle3``/``bicycle2``: the vehicle's axle values, lag, tyre options."""

    vehicle: Vehicle
    steer_lag_s: float = 0.0  # 0: steer angles are inputs; > 0: first-order lag states
    tyre: TyreOptions = field(default_factory=TyreOptions)


def bicycle_state_names(params: BicycleParams, roll: bool = True) -> tuple[str, ...]:
    base = STATES_BICYCLE3 if roll else STATES_BICYCLE2
    return (*base, *STEER_STATES) if params.steer_lag_s > 0 else base


def _slip_angle(v_long: float, v_lat: float, floor: float) -> float:
    return -math.atan(v_lat / max(v_long, floor))


def _bicycle_eval(x, u, p: BicycleParams, roll: bool):
    """Derivatives and the per-axle signals of the bicycle models."""
    v = p.vehicle
    tyre = p.tyre
    xs = x.tolist() if hasattr(x, "tolist") else list(x)
    us = u.tolist() if hasattr(u, "tolist") else list(u)
    _, _, psi, vu, vw, om = xs[:6]
    i_steer = 8 if roll else 6
    lag = p.steer_lag_s > 0
    if lag:
        d_f, d_r = xs[i_steer], xs[i_steer + 1]
    else:
        d_f, d_r = us[0], us[1]
    ft_f, ft_r, f_dist, n_dist = us[2], us[3], us[4], us[5]

    m = v.mass_kg
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    wb = a + b
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    f_r = v.rolling_resistance
    cf, sf = math.cos(d_f), math.sin(d_f)
    cr, sr = math.cos(d_r), math.sin(d_r)

    # Axle velocities in the wheel frames (bicycle: both axles on the centre line).
    vyf, vyr = vw + a * om, vw - b * om
    long_f, lat_f = vu * cf + vyf * sf, -vu * sf + vyf * cf
    long_r, lat_r = vu * cr + vyr * sr, -vu * sr + vyr * cr
    beta_f = _slip_angle(long_f, lat_f, tyre.slip_speed_floor_mps)
    beta_r = _slip_angle(long_r, lat_r, tyre.slip_speed_floor_mps)
    fy_f, fy_r = c_f * beta_f, c_r * beta_r
    roll_f = math.tanh(long_f / tyre.rolling_speed_scale_mps)
    roll_r = math.tanh(long_r / tyre.rolling_speed_scale_mps)

    # Loads (4.12)-(4.13): N_f = N_f0 - k a_u, N_r = N_r0 + k a_u, k = M h'/L.
    weight = m * GRAVITY_MPS2
    n_f0, n_r0 = weight * b / wb, weight * a / wb
    k_load = m * v.cg_height_m / wb
    fu0 = (
        (ft_f - f_r * n_f0 * roll_f) * cf
        - fy_f * sf
        + (ft_r - f_r * n_r0 * roll_r) * cr
        - fy_r * sr
    )
    dfu_da = f_r * k_load * (roll_f * cf - roll_r * cr)
    a_u = fu0 / (m - dfu_da)
    n_f = max(n_f0 - k_load * a_u, 0.0)
    n_r = max(n_r0 + k_load * a_u, 0.0)
    fx_f = ft_f - f_r * n_f * roll_f
    fx_r = ft_r - f_r * n_r * roll_r

    f_u = fx_f * cf - fy_f * sf + fx_r * cr - fy_r * sr  # (4.26)
    fw_f = fx_f * sf + fy_f * cf
    fw_r = fx_r * sr + fy_r * cr
    f_w = fw_f + fw_r + f_dist  # (4.27)
    n_z = a * fw_f - b * fw_r + n_dist  # (4.28)

    vu_dot = f_u / m + vw * om
    if roll:
        pr, phi = xs[6], xs[7]
        ms_h = v.sprung_mass_kg * v.roll_arm_m
        i_x = v.roll_inertia_kgm2
        # (4.27) and (4.29): M A_w + M_s h p' = F_w;  M_s h A_w + I_x p' = R.
        r_roll = (
            -v.roll_damping_nms_per_rad * pr
            + (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad) * phi
        )
        det = m * i_x - ms_h * ms_h
        a_w = (i_x * f_w - ms_h * r_roll) / det
        p_dot = (m * r_roll - ms_h * f_w) / det
    else:
        a_w = f_w / m
    vw_dot = a_w - vu * om
    om_dot = n_z / v.yaw_inertia_kgm2

    cpsi, spsi = math.cos(psi), math.sin(psi)
    dx = [vu * cpsi - vw * spsi, vu * spsi + vw * cpsi, om, vu_dot, vw_dot, om_dot]
    if roll:
        dx += [p_dot, pr]
    if lag:
        dx += [(us[0] - d_f) / p.steer_lag_s, (us[1] - d_r) / p.steer_lag_s]
    aux = {
        "front_steer_rad": d_f,
        "rear_steer_rad": d_r,
        "lateral_accel_mps2": a_w,
        "wheel_speed_radps": (long_f / v.wheel_radius_m, long_r / v.wheel_radius_m),
        "wheel_load_n": (n_f, n_r),
        "slip_angle_rad": (beta_f, beta_r),
        "lateral_force_n": (fy_f, fy_r),
    }
    return np.array(dx), aux


def bicycle3(t: float, x, u, params: BicycleParams) -> np.ndarray:
    """Bicycle 3-DOF with roll (4.26)-(4.33): x per ``bicycle_state_names``, u per INPUTS_BICYCLE.

    ``M (V_u' - V_w Omega) = F_u``; ``M (V_w' + V_u Omega) + M_s h p' = F_w``;
    ``I_z Omega' = N``; ``I_x p' + M_s h (V_w' + V_u Omega) = -D_phi p + (M_s g h - K_phi) phi``.
    Drive forces are tractive efforts along each unit's heading (wheel frame).
    """
    return _bicycle_eval(x, u, params, roll=True)[0]


def bicycle2(t: float, x, u, params: BicycleParams) -> np.ndarray:
    """Bicycle 2-DOF (4.34)-(4.36): ``bicycle3`` without the roll states and terms."""
    return _bicycle_eval(x, u, params, roll=False)[0]


def bicycle3_outputs(t: float, x, u, params: BicycleParams) -> dict:
    """Per-axle signals (order ("front", "rear")) and steer angles, lateral acceleration."""
    return _bicycle_eval(x, u, params, roll=True)[1]


def bicycle2_outputs(t: float, x, u, params: BicycleParams) -> dict:
    return _bicycle_eval(x, u, params, roll=False)[1]
