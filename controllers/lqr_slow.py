"""The thesis's optimal controller (7.30)-(7.36): LQR on the slow subsystem only.

The error model (7.22)-(7.25) splits into a slow kinematic pair (offset,
orientation; a double pole at the origin, Jordan block (7.33)) and two fast
2-DOF poles (``concic.dynamics.tracking.slow_fast_split``). The fast modes
decay almost at once, so the design minimises

    J = integral(q_1 z_1^2 + q_2 z_2^2 + R delta^2) dt                 (7.30)

on the 2-state slow subsystem z' = A_s z + b_s delta (7.34), giving
delta = -R^-1 b_s' K z (7.35) with K from the Riccati equation (7.36),
solved by python-control. The slow coordinates are z = [e_d, e_theta] plus
fast corrections (M [V_w, Omega]); with the fast states at rest they are the
errors themselves, so q_1, q_2 weigh offset and orientation.

``model = "kinematic"`` designs on the kinematic limit instead (rear-axle
reference, e_y' = V e_theta, e_theta' = (V/L) delta), where the gains have
the closed form k_1 = sqrt(q_1/R), k_2 = sqrt(q_2/R + 2 L k_1) for any V;
the rear-axle offset is formed from the CG's errors as e_d - b e_theta.

A curvature feedforward (on by default) adds the error model's equilibrium on
a constant-curvature path (the understeer term included), with the curvature
filtered over the last b metres as a front-steered CG needs (``lqr``'s
``trim_curvatures``), so the controller does not trade offset for sideslip on
a curve. The slow
gains are scheduled on speed like ``lqr``'s.
"""

from __future__ import annotations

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
    GainPoint,
    LqrController,
    lqr_gain,
    schedule_min_speed_param,
    schedule_points_param,
    speed_schedule,
    tracking_state,
    trim_curvatures,
)
from concic.core.types import Observation, SteerCommand
from concic.dynamics.tracking import (
    kinematic_slow_subsystem,
    slow_fast_split,
    steady_state,
    tracking_model,
)
from concic.paths.base import Path
from concic.vehicles import Vehicle


def slow_lqr_gain(a_slow: np.ndarray, b_slow: np.ndarray, q_1: float, q_2: float, r: float):
    """[k_1, k_2] of (7.35)-(7.36) for the 2-state slow subsystem."""
    return lqr_gain(a_slow, b_slow, np.diag([q_1, q_2]), np.array([[r]]))[0]


@dataclass(frozen=True)
class SlowLqrParams(Params):
    q_offset: float = param(1.0, "weight q_1 on the offset (1/m^2)", low=0.0, low_inclusive=False)
    q_heading: float = param(1.0, "weight q_2 on the orientation error (1/rad^2)", low=0.0)
    r_steer: float = param(1.0, "weight R on delta_f^2 (1/rad^2)", low=0.0, low_inclusive=False)
    model: str = param(
        "dynamic",
        "slow subsystem of the dynamic error model, or its kinematic limit",
        choices=("dynamic", "kinematic"),
    )
    feedforward: bool = param(True, "curvature feedforward with the understeer term")
    schedule_min_speed_mps: float = schedule_min_speed_param()
    schedule_points: int = schedule_points_param()


class SlowLqrController:
    Params = SlowLqrParams
    name = "lqr_slow"

    def __init__(self, params: SlowLqrParams | None = None) -> None:
        self.params = params or SlowLqrParams()

    def design_slow(self, vehicle: Vehicle, speed_mps: float) -> GainPoint:
        """[k_1, k_2] on the slow coordinates, with the error model's trim per unit kappa."""
        p = self.params
        model = tracking_model(vehicle, speed_mps)
        x_ff, u_ff = steady_state(model, 1.0)
        if p.model == "kinematic":
            a_s, b_s = kinematic_slow_subsystem(vehicle.wheelbase_m, speed_mps)
            # kinematic trim with the CG on the path: delta = L kappa, the CG's sideslip
            # b kappa, so e_theta = -b kappa
            b = vehicle.cg_to_rear_m
            x_ff = np.array([0.0, b * speed_mps, speed_mps, -b])
            u_ff = np.array([vehicle.wheelbase_m])
        else:
            split = slow_fast_split(model.a, model.b)
            a_s, b_s = split.a_slow, split.b_slow
        k = slow_lqr_gain(a_s, b_s, p.q_offset, p.q_heading, p.r_steer)
        return GainPoint(speed_mps, k[None, :], x_ff, u_ff)

    def slow_rows(self, vehicle: Vehicle, speed_mps: float) -> np.ndarray:
        """z = rows @ x: the slow coordinates from x = [e_d, V_w, Omega, e_theta]."""
        if self.params.model == "kinematic":
            # rear-axle offset e_d - b e_theta, and e_theta
            return np.array([[1.0, 0.0, 0.0, -vehicle.cg_to_rear_m], [0.0, 0.0, 0.0, 1.0]])
        model = tracking_model(vehicle, speed_mps)
        return slow_fast_split(model.a, model.b).slow_rows

    def design(self, vehicle: Vehicle, speed_mps: float) -> GainPoint:
        """Gain on the measured state x = [e_d, V_w, Omega, e_theta] (z = rows @ x)."""
        slow = self.design_slow(vehicle, speed_mps)
        rows = self.slow_rows(vehicle, speed_mps)
        return GainPoint(speed_mps, slow.gain @ rows, slow.x_ff, slow.u_ff)

    top_speed_mps: float | None = None  # set by plan_speeds; None: the vehicle's top speed
    plan_speeds = LqrController.plan_speeds

    def check_fit(self, vehicle: Vehicle, path: Path) -> None:
        """``reset``'s refusal (a layout it cannot steer) without designing the schedule."""
        require_layout(vehicle, self.name, STEERED_LAYOUTS)

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        self.check_fit(vehicle, path)
        self.vehicle, self.path = vehicle, path
        self.schedule = speed_schedule(vehicle, self.params, self.design, self.top_speed_mps)

    def __call__(self, observation: Observation) -> SteerCommand:
        point = self.schedule.at(guarded_speed(observation.state.forward_speed_mps))
        kappa = 0.0
        if self.params.feedforward:
            b = self.vehicle.cg_to_rear_m
            kappa, _ = trim_curvatures(self.path, observation.errors.s_m, b)
        x = tracking_state(observation)
        delta = float(point.u_ff[0] * kappa - point.gain[0] @ (x - point.x_ff * kappa))
        return steer_command(observation, self.vehicle, delta)
