"""Double-steering LQR (chapter 9): inputs delta_f and delta_r, each with its own weight.

The design is ``lqr``'s on the error model with both steering columns of the
2-DOF B (equations.md): minimise integral(x' Q x + r_f delta_f^2 + r_r
delta_r^2). Nothing imposes a steering mode: the Riccati gain itself steers
both axles in phase for an offset (a sideways crab, which moves the vehicle
without turning it) and in counter phase for an orientation error (a yaw
moment), tests/test_lqr.py checks both signs.

The feedforward is the double-steer equilibrium on a constant-curvature path
with zero heading error (``concic.dynamics.tracking.steady_state``): the
rear axle steers out of the turn so the body stays tangent to the path,
which a front-steered vehicle cannot do (it keeps the sideslip -V_w/V).
``steer_lag_s`` optionally designs on the lag-augmented model (both lag
states fed back from the measured angles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from concic.controllers.base import Params, param
from concic.controllers.lqr import LqrController, schedule_min_speed_param, schedule_points_param
from concic.vehicles import Layout, Vehicle


@dataclass(frozen=True)
class DoubleSteerLqrParams(Params):
    q_offset: float = param(1.0, "weight q_1 on e_d^2 (1/m^2)", low=0.0, low_inclusive=False)
    q_heading: float = param(1.0, "weight q_2 on e_theta^2 (1/rad^2)", low=0.0)
    q_lateral_speed: float = param(0.0, "weight on V_w^2 (s^2/m^2)", low=0.0)
    q_yaw_rate: float = param(0.0, "weight on Omega^2 (s^2/rad^2)", low=0.0)
    r_front: float = param(1.0, "weight on delta_f^2 (1/rad^2)", low=0.0, low_inclusive=False)
    r_rear: float = param(1.0, "weight on delta_r^2 (1/rad^2)", low=0.0, low_inclusive=False)
    feedforward: bool = param(True, "curvature feedforward (zero-heading-error equilibrium)")
    steer_lag_s: float | None = param(
        None,
        "steering lag tau the design assumes (s); None or 0: an ideal actuator",
        low=0.0,
    )
    schedule_min_speed_mps: float = schedule_min_speed_param()
    schedule_points: int = schedule_points_param()


class DoubleSteerLqrController(LqrController):
    Params = DoubleSteerLqrParams
    name = "lqr_double"
    double_steer = True

    def __init__(self, params: DoubleSteerLqrParams | None = None) -> None:
        super().__init__(params)

    def design_lag_s(self, vehicle: Vehicle) -> float | None:
        tau = self.params.steer_lag_s
        return tau if tau else None

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        q = np.diag([p.q_offset, p.q_lateral_speed, p.q_yaw_rate, p.q_heading])
        return q, np.diag([p.r_front, p.r_rear])

    def _layouts(self):
        return (Layout.DOUBLE_STEER,)
