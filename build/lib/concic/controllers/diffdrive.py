"""Differential-drive path tracking (thesis section 7.4; its text is lost, derived here).

Kinematics of two driven side wheels at y = +/-d, radius r (the reference
point is the axle's midpoint, the CG of the diffdrive preset):

    V = r (omega_R + omega_L) / 2,   Omega = r (omega_R - omega_L) / (2 d)

and against a path of curvature kappa

    e_d' = V sin e_theta,   e_theta' = Omega - V kappa cos e_theta / (1 - kappa e_d).

The yaw-rate command is the steady-state term that holds the errors at zero
(the path's own turn rate) plus a linear feedback of the two errors:

    Omega = V kappa cos e_theta / (1 - kappa e_d) - (sgn(V) k_offset e_d + k_heading e_theta)
    omega_R,L = (V +/- d Omega) / r

Linearised on a straight path: e_d'' + k_heading e_d' + |V| k_offset e_d = 0,
so omega_n = sqrt(|V| k_offset) and damping k_heading / (2 omega_n); the
defaults (2.25, 3.0) put a double pole at -1.5 1/s at 1 m/s. The sgn(V) keeps
the loop stable when reversing. Wheel speeds are kept within
max_wheel_speed_radps (default: the vehicle's max speed over r), turning
first: the forward speed gives way to the yaw-rate command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from concic.controllers.base import Params, param, require_layout
from concic.core.types import Observation, WheelSpeedCommand
from concic.paths.base import Path
from concic.vehicles import Layout, Vehicle

CURVATURE_GUARD = 0.1
"""Smallest 1 - kappa e_d used in the feedforward: the offset's own curvature centre
is a singularity of the path frame, and a vehicle that close has left the path."""


@dataclass(frozen=True)
class DiffDriveParams(Params):
    k_offset_per_ms: float = param(
        2.25, "yaw-rate command per metre of offset per m/s of speed (1/(m s))", low=0.0
    )
    k_heading_per_s: float = param(
        3.0, "yaw-rate command per radian of heading error (1/s)", low=0.0
    )
    feedforward: bool = param(True, "add the path's turn rate V kappa (steady-state term)")
    max_wheel_speed_radps: float | None = param(
        None, "wheel spin-rate limit (rad/s); default max_speed_mps / wheel_radius_m", low=0.0
    )


class DiffDriveController:
    Params = DiffDriveParams
    name = "diffdrive"

    def __init__(self, params: DiffDriveParams | None = None) -> None:
        self.params = params or DiffDriveParams()

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        require_layout(vehicle, self.name, (Layout.DIFFDRIVE,))
        self.vehicle = vehicle
        limit = self.params.max_wheel_speed_radps
        self.max_wheel_radps = (
            vehicle.max_speed_mps / vehicle.wheel_radius_m if limit is None else limit
        )

    def yaw_rate_radps(self, speed_mps: float, offset_m: float, heading_rad: float, kappa: float):
        p = self.params
        sign = 1.0 if speed_mps >= 0.0 else -1.0
        omega = -(sign * p.k_offset_per_ms * offset_m + p.k_heading_per_s * heading_rad)
        if p.feedforward and kappa != 0.0:
            omega += (
                speed_mps
                * kappa
                * math.cos(heading_rad)
                / max(1.0 - kappa * offset_m, CURVATURE_GUARD)
            )
        return omega

    def __call__(self, observation: Observation) -> WheelSpeedCommand:
        v, e = self.vehicle, observation.errors
        r, d = v.wheel_radius_m, v.half_track_m
        speed = observation.speed_ref_mps
        omega = self.yaw_rate_radps(speed, e.offset_m, e.heading_error_rad, e.curvature_per_m)
        rim = self.max_wheel_radps * r  # fastest a wheel's rim may move (m/s)
        omega = max(-rim / d, min(rim / d, omega))
        room = rim - d * abs(omega)
        speed = max(-room, min(room, speed))
        return WheelSpeedCommand(
            left_wheel_radps=(speed - d * omega) / r, right_wheel_radps=(speed + d * omega) / r
        )
