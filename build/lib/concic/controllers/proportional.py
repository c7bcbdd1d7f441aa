"""Proportional steering, the thesis's baseline (7.14 without the a*Omega term):

    delta_f = -(k_offset e_d + k_heading e_theta)

Defaults are the thesis's g = 0.6 with K_1 = K_2 = 1 (section 7.2.3). For the
kinematic bicycle (rear-axle offset y, e_d ~ y + b e_theta) the loop is
y'' + (V/L) k_theta' y' + (V^2/L) k_offset y = 0 with k_theta' = k_heading + b k_offset.
"""

from __future__ import annotations

from dataclasses import dataclass

from concic.controllers.base import STEERED_LAYOUTS, Params, param, require_layout, steer_command
from concic.core.types import Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class ProportionalParams(Params):
    k_offset_rad_per_m: float = param(0.6, "steer per metre of offset e_d (rad/m)", low=0.0)
    k_heading: float = param(0.6, "steer per radian of heading error e_theta (rad/rad)", low=0.0)


class ProportionalController:
    Params = ProportionalParams
    name = "proportional"

    def __init__(self, params: ProportionalParams | None = None) -> None:
        self.params = params or ProportionalParams()

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        require_layout(vehicle, self.name, STEERED_LAYOUTS)
        self.vehicle = vehicle

    def __call__(self, observation: Observation) -> SteerCommand:
        p, e = self.params, observation.errors
        delta = -(p.k_offset_rad_per_m * e.offset_m + p.k_heading * e.heading_error_rad)
        return steer_command(observation, self.vehicle, delta)
