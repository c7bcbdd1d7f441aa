"""Kinematic (no-slip) vehicle models: the limit of the dynamic models as C -> infinity.

* ``kinematic_double_steer``: fore and aft steered units on the centre line
  (front steer at x = +a, rear at x = -b). The no-slip constraints
  (4.50)-(4.51), ``V_w + a Omega = V_u tan delta_f`` and
  ``V_w - b Omega = V_u tan delta_r``, give
  ``Omega = V_u (tan delta_f - tan delta_r) / L`` and
  ``V_w = V_u (b tan delta_f + a tan delta_r) / L``.
* ``kinematic_bicycle``: the same with delta_r = 0 (bicycle and tricycle: a
  fixed rear axle's wheels share the no-slip line of the bicycle's rear wheel).
* ``diffdrive``: two driven side wheels at y = +/-d (thesis 7.4):
  ``V_u = r (omega_R + omega_L) / 2``, ``Omega = r (omega_R - omega_L) / (2 d)``.

The steered models keep the forward speed as a state driven by a tractive
force against rolling resistance, ``M V_u' = F - f_r M g tanh(V_u / v_roll)``,
so the same speed loop drives every plant. Reference point: the CG.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from concic.core.units import GRAVITY_MPS2
from concic.dynamics.nonlinear import POSE_STATES, STEER_STATES
from concic.vehicles import Vehicle

STATES_KINEMATIC = (*POSE_STATES, "forward_speed_mps")
INPUTS_KINEMATIC = ("front_steer_rad", "rear_steer_rad", "drive_force_n")
STATES_DIFFDRIVE = POSE_STATES
INPUTS_DIFFDRIVE = ("left_wheel_radps", "right_wheel_radps")


@dataclass(frozen=True)
class KinematicParams:
    vehicle: Vehicle
    steer_lag_s: float = 0.0  # > 0 appends STEER_STATES; the steer inputs become commands
    rolling_speed_scale_mps: float = 0.01


def kinematic_state_names(params: KinematicParams) -> tuple[str, ...]:
    return (*STATES_KINEMATIC, *STEER_STATES) if params.steer_lag_s > 0 else STATES_KINEMATIC


def body_velocities(
    vehicle: Vehicle, speed_mps: float, front_steer_rad: float, rear_steer_rad: float
) -> tuple[float, float]:
    """(V_w, Omega) that satisfy the no-slip constraints (4.50)-(4.51) at forward speed V_u."""
    a, b = vehicle.cg_to_front_m, vehicle.cg_to_rear_m
    tf, tr = math.tan(front_steer_rad), math.tan(rear_steer_rad)
    wb = a + b
    return speed_mps * (b * tf + a * tr) / wb, speed_mps * (tf - tr) / wb


def _steered(x, u, p: KinematicParams, rear: bool) -> np.ndarray:
    v = p.vehicle
    xs = x.tolist() if hasattr(x, "tolist") else list(x)
    us = u.tolist() if hasattr(u, "tolist") else list(u)
    psi, vu = xs[2], xs[3]
    lag = p.steer_lag_s > 0
    d_f, d_r = (xs[4], xs[5]) if lag else (us[0], us[1])
    cmd_r = us[1] if rear else 0.0
    vw, om = body_velocities(v, vu, d_f, d_r if rear else 0.0)
    drag = (
        v.rolling_resistance * v.mass_kg * GRAVITY_MPS2 * math.tanh(vu / p.rolling_speed_scale_mps)
    )
    c, s = math.cos(psi), math.sin(psi)
    dx = [vu * c - vw * s, vu * s + vw * c, om, (us[2] - drag) / v.mass_kg]
    if lag:
        dx += [(us[0] - d_f) / p.steer_lag_s, (cmd_r - d_r) / p.steer_lag_s]
    return np.array(dx)


def kinematic_double_steer(t: float, x, u, params: KinematicParams) -> np.ndarray:
    """Double-steer kinematic model; x per ``kinematic_state_names``, u per INPUTS_KINEMATIC."""
    return _steered(x, u, params, rear=True)


def kinematic_bicycle(t: float, x, u, params: KinematicParams) -> np.ndarray:
    """Front-steered kinematic bicycle/tricycle; the rear steer input is ignored."""
    return _steered(x, u, params, rear=False)


def diffdrive(t: float, x, u, params: KinematicParams) -> np.ndarray:
    """Differential drive: x = (X, Y, psi), u = (omega_L, omega_R) wheel spin rates."""
    v = params.vehicle
    r, d = v.wheel_radius_m, v.half_track_m
    psi = float(x[2])
    w_l, w_r = float(u[0]), float(u[1])
    speed = 0.5 * r * (w_r + w_l)
    return np.array([speed * math.cos(psi), speed * math.sin(psi), 0.5 * r * (w_r - w_l) / d])
