"""Pure pursuit (the field's geometric baseline; not in the thesis).

The reference point is the rear axle, which on a front-steered kinematic
bicycle moves along the body axis on a circle of curvature tan(delta)/L.
Pursuit picks the goal point: the path point ahead whose distance from the
rear axle is the look-ahead l_d, and steers onto the circle through both:

    kappa = 2 sin(alpha) / l_d,   delta_f = atan(L kappa)

with alpha the bearing of the goal in the body frame. Look-ahead:
l_d = max(min_lookahead_m, lookahead_m + lookahead_time_s * |V|).

Linearised on a straight path (rear-axle offset y, heading error theta;
goal lateral coordinate in the body frame -(y + l_d theta)):
y'' + (2 V / l_d) y' + (2 V^2 / l_d^2) y = 0, so omega_n = sqrt(2) V / l_d and
damping 1/sqrt(2), independent of speed in space (the settling distance is a
few l_d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from concic.controllers.base import STEERED_LAYOUTS, Params, param, require_layout, steer_command
from concic.core.types import Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class PurePursuitParams(Params):
    lookahead_m: float = param(0.8, "fixed part of the look-ahead distance l_d (m)", low=0.0)
    lookahead_time_s: float = param(
        0.0, "speed-proportional part of l_d: l_d += this * |V| (s)", low=0.0
    )
    min_lookahead_m: float = param(0.2, "lower bound of l_d (m)", low=0.0, low_inclusive=False)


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
        p = self.params
        return max(p.min_lookahead_m, p.lookahead_m + p.lookahead_time_s * abs(speed_mps))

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
