"""Proportional steering, the thesis's baseline (7.14 without the a*Omega term):

    delta_f = -(k_offset e_d + k_heading e_theta)

Defaults are the thesis's g = 0.6 with K_1 = K_2 = 1 (section 7.2.3). For the
kinematic bicycle (rear-axle offset y, e_d ~ y + b e_theta) the loop is
y'' + (V/L) k_theta' y' + (V^2/L) k_offset y = 0 with k_theta' = k_heading + b k_offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from concic.controllers.base import (
    STEERED_LAYOUTS,
    Params,
    guard_enabled,
    guard_scales,
    guard_speeds,
    interpolate_scales,
    param,
    require_layout,
    steer_command,
)
from concic.core.types import Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class ProportionalParams(Params):
    k_offset_rad_per_m: float = param(0.6, "steer per metre of offset e_d (rad/m)", low=0.0)
    k_heading: float = param(0.6, "steer per radian of heading error e_theta (rad/rad)", low=0.0)
    gain_guard: bool | None = param(
        None,
        "scale the gains down at speeds where the vehicle's dynamics would take the loop's "
        "damping (controllers.base.guard_scales); default: on while the gains are the "
        "defaults (sized for CONCIC III, where it never acts), off for gains you set",
    )


class ProportionalController:
    Params = ProportionalParams
    name = "proportional"

    def __init__(self, params: ProportionalParams | None = None) -> None:
        self.params = params or ProportionalParams()

    top_speed_mps: float | None = None  # set by plan_speeds; None: the vehicle's top speed

    def plan_speeds(self, low_mps: float, high_mps: float) -> None:
        """The speeds the coming run asks for (the runner calls this before ``reset``)."""
        self.top_speed_mps = float(high_mps)

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        require_layout(vehicle, self.name, STEERED_LAYOUTS)
        self.vehicle = vehicle
        p = self.params
        self.guard = None
        if guard_enabled(p, ("k_offset_rad_per_m", "k_heading")):
            speeds = guard_speeds(vehicle, self.top_speed_mps)
            self.guard = (
                speeds,
                guard_scales(
                    vehicle,
                    speeds,
                    lambda _v, s_d, s_t: np.array(
                        [s_d * p.k_offset_rad_per_m, 0.0, 0.0, s_t * p.k_heading]
                    ),
                ),
            )

    def __call__(self, observation: Observation) -> SteerCommand:
        p, e = self.params, observation.errors
        s_d = s_t = 1.0
        if self.guard is not None:
            s_d, s_t = interpolate_scales(*self.guard, observation.state.forward_speed_mps)
        delta = -(s_d * p.k_offset_rad_per_m * e.offset_m + s_t * p.k_heading * e.heading_error_rad)
        return steer_command(observation, self.vehicle, delta)
