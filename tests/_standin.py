"""A tiny kinematic bicycle plant (CG reference) for closed-loop tests of controllers.

Used only where an independent, transparent plant is wanted: no slip, the
rear axle moves along the body axis, optional first-order steering lag. Explicit
Euler at the physics step, so a test can check the runner against its own
closed form without going through ``concic.plants``.
"""

from __future__ import annotations

import math

from concic.core.types import Pose2D, SteerCommand, VehicleState, WheelSpeedCommand, state_to_row


class KinematicStandIn:
    def __init__(self, vehicle, physics_dt_s=0.001, steer_lag_s=0.0):
        self.v = vehicle
        self._dt = physics_dt_s
        self.tau = steer_lag_s
        self.wheel_names = ()

    @property
    def physics_dt_s(self):
        return self._dt

    def reset(self, pose: Pose2D, speed_mps: float) -> VehicleState:
        self.t = 0.0
        self.x, self.y, self.psi = pose.x_m, pose.y_m, pose.yaw_rad
        self.speed = speed_mps
        self.df = self.dr = 0.0
        return self._state(0.0, 0.0)

    def set_disturbance(self, lateral_force_n=0.0, yaw_moment_nm=0.0):
        pass

    def _rates(self):
        a, b = self.v.cg_to_front_m, self.v.cg_to_rear_m
        if isinstance(self.cmd, WheelSpeedCommand):
            r, d = self.v.wheel_radius_m, self.v.half_track_m
            vu = 0.5 * r * (self.cmd.left_wheel_radps + self.cmd.right_wheel_radps)
            om = r * (self.cmd.right_wheel_radps - self.cmd.left_wheel_radps) / (2 * d)
            return vu, 0.0, om
        # general two-axle kinematics: lateral velocities at the axles vu*tan(delta)
        tf, tr = math.tan(self.df), math.tan(self.dr)
        vu = self.speed
        om = vu * (tf - tr) / (a + b)
        vw = vu * tf - a * om
        return vu, vw, om

    def step(self, command, n_steps=1, out=None):
        self.cmd = command
        for k in range(n_steps):
            if isinstance(command, SteerCommand):
                lim = self.v.max_steer_rad
                cf = max(-lim, min(lim, command.front_steer_rad))
                cr = max(-lim, min(lim, command.rear_steer_rad))
                if self.tau > 0:
                    self.df += self._dt * (cf - self.df) / self.tau
                    self.dr += self._dt * (cr - self.dr) / self.tau
                else:
                    self.df, self.dr = cf, cr
                if command.speed_mps is not None:
                    self.speed = command.speed_mps
            vu, vw, om = self._rates()
            c, s = math.cos(self.psi), math.sin(self.psi)
            self.x += self._dt * (vu * c - vw * s)
            self.y += self._dt * (vu * s + vw * c)
            self.psi += self._dt * om
            self.t += self._dt
            if out is not None:
                # the runner's per-physics-step buffer (concic.core.types.signal_names layout)
                out[k] = state_to_row(self._state(vw, om, vu))
        return self._state(vw, om, vu)

    def _state(self, vw, om, vu=None):
        return VehicleState(
            time_s=self.t,
            x_m=self.x,
            y_m=self.y,
            yaw_rad=self.psi,
            forward_speed_mps=self.speed if vu is None else vu,
            lateral_speed_mps=vw,
            yaw_rate_radps=om,
            front_steer_rad=self.df,
            rear_steer_rad=self.dr,
        )


class FailingController:
    """Steers straight, then raises at ``fail_at_s``: a controller bug mid-run."""

    fail_at_s = 1.0

    def reset(self, vehicle, path):
        pass

    def __call__(self, observation):
        if observation.time_s >= self.fail_at_s - 1e-9:
            raise RuntimeError("controller bug for the test")
        return SteerCommand(speed_mps=observation.speed_ref_mps)


class NanController:
    """Commands a NaN steering angle from ``nan_at_s`` on: the plant's state diverges."""

    nan_at_s = 1.0

    def reset(self, vehicle, path):
        pass

    def __call__(self, observation):
        steer = math.nan if observation.time_s >= self.nan_at_s - 1e-9 else 0.0
        return SteerCommand(front_steer_rad=steer, speed_mps=observation.speed_ref_mps)


class HangingController:
    """Steers straight, then never returns from ``hang_at_s`` on: a run that hangs (the
    sweeps' per-run time limit must stop it)."""

    hang_at_s = 0.1

    def reset(self, vehicle, path):
        pass

    def __call__(self, observation):
        import time

        while observation.time_s >= self.hang_at_s - 1e-9:
            time.sleep(0.01)
        return SteerCommand(speed_mps=observation.speed_ref_mps)


# --- tasks for the executor's chunk tests (importable by a worker, as this module is) -----


def square(x: float, log_dir: str | None = None) -> float:
    """x squared; with ``log_dir``, a file there per call, so a test can count the calls."""
    if log_dir is not None:
        import uuid
        from pathlib import Path

        (Path(log_dir) / f"{x:g}-{uuid.uuid4().hex}").touch()
    return x * x


def raises() -> None:
    raise ValueError("bad value in a task")


def spins() -> None:
    while True:
        pass


def kills_its_worker() -> None:
    """A crash no exception handler sees: the worker process is gone (after half a second,
    so the worker has told the scheduler about the tasks it finished before)."""
    import os
    import time

    time.sleep(0.5)
    os._exit(3)
