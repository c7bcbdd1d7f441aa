"""Pure pursuit (the field's geometric baseline; not in the thesis).

The reference point is the rear axle, which on a front-steered kinematic
bicycle moves along the body axis on a circle of curvature tan(delta)/L.
Pursuit picks the goal point: the path point ahead whose distance from the
rear axle is the look-ahead l_d, and steers onto the circle through both:

    kappa = 2 sin(alpha) / l_d,   delta_f = atan(L kappa)

with alpha the bearing of the goal in the body frame. Look-ahead:
l_d = max(min_lookahead_m, l_0 + lookahead_time_s * |V|), with l_0 = lookahead_m when set.

By default l_0 comes from the vehicle, since one number cannot serve a 0.8 m AGV and a car:
l_0 = max(L, sqrt(2) V T, V t_r), T the steering lag plus the slowest time constant of the
2-DOF model at speed V (``response_time_s``), t_r = 0.4 s. The linearised loop below has
omega_n = sqrt(2) V / l_d, so the T term keeps omega_n <= 1 / T: the dynamics pure pursuit
ignores cost it at most about 45 degrees of phase at the loop's bandwidth. The t_r term bounds
what an offset e asks of the tyres: curvature 2 e / l_d^2, so a lateral acceleration
2 e V^2 / l_d^2 <= 2 e / t_r^2 = 12.5 e / s^2 (2.5 m/s^2 for 20 cm). A look-ahead shorter than
the wheelbase makes the gain 2 L / l_d^2 saturate the steering. CONCIC III (L = 0.8 m,
T <= 0.15 s up to its 2 m/s) gets l_0 = L = 0.8 m at every speed.

Linearised on a straight path (rear-axle offset y, heading error theta;
goal lateral coordinate in the body frame -(y + l_d theta)):
y'' + (2 V / l_d) y' + (2 V^2 / l_d^2) y = 0, so omega_n = sqrt(2) V / l_d and
damping 1/sqrt(2), independent of speed in space (the settling distance is a
few l_d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from concic.controllers.base import (
    STEERED_LAYOUTS,
    Params,
    param,
    require_layout,
    response_time_s,
    steer_command,
)
from concic.core.types import Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class PurePursuitParams(Params):
    lookahead_m: float | None = param(
        None,
        "fixed part of the look-ahead distance l_d (m); default: from the vehicle, "
        "max(L, sqrt(2) V T, 0.4 s V) with T the vehicle's response time at V",
        low=0.0,
    )
    lookahead_time_s: float = param(
        0.0, "speed-proportional part of l_d: l_d += this * |V| (s)", low=0.0
    )
    min_lookahead_m: float = param(0.2, "lower bound of l_d (m)", low=0.0, low_inclusive=False)


LOOKAHEAD_TIME_S = 0.4
"""t_r of the default look-ahead (module docstring)."""


def vehicle_lookahead_m(vehicle: Vehicle, speed_mps: float) -> float:
    """The default fixed look-ahead l_0 = max(L, sqrt(2) V T) of the module docstring."""
    reach_m = math.sqrt(2.0) * speed_mps * response_time_s(vehicle, speed_mps)
    reach_m = max(reach_m, LOOKAHEAD_TIME_S * speed_mps)
    return max(vehicle.wheelbase_m, min(reach_m, 1e6))  # an unstable vehicle: look far


class PurePursuitController:
    Params = PurePursuitParams
    name = "pure_pursuit"

    def __init__(self, params: PurePursuitParams | None = None) -> None:
        self.params = params or PurePursuitParams()

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        require_layout(vehicle, self.name, STEERED_LAYOUTS)
        self.vehicle = vehicle
        self.path = path

    def lookahead_m(self, speed_mps: float) -> float:
        """l_d at ``speed_mps`` (module docstring); the default needs ``reset`` first."""
        p = self.params
        speed = abs(speed_mps)
        base = vehicle_lookahead_m(self.vehicle, speed) if p.lookahead_m is None else p.lookahead_m
        return max(p.min_lookahead_m, base + p.lookahead_time_s * speed)

    def goal_s(self, x_m: float, y_m: float, s_near_m: float, lookahead_m: float) -> float:
        """Arc length ahead of s_near whose path point lies lookahead_m from (x, y).

        Bisection on the distance, which grows along the path ahead of the
        nearest point for any look-ahead shorter than the curvature radius; if
        the rear axle is farther than l_d from the path, the nearest point is
        the goal (steer straight at the path).
        """
        path = self.path

        def dist(s: float) -> float:
            pose = path.pose(s)
            return math.hypot(pose.x_m - x_m, pose.y_m - y_m)

        lo, hi = s_near_m, s_near_m + 2.0 * lookahead_m
        if dist(lo) >= lookahead_m:
            return lo
        if not path.closed:
            # beyond the end the path runs on straight, so a goal always exists
            hi = max(hi, lo + lookahead_m)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if dist(mid) < lookahead_m:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def __call__(self, observation: Observation) -> SteerCommand:
        st, e = observation.state, observation.errors
        v = self.vehicle
        b, wb = v.cg_to_rear_m, v.wheelbase_m
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        xr, yr = st.x_m - b * c, st.y_m - b * s
        # the rear axle's nearest point sits about b cos(e_theta) behind the CG's
        hint = e.s_m - b * math.cos(e.heading_error_rad)
        s_rear = self.path.project(xr, yr, s_hint=hint)
        l_d = self.lookahead_m(st.forward_speed_mps)
        goal = self.path.pose(self.goal_s(xr, yr, s_rear, l_d))
        dx, dy = goal.x_m - xr, goal.y_m - yr
        lateral = -dx * s + dy * c  # goal's body-frame W coordinate = l_d sin(alpha)
        dist = max(math.hypot(dx, dy), 1e-9)
        kappa = 2.0 * lateral / (dist * dist)
        return steer_command(observation, v, math.atan(wb * kappa))
