"""The minimal closed loop: plant + controller + path, sampled at the control rate.

API
---
``simulate(plant, controller, path, vehicle, *, duration_s, control_dt_s,
initial_offset_m=0, initial_heading_error_rad=0, speed_mps,
preview_distances_m=(0.5, 1.0, 2.0), stop_at_path_end=True, max_offset_m=None,
hooks=None) -> ClosedLoopTrace``

One control step: the plant's state is projected on the path (warm-started
``PathTracker``), an ``Observation`` is formed (state, errors, preview at
s + distances, the speed reference), the controller returns a ``Command``,
and the plant holds it for ``control_dt_s / plant.physics_dt_s`` physics
steps (which must be a whole number, else ``InputError``). The vehicle starts
on the path at s = 0, displaced ``initial_offset_m`` to the left and turned by
``initial_heading_error_rad``, at ``speed_mps``.

The run ends at ``duration_s``, when an open path's end is reached
(``stop_at_path_end``), or when |e_d| exceeds ``max_offset_m``; the trace's
``stop_reason`` says which. Non-finite states raise ``SimulationError``.

Trace rows are the control instants: row k holds the time, the state and
errors seen at that instant and the command then applied (so the last row's
command is the one that would follow).

Extension points for the scenario runner (all optional, in ``Hooks``):
- ``observe(obs) -> obs``: sensor noise, delay or quantisation on what the
  controller sees (the trace records the true errors and state);
- ``before_step(k, time_s, plant)``: disturbances (``plant.set_disturbance``);
- ``after_step(k, obs, command, state, physics_rows)``: recording; with
  ``Hooks.physics_rows = True`` the plant fills a per-physics-step buffer in
  the ``concic.core.types.signal_names`` layout and it is passed here.
The pieces (``start_pose``, ``observe``, ``command_row``) are public too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from concic.core.errors import InputError, SimulationError
from concic.core.types import (
    Command,
    Observation,
    PathErrors,
    Plant,
    Pose2D,
    SteerCommand,
    VehicleState,
    WheelSpeedCommand,
    signal_names,
    state_to_row,
)
from concic.paths.base import Path, PathTracker
from concic.vehicles import Vehicle

ERROR_NAMES = ("s_m", "offset_m", "heading_error_rad", "curvature_per_m")
STEER_COMMAND_NAMES = ("front_steer_rad", "rear_steer_rad", "speed_mps")
WHEEL_COMMAND_NAMES = ("left_wheel_radps", "right_wheel_radps")
DEFAULT_PREVIEW_M = (0.5, 1.0, 2.0)
PATH_END_MARGIN_M = 1e-6


@dataclass(frozen=True)
class Hooks:
    """Optional callbacks around each control step (see the module docstring)."""

    observe: Callable[[Observation], Observation] | None = None
    before_step: Callable[[int, float, Plant], None] | None = None
    after_step: (
        Callable[[int, Observation, Command, VehicleState, np.ndarray | None], None] | None
    ) = None
    physics_rows: bool = False


@dataclass(frozen=True)
class ClosedLoopTrace:
    """Control-rate record of one run; column names sit beside each array."""

    time_s: np.ndarray  # (n,)
    errors: np.ndarray  # (n, 4) in ERROR_NAMES order
    commands: np.ndarray  # (n, m) in command_names order
    states: np.ndarray  # (n, k) in state_names order (concic.core.types.signal_names)
    command_names: tuple[str, ...]
    state_names: tuple[str, ...]
    stop_reason: str  # "duration" | "path_end" | "max_offset"
    error_names: tuple[str, ...] = field(default=ERROR_NAMES)

    @property
    def offset_m(self) -> np.ndarray:
        return self.errors[:, 1]

    @property
    def heading_error_rad(self) -> np.ndarray:
        return self.errors[:, 2]

    @property
    def s_m(self) -> np.ndarray:
        return self.errors[:, 0]

    def state(self, name: str) -> np.ndarray:
        return self.states[:, self.state_names.index(name)]

    def command(self, name: str) -> np.ndarray:
        return self.commands[:, self.command_names.index(name)]


def steps_per_control(control_dt_s: float, physics_dt_s: float) -> int:
    """Physics steps per control step; refuses a control step that is not a whole multiple."""
    if not (math.isfinite(control_dt_s) and control_dt_s > 0.0):
        raise InputError("closed loop", "control_dt_s", f"must be > 0, got {control_dt_s!r}")
    n = round(control_dt_s / physics_dt_s)
    if n < 1 or abs(n * physics_dt_s - control_dt_s) > 1e-9 * max(control_dt_s, 1e-12):
        raise InputError(
            "closed loop",
            "control_dt_s",
            f"must be a whole multiple of the plant's physics step {physics_dt_s:g} s, "
            f"got {control_dt_s:g} s",
        )
    return n


def start_pose(path: Path, offset_m: float = 0.0, heading_error_rad: float = 0.0) -> Pose2D:
    """The pose at s = 0 displaced offset_m to the left and turned by heading_error_rad."""
    return path.offset_pose(0.0, offset_m, heading_error_rad)


def observe(
    state: VehicleState,
    errors: PathErrors,
    path: Path,
    preview_distances_m: Sequence[float],
    speed_ref_mps: float,
) -> Observation:
    """The true observation at a control instant."""
    return Observation(
        time_s=state.time_s,
        state=state,
        errors=errors,
        preview=path.preview(errors.s_m, preview_distances_m),
        speed_ref_mps=speed_ref_mps,
        path_length_m=math.inf if path.closed else path.length_m,
    )


def command_row(command: Command) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """Column names and values of a command for the trace."""
    if isinstance(command, SteerCommand):
        speed = math.nan if command.speed_mps is None else command.speed_mps
        return STEER_COMMAND_NAMES, (command.front_steer_rad, command.rear_steer_rad, speed)
    if isinstance(command, WheelSpeedCommand):
        return WHEEL_COMMAND_NAMES, (command.left_wheel_radps, command.right_wheel_radps)
    raise TypeError(
        f"a controller must return a SteerCommand or WheelSpeedCommand, got {command!r}"
    )


def _check_finite(state: VehicleState) -> None:
    values = (state.x_m, state.y_m, state.yaw_rad, state.forward_speed_mps, state.lateral_speed_mps)
    if not all(math.isfinite(v) for v in (*values, state.yaw_rate_radps)):
        raise SimulationError(state.time_s, "non-finite vehicle state")


def simulate(
    plant: Plant,
    controller,
    path: Path,
    vehicle: Vehicle,
    *,
    duration_s: float,
    control_dt_s: float,
    speed_mps: float,
    initial_offset_m: float = 0.0,
    initial_heading_error_rad: float = 0.0,
    preview_distances_m: Sequence[float] = DEFAULT_PREVIEW_M,
    stop_at_path_end: bool = True,
    max_offset_m: float | None = None,
    hooks: Hooks | None = None,
) -> ClosedLoopTrace:
    """Run ``controller`` on ``plant`` along ``path``; see the module docstring."""
    hooks = hooks or Hooks()
    n_sub = steps_per_control(control_dt_s, plant.physics_dt_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise InputError("closed loop", "duration_s", f"must be > 0, got {duration_s!r}")
    n_steps = math.floor(duration_s / control_dt_s + 1e-9)
    names = signal_names(tuple(plant.wheel_names))
    buffer = np.empty((n_sub, len(names))) if hooks.physics_rows else None

    controller.reset(vehicle, path)
    state = plant.reset(start_pose(path, initial_offset_m, initial_heading_error_rad), speed_mps)
    tracker = PathTracker(path, s_start_m=0.0)
    times, errors, commands, states = [], [], [], []
    command_names: tuple[str, ...] = ()
    stop_reason = "duration"
    for k in range(n_steps + 1):
        _check_finite(state)
        err = tracker.errors(state.pose)
        obs = observe(state, err, path, preview_distances_m, speed_mps)
        seen = hooks.observe(obs) if hooks.observe else obs
        command = controller(seen)
        command_names, values = command_row(command)
        times.append(state.time_s)
        errors.append((err.s_m, err.offset_m, err.heading_error_rad, err.curvature_per_m))
        commands.append(values)
        states.append(state_to_row(state))
        if max_offset_m is not None and abs(err.offset_m) > max_offset_m:
            stop_reason = "max_offset"
            break
        if stop_at_path_end and not path.closed and err.s_m >= path.length_m - PATH_END_MARGIN_M:
            stop_reason = "path_end"
            break
        if k == n_steps:
            break
        if hooks.before_step:
            hooks.before_step(k, state.time_s, plant)
        state = plant.step(command, n_sub, buffer)
        if hooks.after_step:
            hooks.after_step(k, seen, command, state, buffer)
    return ClosedLoopTrace(
        time_s=np.asarray(times),
        errors=np.asarray(errors),
        commands=np.asarray(commands),
        states=np.asarray(states),
        command_names=command_names,
        state_names=names,
        stop_reason=stop_reason,
    )
