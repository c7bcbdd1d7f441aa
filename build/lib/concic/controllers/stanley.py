"""Stanley steering (the field's front-axle baseline; not in the thesis).

The reference point is the front axle. With e_f its offset (positive left)
and e_theta,f the heading error against the path at the front axle's nearest
point:

    delta_f = -k_heading e_theta,f - atan(k e_f / (v_soft + |V|))

On a front-steered kinematic bicycle the front axle's lateral velocity
across a straight path is V sin(theta + delta), so with k_heading = 1 the
front offset obeys e_f' = -V sin(atan(k e_f / (v_soft + V))): for small
offsets a first-order decay at rate k V / (v_soft + V). The heading then
follows at rate V / L: the linearised loop's eigenvalues are
-k V / (v_soft + V) and -V / L. v_soft keeps the gain finite at standstill
(no division by a vanishing speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from concic.controllers.base import STEERED_LAYOUTS, Params, param, require_layout, steer_command
from concic.core.types import Observation, Pose2D, SteerCommand
from concic.paths.base import Path, wrap_angle
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class StanleyParams(Params):
    k_per_s: float = param(2.0, "cross-track gain k (1/s)", low=0.0, low_inclusive=False)
    k_heading: float = param(1.0, "gain on the front axle's heading error", low=0.0)
    softening_speed_mps: float = param(
        0.2, "v_soft added to |V| in the cross-track term (m/s)", low=0.0, low_inclusive=False
    )


class StanleyController:
    Params = StanleyParams
    name = "stanley"

    def __init__(self, params: StanleyParams | None = None) -> None:
        self.params = params or StanleyParams()

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        require_layout(vehicle, self.name, STEERED_LAYOUTS)
        self.vehicle = vehicle
        self.path = path

    def __call__(self, observation: Observation) -> SteerCommand:
        p, st, e = self.params, observation.state, observation.errors
        a = self.vehicle.cg_to_front_m
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        xf, yf = st.x_m + a * c, st.y_m + a * s
        front = self.path.errors(
            Pose2D(xf, yf, st.yaw_rad), s_hint=e.s_m + a * math.cos(e.heading_error_rad)
        )
        speed = abs(st.forward_speed_mps) + p.softening_speed_mps
        delta = -p.k_heading * wrap_angle(front.heading_error_rad) - math.atan(
            p.k_per_s * front.offset_m / speed
        )
        return steer_command(observation, self.vehicle, delta)
