"""The thesis's nonlinear steering law (7.13)-(7.15), in equations.md's signs:

    delta_0 = atan((a Omega - V sin e_theta) / (V cos e_theta))     (7.13)
    delta_f = g [K_1 delta_0 - K_2 e_d]                               (7.15)

delta_0 is the front steer angle that leaves the front tyre without slip
(7.11) when the CG velocity points along the path. It is evaluated with
atan2, which equals the atan above for |e_theta| < pi/2 and needs no division
by the speed. Cancelling a*Omega gives the proportional law
-g (K_1 e_theta + K_2 e_d). Thesis settings (the defaults): g = 0.6,
K_1 = K_2 = 1; above g = 1.5 the response hunts. The yaw-rate term is a
positive feedback of gain g K_1 a / V on Omega: kinematically Omega = V delta/L,
so it scales the effective gain by 1/(1 - g K_1 a/L) and the law loses
stability near g K_1 = L/a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from concic.controllers.base import STEERED_LAYOUTS, Params, param, require_layout, steer_command
from concic.core.types import Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class NonlinearParams(Params):
    g: float = param(0.6, "overall tuning factor g (7.15)", low=0.0)
    k_1: float = param(1.0, "weight K_1 of the zero-slip angle delta_0", low=0.0)
    k_2: float = param(1.0, "weight K_2 of the offset e_d (rad/m)", low=0.0)


class NonlinearController:
    Params = NonlinearParams
    name = "nonlinear"

    def __init__(self, params: NonlinearParams | None = None) -> None:
        self.params = params or NonlinearParams()

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        require_layout(vehicle, self.name, STEERED_LAYOUTS)
        self.vehicle = vehicle

    def __call__(self, observation: Observation) -> SteerCommand:
        p, e, st = self.params, observation.errors, observation.state
        v = st.forward_speed_mps
        a = self.vehicle.cg_to_front_m
        e_theta = e.heading_error_rad
        delta_0 = math.atan2(a * st.yaw_rate_radps - v * math.sin(e_theta), v * math.cos(e_theta))
        delta = p.g * (p.k_1 * delta_0 - p.k_2 * e.offset_m)
        return steer_command(observation, self.vehicle, delta)
