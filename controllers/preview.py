"""Preview control: steer on the predicted future posture (announced in section 2.3 for the
lost chapter 9, "a feedforward action ... by estimating the future posture"; the design and
its results are lost, this law is concic's own).

The vehicle's pose is predicted ``horizon_s`` = T ahead from its present motion
(V_u, V_w and Omega held, so the CG moves on a circular arc), the predicted
pose is projected on the path near s + V T, and the slow-subsystem LQR gains
(``lqr_slow``, (7.30)-(7.36)) act on the predicted offset and orientation
error instead of the present ones:

    delta = delta_ss - [k_1, k_2] ([e_d, e_theta](t + T) - [0, e_theta,ss])

Projecting on the path ahead turns its coming curvature into an error before
the vehicle reaches it, which anticipates curves even without a
feedforward. Linearised on a straight path, the predicted errors are
P x with P = [[1, T, V T^2/2, V T], [0, 0, T, 1]] on x = [e_d, V_w, Omega,
e_theta]: the law is the state feedback -[k_1, k_2] P x, whose closed-loop
eigenvalues tests/test_lqr.py uses to bound the settling time.

The trim is ``lqr``'s (``trim_curvatures``): front-steer trim filtered over b,
leading by the steering lag the design knows (``steer_lag_s``, the vehicle's
by default) so the lagged angle arrives on time; e_theta,ss is the steady
sideslip at the predicted point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from concic.controllers.base import (
    STEERED_LAYOUTS,
    Params,
    guarded_speed,
    param,
    require_layout,
    steer_command,
)
from concic.controllers.lqr import (
    LqrController,
    schedule_min_speed_param,
    schedule_points_param,
    speed_schedule,
    trim_curvatures,
)
from concic.controllers.lqr_slow import SlowLqrController, SlowLqrParams
from concic.core.types import Observation, Pose2D, SteerCommand, VehicleState
from concic.paths.base import Path
from concic.vehicles import Vehicle

SMALL_TURN_RAD = 1e-6
"""Below this |Omega T| the arc prediction uses its series (no division by Omega)."""


def predict_pose(state: VehicleState, horizon_s: float) -> Pose2D:
    """The CG pose after ``horizon_s`` with V_u, V_w and Omega held (a circular arc)."""
    vu, vw, om = state.forward_speed_mps, state.lateral_speed_mps, state.yaw_rate_radps
    turn = om * horizon_s
    if abs(turn) > SMALL_TURN_RAD:
        sin_term = math.sin(turn) / om  # integral of cos(Omega t) over the horizon
        cos_term = (1.0 - math.cos(turn)) / om  # integral of sin(Omega t)
    else:
        sin_term = horizon_s * (1.0 - turn * turn / 6.0)
        cos_term = horizon_s * turn / 2.0
    du = vu * sin_term - vw * cos_term  # body-frame displacement at the start pose
    dw = vu * cos_term + vw * sin_term
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    return Pose2D(state.x_m + c * du - s * dw, state.y_m + s * du + c * dw, state.yaw_rad + turn)


@dataclass(frozen=True)
class PreviewParams(Params):
    horizon_s: float = param(0.3, "prediction horizon T (s)", low=0.0, high=5.0)
    q_offset: float = param(1.0, "weight q_1 on the offset (1/m^2)", low=0.0, low_inclusive=False)
    q_heading: float = param(1.0, "weight q_2 on the orientation error (1/rad^2)", low=0.0)
    r_steer: float = param(1.0, "weight R on delta_f^2 (1/rad^2)", low=0.0, low_inclusive=False)
    feedforward: bool = param(True, "trim on the path's curvature (understeer term included)")
    steer_lag_s: float | None = param(
        None,
        "steering lag the trim leads by (s); None: the vehicle's steer_lag_s",
        low=0.0,
    )
    schedule_min_speed_mps: float = schedule_min_speed_param()
    schedule_points: int = schedule_points_param()


class PreviewController:
    Params = PreviewParams
    name = "preview"

    def __init__(self, params: PreviewParams | None = None) -> None:
        self.params = params or PreviewParams()

    top_speed_mps: float | None = None  # set by plan_speeds; None: the vehicle's top speed
    plan_speeds = LqrController.plan_speeds

    def check_fit(self, vehicle: Vehicle, path: Path) -> None:
        """``reset``'s refusal (a layout it cannot steer) without designing the schedule."""
        require_layout(vehicle, self.name, STEERED_LAYOUTS)

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        self.check_fit(vehicle, path)
        p = self.params
        self.vehicle, self.path = vehicle, path
        slow = SlowLqrController(
            SlowLqrParams(q_offset=p.q_offset, q_heading=p.q_heading, r_steer=p.r_steer)
        )
        self.schedule = speed_schedule(vehicle, p, slow.design_slow, self.top_speed_mps)
        lag = vehicle.steer_lag_s if p.steer_lag_s is None else p.steer_lag_s
        self.lead_s = lag

    def predicted_errors(self, observation: Observation, speed_mps: float):
        """Offset, heading error and arc length of the predicted pose."""
        pose = predict_pose(observation.state, self.params.horizon_s)
        hint = observation.errors.s_m + speed_mps * self.params.horizon_s
        return self.path.errors(pose, s_hint=hint)

    def __call__(self, observation: Observation) -> SteerCommand:
        p = self.params
        speed = guarded_speed(observation.state.forward_speed_mps)
        point = self.schedule.at(speed)
        pred = self.predicted_errors(observation, speed)
        k_state, k_input = 0.0, 0.0
        if p.feedforward:
            b = self.vehicle.cg_to_rear_m
            k_state, _ = trim_curvatures(self.path, pred.s_m, b)
            _, k_input = trim_curvatures(self.path, observation.errors.s_m, b, speed * self.lead_s)
        errors = np.array([pred.offset_m, pred.heading_error_rad])
        reference = np.array([0.0, point.x_ff[3] * k_state])
        delta = float(point.u_ff[0] * k_input - point.gain[0] @ (errors - reference))
        return steer_command(observation, self.vehicle, delta)
