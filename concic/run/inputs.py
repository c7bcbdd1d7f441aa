"""What a scenario adds around the closed loop: speed reference, sensor errors, disturbances.

The speed the vehicle is asked to hold, the noisy, biased and delayed
measurement of the path errors the controller sees, the external side force
and yaw moment, and the steering misalignment added to the controller's
command. ``concic.run.runner`` wires them into the loop.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from concic.controllers.speed import (
    SPEED_REF_MAX_JERK_MPS3,
    RateLimiter,
    curvature_speed_limit,
)
from concic.core.errors import SimulationError
from concic.core.types import Observation, PathErrors, SteerCommand, WheelSpeedCommand
from concic.run.scenario import Scenario, SpeedSpec

# --- speed reference -----------------------------------------------------------------


def speed_range_mps(scenario: Scenario) -> tuple[float, float]:
    """The lowest and highest speed the scenario asks for (reference and initial speed)."""
    spec = scenario.speed
    if spec.mode == "constant":
        speeds = [spec.speed_mps]
    elif spec.mode == "profile":
        speeds = [v for _, v in spec.points]
    else:
        speeds = [spec.min_speed_mps, spec.max_speed_mps]
    if scenario.initial.speed_mps is not None:
        speeds.append(scenario.initial.speed_mps)
    return min(speeds), max(speeds)


class SpeedReference:
    """The speed the vehicle is asked to hold: constant, a profile, or curvature-limited.

    Curvature regulation (announced for the lost chapter 9 in sections 2.3-2.4: "the
    necessary adjustments on the vehicle speed according to variations in the path
    curvature"; concic's own derivation in ``concic.controllers.speed``, the one
    implementation shared with the ``speed_regulated`` controller): v_target =
    min(v_max, sqrt(a_lat,max / |kappa|max)) with |kappa|max taken over the
    previewed stretch [s, s + preview], clamped to v_min and rate-limited by the acceleration and
    deceleration bounds and jerk-limited (an S-curve, ``RateLimiter`` with
    ``max_jerk_mps3``).

    Why the jerk bound: the plants' PI speed loop (both poles at -w, w = 4
    1/s by default) has error E(s) = s^2 / (s + w)^2 times the reference, so
    a reference acceleration that drops from a to 0 at once (a ramp's corner)
    leaves the speed a / (e w) past the ramp's end (0.046 m/s for 0.5 m/s^2),
    and one that jumps from 0 to a overshoots a by e^-2 = 13.5 %. With the
    acceleration changing at most at j, the error is the jerk through t
    e^(-w t) (whose integral is 1/w^2), so the speed passes its target by at
    most j / w^2, and the acceleration passes a by at most j / (e w) (the
    largest integral of (1 - w t) e^(-w t)). The default j = 0.1 m/s^3 keeps
    these at 6.3 mm/s (under 1 % of any speed step above 0.63 m/s, e.g. 0.4 %
    of the spiral's 0.3 -> 2 m/s) and 0.0092 m/s^2 (under 2 % of a 0.5 m/s^2
    bound) for w = 4.
    """

    def __init__(
        self,
        spec: SpeedSpec,
        path: Any,
        control_dt_s: float,
        max_jerk_mps3: float = SPEED_REF_MAX_JERK_MPS3,
    ) -> None:
        self.spec = spec
        self.path = path
        self.dt = control_dt_s
        self._limiter = RateLimiter(spec.max_accel_mps2, spec.max_decel_mps2, max_jerk_mps3)
        if spec.mode == "profile":
            pts = np.asarray(spec.points, dtype=float)
            self._x, self._vals = pts[:, 0], pts[:, 1]

    @property
    def constant_mps(self) -> float | None:
        """The speed when the reference is constant, else None."""
        return self.spec.speed_mps if self.spec.mode == "constant" else None

    def start(self, speed_mps: float) -> None:
        """Seed the rate limiter with the vehicle's initial speed.

        Without it the limiter starts at its first target, so a vehicle that
        starts slower than the regulated speed is commanded a step to it (and
        its speed loop accelerates well past the acceleration bound).
        """
        self._limiter.reset(speed_mps)

    def target(self, t_s: float, s_m: float) -> float:
        spec = self.spec
        if spec.mode == "constant":
            return spec.speed_mps
        if spec.mode == "profile":
            x = t_s if spec.along == "time" else s_m
            return float(np.interp(x, self._x, self._vals))
        return curvature_speed_limit(
            self.path,
            s_m,
            preview_m=spec.preview_m,
            max_speed_mps=spec.max_speed_mps,
            max_lateral_accel_mps2=spec.max_lateral_accel_mps2,
            min_speed_mps=spec.min_speed_mps,
        )

    def __call__(self, t_s: float, s_m: float) -> float:
        target = self.target(t_s, s_m)
        if self.spec.mode != "curvature":
            return target
        return self._limiter(target, self.dt)


# --- sensors and disturbances ------------------------------------------------------------


class ErrorSensor:
    """Measured path errors: true errors + bias + Gaussian noise, delayed by whole steps."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        d = scenario.disturbances
        self.d = d
        self.rng = rng
        steps = round(d.measurement_delay_s / scenario.simulation.control_dt_s)
        self._queue: deque[PathErrors] = deque(maxlen=steps + 1)
        # a perfect sensor passes the true errors on (the generator serves only this sensor,
        # so skipping its draws changes no other number)
        self.perfect = steps == 0 and not any(
            (d.offset_bias_m, d.offset_noise_std_m, d.heading_bias_rad, d.heading_noise_std_rad)
        )

    def __call__(self, true: PathErrors) -> PathErrors:
        if self.perfect:
            return true
        d = self.d
        # draw both every step so the noise sequence does not depend on which std is zero
        n_off, n_head = self.rng.standard_normal(2)
        measured = PathErrors(
            s_m=true.s_m,
            offset_m=true.offset_m + d.offset_bias_m + d.offset_noise_std_m * n_off,
            heading_error_rad=true.heading_error_rad
            + d.heading_bias_rad
            + d.heading_noise_std_rad * n_head,
            curvature_per_m=true.curvature_per_m,
            path_heading_rad=true.path_heading_rad,
        )
        self._queue.append(measured)
        return self._queue[0]  # until the queue fills, the oldest measurement is held


def disturbance_at(scenario: Scenario, t_s: float) -> tuple[float, float]:
    """Body-frame lateral force (N) and yaw moment (N m) acting at time t."""
    d = scenario.disturbances
    force = d.side_wind_n
    moment = d.side_wind_n * d.side_wind_arm_m
    for p in d.pulses:
        if p.start_s <= t_s < p.start_s + p.duration_s:
            force += p.force_n
    return force, moment


def _controller_preview(controller: Any) -> tuple[float, ...]:
    from concic.run.closed_loop import DEFAULT_PREVIEW_M

    wanted = getattr(controller, "preview_distances_m", None)
    return tuple(wanted) if wanted else DEFAULT_PREVIEW_M


class ScenarioController:
    """The scenario's controller with what the scenario adds to its command.

    Fills the speed reference when the controller leaves the speed open and
    adds the steering misalignment (``disturbances.steer_offset_rad``) to the
    front command: the controller never knows about either.
    """

    def __init__(self, inner: Any, steer_offset_rad: float) -> None:
        self.inner = inner
        self.steer_offset_rad = steer_offset_rad
        self.preview_distances_m = _controller_preview(inner)

    def reset(self, vehicle: Any, path: Any) -> None:
        self.inner.reset(vehicle, path)

    def compiled_law(self) -> Any:
        """The inner controller's compiled law with the misalignment added, or None."""
        offer = getattr(self.inner, "compiled_law", None)
        law = offer() if offer is not None else None
        if law is None or self.steer_offset_rad == 0.0:
            return law
        return law.with_steer_offset(self.steer_offset_rad)

    def __call__(self, obs: Observation) -> Any:
        cmd = self.inner(obs)
        if isinstance(cmd, WheelSpeedCommand):
            return cmd
        if not isinstance(cmd, SteerCommand):
            raise SimulationError(obs.time_s, f"controller returned {cmd!r}, not a Command")
        speed = cmd.speed_mps
        if speed is None and cmd.drive_torque_nm is None:
            speed = obs.speed_ref_mps
        elif self.steer_offset_rad == 0.0:
            return cmd  # nothing to add: the controller's own (immutable) command
        return SteerCommand(
            front_steer_rad=cmd.front_steer_rad + self.steer_offset_rad,
            rear_steer_rad=cmd.rear_steer_rad,
            speed_mps=speed,
            drive_torque_nm=cmd.drive_torque_nm,
        )
