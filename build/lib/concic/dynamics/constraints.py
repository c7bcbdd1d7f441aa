"""Nonholonomic (no-slip) constraint residuals (4.46)-(4.51).

For pure rolling the contact's velocity across the wheel is zero and along it
equals ``r omega``. All residuals are velocities in m/s (zero when the
constraint holds), which stays finite at any steer angle, unlike the tangent
form (4.50)-(4.51).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from concic.vehicles import Vehicle

NO_SLIP_RESIDUALS = ("front_long_mps", "front_lat_mps", "rear_long_mps", "rear_lat_mps")
LATERAL_RESIDUALS = ("front_lat_mps", "rear_lat_mps")


def no_slip_residuals(
    vehicle: Vehicle,
    forward_speed_mps: float,
    lateral_speed_mps: float,
    yaw_rate_radps: float,
    front_steer_rad: float,
    rear_steer_rad: float,
    front_wheel_radps: float,
    rear_wheel_radps: float,
) -> np.ndarray:
    """Residuals of (4.46)-(4.49) for the bicycle's two wheels, order ``NO_SLIP_RESIDUALS``.

    ``r w_f cos d_f - V_u``, ``r w_f sin d_f - (V_w + a Omega)``,
    ``r w_r cos d_r - V_u``, ``r w_r sin d_r - (V_w - b Omega)``.
    """
    r, a, b = vehicle.wheel_radius_m, vehicle.cg_to_front_m, vehicle.cg_to_rear_m
    vu, vw, om = forward_speed_mps, lateral_speed_mps, yaw_rate_radps
    return np.array(
        [
            r * front_wheel_radps * math.cos(front_steer_rad) - vu,
            r * front_wheel_radps * math.sin(front_steer_rad) - (vw + a * om),
            r * rear_wheel_radps * math.cos(rear_steer_rad) - vu,
            r * rear_wheel_radps * math.sin(rear_steer_rad) - (vw - b * om),
        ]
    )


def lateral_residuals(
    vehicle: Vehicle,
    forward_speed_mps: float,
    lateral_speed_mps: float,
    yaw_rate_radps: float,
    front_steer_rad: float,
    rear_steer_rad: float,
) -> np.ndarray:
    """(4.50)-(4.51) as the axles' velocities across their wheels, order ``LATERAL_RESIDUALS``.

    ``-V_u sin d_f + (V_w + a Omega) cos d_f`` is zero exactly when
    ``tan d_f = (V_w + a Omega) / V_u``, and likewise for the rear axle with
    ``V_w - b Omega``. These need no wheel speeds.
    """
    a, b = vehicle.cg_to_front_m, vehicle.cg_to_rear_m
    vu, vw, om = forward_speed_mps, lateral_speed_mps, yaw_rate_radps
    return np.array(
        [
            -vu * math.sin(front_steer_rad) + (vw + a * om) * math.cos(front_steer_rad),
            -vu * math.sin(rear_steer_rad) + (vw - b * om) * math.cos(rear_steer_rad),
        ]
    )


def wheel_lateral_residuals(
    vehicle: Vehicle,
    forward_speed_mps: float,
    lateral_speed_mps: float,
    yaw_rate_radps: float,
    steer_rad: Sequence[float],
) -> np.ndarray:
    """Velocity across each wheel of ``vehicle.wheels()`` (its own position and steer angle).

    The four-wheel generalisation of (4.50)-(4.51): contact velocity
    ``(V_u - y_i Omega, V_w + x_i Omega)`` projected on the wheel's lateral axis.
    """
    wheels = vehicle.wheels()
    if len(steer_rad) != len(wheels):
        raise ValueError(f"need {len(wheels)} steer angles, got {len(steer_rad)}")
    out = np.empty(len(wheels))
    for k, (w, d) in enumerate(zip(wheels, steer_rad, strict=True)):
        vcu = forward_speed_mps - w.y_m * yaw_rate_radps
        vcw = lateral_speed_mps + w.x_m * yaw_rate_radps
        out[k] = -vcu * math.sin(d) + vcw * math.cos(d)
    return out
