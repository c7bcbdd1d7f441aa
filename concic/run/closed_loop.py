"""The one closed loop: plant + controller + path, stepped at the control rate.

``ClosedLoop`` has dm_control's Environment shape: the plant is the Physics,
the path with its stop rules is the Task, and the loop owns time::

    loop = ClosedLoop(plant, path, vehicle, controller=ctrl, duration_s=20.0,
                      control_dt_s=0.01, speed_mps=1.0)
    obs = loop.reset()                   # Observation at t = 0 (what the controller sees)
    while not loop.done:
        result = loop.step()             # None: the loop's controller acts on obs
        # or loop.step(SteerCommand(...)) to drive it from outside (a notebook, an RL agent)
    # or loop.advance(): every step with the loop's controller (compiled where it can be)

One control step: the command is held for ``control_dt_s / plant.physics_dt_s``
physics steps (a whole number, else ``InputError``), then the plant's state
is projected on the path (warm-started ``PathTracker``), an ``Observation``
is formed (state, errors, preview at s + distances, the speed reference)
and passed through ``measure`` (sensor noise, delay) before anyone sees it.
The vehicle starts on the path at s = 0, displaced ``initial_offset_m`` to the
left and turned by ``initial_heading_error_rad``, at ``speed_mps``.

The loop ends (``done``) at ``duration_s`` (truncated), when an open path's
end is reached (``stop_at_path_end``) or when |e_d| exceeds ``max_offset_m``
(terminated); ``stop_reason`` says which. A non-finite state raises
``SimulationError``.

Observers (recording, metrics, progress) are objects with optional
``on_reset(loop, observation)`` and ``on_step(loop, result)`` methods; with
``physics_rows=True`` every ``StepResult`` carries the plant's per-physics-step
signal rows (``concic.core.types.signal_names`` layout; a buffer the next step
overwrites).

``advance(n)`` takes n steps with the loop's controller (``advance()``: to the end), and
where it can runs them compiled, in blocks (``concic.run.compiled_loop``): when the
controller's command is a scheduled steering law (``compiled_law()``, the shipped LQR
family), the plant can command and step itself, the sensor is perfect, no external force
acts and the speed reference is constant. The numbers are ``step``'s bit for bit;
observers then get ``on_block(loop, block)`` instead of ``on_step`` (an observer with
``on_step`` only keeps the loop on Python steps), and ``compiled_reason`` says why a loop
cannot run compiled (None when it can).

``simulate(...)`` drives a ``ClosedLoop`` to its end and returns a
``ClosedLoopTrace`` (rows at the control instants: the time, the true state
and errors seen there and the controller's command for them, the last row's
being the one that would follow); ``Hooks`` adapts the older callbacks.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from concic.core.errors import InputError, SimulationError
from concic.core.threads import single_blas_thread
from concic.core.types import (
    Command,
    Observation,
    PathErrors,
    Plant,
    Pose2D,
    SteerCommand,
    VehicleState,
    WheelSpeedCommand,
    make_observation,
    make_path_errors,
    positional_constructor,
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
STOP_DURATION, STOP_PATH_END, STOP_MAX_OFFSET = "duration", "path_end", "max_offset"


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one control step produced.

    ``observation`` is what the controller sees at the new instant (measured);
    ``errors`` the true path errors there. ``terminated``: the task ended
    (left the path, reached an open path's end); ``truncated``: the scenario's
    duration ran out. ``physics_rows`` (with ``physics_rows=True``) holds the
    plant's signal rows of the step's physics steps.
    """

    step: int  # control steps done, this one included
    command: Command
    observation: Observation
    errors: PathErrors
    terminated: bool
    truncated: bool
    stop_reason: str | None
    physics_rows: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


_make_step_result = positional_constructor(StepResult)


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


def _step_count(n: Any) -> int:
    """n as a whole number of steps >= 0 (numpy's integers too), else InputError."""
    try:
        count = operator.index(n)
    except TypeError:
        count = -1
    if count < 0:
        raise InputError("closed loop", "max_steps", f"must be a whole number >= 0, got {n!r}")
    return count


_EVERY_STEP = "an observer needs every step"


def _takes_blocks(observer: Any) -> bool:
    """Whether the observer can follow compiled blocks: it has no ``on_step``, or it takes
    ``on_block`` too (and does not turn that off with ``takes_blocks``)."""
    if not hasattr(observer, "on_step"):
        return True
    return bool(getattr(observer, "takes_blocks", hasattr(observer, "on_block")))


def _check_finite(state: VehicleState) -> None:
    # one test for six numbers: a NaN or an infinity in any of them makes the sum non-finite
    total = (
        state.x_m
        + state.y_m
        + state.yaw_rad
        + state.forward_speed_mps
        + state.lateral_speed_mps
        + state.yaw_rate_radps
    )
    if not math.isfinite(total):
        raise SimulationError(state.time_s, "non-finite vehicle state")


class ClosedLoop:
    """A plant driven along a path at the control rate; see the module docstring.

    ``controller`` (``reset(vehicle, path)``, ``__call__(obs) -> Command``) acts
    when ``step`` gets no command; ``speed_reference(t_s, s_m) -> v`` gives the
    observation's speed reference (default: the constant ``speed_mps``);
    ``measure(obs) -> obs`` is the sensor; ``disturbance(t_s) -> (force_n,
    moment_nm)`` is applied before each control step.
    """

    def __init__(
        self,
        plant: Plant,
        path: Path,
        vehicle: Vehicle,
        *,
        duration_s: float,
        control_dt_s: float,
        speed_mps: float,
        controller: Any = None,
        initial_offset_m: float = 0.0,
        initial_heading_error_rad: float = 0.0,
        preview_distances_m: Sequence[float] = DEFAULT_PREVIEW_M,
        stop_at_path_end: bool = True,
        max_offset_m: float | None = None,
        speed_reference: Callable[[float, float], float] | None = None,
        measure: Callable[[Observation], Observation] | None = None,
        disturbance: Callable[[float], tuple[float, float]] | None = None,
        observers: Sequence[Any] = (),
        physics_rows: bool = False,
        compiled_steps: bool = True,
    ) -> None:
        self.plant = plant
        self.path = path
        self.vehicle = vehicle
        self.controller = controller
        self.control_dt_s = float(control_dt_s)
        self.steps_per_control = steps_per_control(control_dt_s, plant.physics_dt_s)
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise InputError("closed loop", "duration_s", f"must be > 0, got {duration_s!r}")
        self.duration_s = float(duration_s)
        self.n_steps = math.floor(duration_s / control_dt_s + 1e-9)
        self.speed_mps = float(speed_mps)
        self.initial_offset_m = float(initial_offset_m)
        self.initial_heading_error_rad = float(initial_heading_error_rad)
        self.preview_distances_m = tuple(float(d) for d in preview_distances_m)
        self.stop_at_path_end = stop_at_path_end
        self.max_offset_m = max_offset_m
        self._speed_reference = speed_reference
        self._measure = measure
        self._disturbance = disturbance
        self._observers: list[Any] = []
        self._step_hooks: list[Callable[[ClosedLoop, StepResult], None]] = []
        self._block_hooks: list[Callable[[ClosedLoop, Any], None]] = []
        self._compiled: Any = None
        for observer in observers:
            self.add_observer(observer)
        self.signal_names = signal_names(tuple(plant.wheel_names))
        self._rows = (
            np.empty((self.steps_per_control, len(self.signal_names))) if physics_rows else None
        )
        self._path_length = math.inf if path.closed else path.length_m
        self._end_s = path.length_m - PATH_END_MARGIN_M
        self.step_count = 0
        self.state: VehicleState | None = None
        self.errors: PathErrors | None = None
        self.observation: Observation | None = None
        self.stop_reason: str | None = None
        self._tracker: PathTracker | None = None
        self._allow_compiled = compiled_steps
        self.compiled_reason: str | None = "not reset yet"

    # --- the Environment shape ------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.stop_reason is not None

    @property
    def time_s(self) -> float:
        return self.step_count * self.control_dt_s

    def add_observer(self, observer: Any) -> None:
        self._observers.append(observer)
        hook = getattr(observer, "on_step", None)
        if hook is not None:
            self._step_hooks.append(hook)
            if self._compiled is not None and not _takes_blocks(observer):
                self._compiled, self.compiled_reason = None, _EVERY_STEP
        elif hasattr(observer, "on_block"):  # blocks only: a Python step is a block of one
            self._block_hooks.append(observer.on_block)

    def reset(self, seed: int | None = None) -> Observation:
        """Start over at t = 0; ``seed`` reseeds a controller or sensor that takes one.

        The scenario runner seeds its sensor when it builds it; ``seed`` is for
        loops whose parts expose ``seed(int)`` (the environments use it).
        """
        if seed is not None:
            for part in (self.controller, self._measure):
                reseed = getattr(part, "seed", None)
                if callable(reseed):
                    reseed(seed)
        pose = start_pose(self.path, self.initial_offset_m, self.initial_heading_error_rad)
        with single_blas_thread():  # a controller's design: small Riccati and eigen problems
            if self.controller is not None:
                self.controller.reset(self.vehicle, self.path)
            state = self.plant.reset(pose, self.speed_mps)
        self._tracker = PathTracker(self.path, s_start_m=0.0)
        self.step_count = 0
        self.stop_reason = None
        self._observe(state)
        self._compiled, self.compiled_reason = self._compiled_steps()
        for obs in self._observers:
            hook = getattr(obs, "on_reset", None)
            if hook is not None:
                hook(self, self.observation)
        return self.observation

    def controller_command(self) -> Command:
        """The loop's controller's command for the current observation."""
        if self.controller is None:
            raise InputError("closed loop", "controller", "no controller: pass step() a command")
        command = self.controller(self.observation)
        if not isinstance(command, SteerCommand | WheelSpeedCommand):
            command_row(command)  # refuses it, naming it
        return command

    def step(self, command: Command | None = None) -> StepResult:
        """Hold ``command`` (None: the controller's) for one control step."""
        if self._tracker is None:
            raise RuntimeError("call reset() before step()")
        if self.stop_reason is not None:
            raise RuntimeError(f"the loop has ended ({self.stop_reason}); call reset()")
        if command is None:
            command = self.controller_command()
        if self._disturbance is not None:
            force, moment = self._disturbance(self.time_s)
            self.plant.set_disturbance(lateral_force_n=force, yaw_moment_nm=moment)
        state = self.plant.step(command, self.steps_per_control, self._rows)
        self.step_count += 1
        self._observe(state)
        reason = self.stop_reason
        result = _make_step_result(
            self.step_count,
            command,
            self.observation,
            self.errors,
            reason is not None and reason != STOP_DURATION,
            reason == STOP_DURATION,
            reason,
            self._rows,
        )
        for hook in self._step_hooks:
            hook(self, result)
        if self._block_hooks:
            from concic.run.compiled_loop import one_step_block

            block = one_step_block(result, self._rows, len(self.signal_names))
            for hook in self._block_hooks:
                hook(self, block)
        return result

    def advance(self, max_steps: int | None = None) -> int:
        """Up to ``max_steps`` control steps (None: to the end) with the loop's controller;
        returns the steps taken.

        Where the loop allows (``compiled_reason`` is None: see
        ``concic.run.compiled_loop``), the steps run in compiled blocks with the same
        numbers, and observers get each block (``on_block(loop, block)``, a
        ``StepBlock``) instead of each step; elsewhere this is ``step()`` repeated.
        """
        if self._tracker is None:
            raise RuntimeError("call reset() before advance()")
        start = self.step_count
        limit = self.n_steps if max_steps is None else start + _step_count(max_steps)
        while self.stop_reason is None and self.step_count < limit:
            if self._compiled is None or not self._run_block(limit - self.step_count):
                self.step()
        return self.step_count - start

    # --- internals ------------------------------------------------------------------
    def _compiled_steps(self) -> tuple[Any, str | None]:
        """The loop's ``CompiledSteps``, or None and why the steps cannot run compiled."""
        if not self._allow_compiled:
            return None, "compiled steps turned off"
        offer = getattr(self.controller, "compiled_law", None)
        law = offer() if offer is not None else None
        if law is None:
            return None, "the controller offers no compiled law"
        if self._measure is not None:
            return None, "the controller sees measured (not true) errors"
        if self._disturbance is not None:
            return None, "external forces act"
        ref = self._speed_reference
        speed = self.speed_mps if ref is None else getattr(ref, "constant_mps", None)
        if speed is None:
            return None, "the speed reference varies"
        if not all(_takes_blocks(o) for o in self._observers):
            return None, _EVERY_STEP
        if not isinstance(self.path, Path):
            return None, "the path is not a concic Path (no node table for the kernels)"
        binding = getattr(self.plant, "steer_block", None)
        if binding is None or binding() is None:
            return None, (
                f"the plant ({type(self.plant).__name__}) cannot be stepped by compiled code "
                "here (solve_ivp or a tyre model the kernels lack, a stiff model on LSODA, "
                "the MuJoCo plant's compiled_loop off, nonlinear4w, or a wheel-speed layout)"
            )
        from concic.run.compiled_loop import CompiledSteps

        compiled = CompiledSteps(
            law,
            self.path,
            self.steps_per_control,
            len(self.signal_names),
            self._tracker.window_m,
        )
        compiled.set_rules(
            float(speed), self.max_offset_m, self.stop_at_path_end, self._end_s, self.n_steps
        )
        return compiled, None

    def _run_block(self, max_steps: int) -> bool:
        """One compiled block; False when the next step needs ``step()`` instead."""
        ran = self._compiled.run(self.plant, self.state, self.errors, self.step_count, max_steps)
        if ran is None:
            return False
        block, outcome = ran
        if block.steps:
            tracker = self._tracker
            for s in block.arc_length_m().tolist():
                tracker.moved_to(s)
            state = self.plant.state_from_row(block.rows[-1], block.end_time_s())
            self.step_count += block.steps
            self._observed(state, make_path_errors(*block.final_errors()))
            for observer in self._observers:
                hook = getattr(observer, "on_block", None)
                if hook is not None:
                    hook(self, block)
        if outcome.error is not None:
            raise outcome.error
        return not outcome.python_step

    def _observe(self, state: VehicleState) -> None:
        _check_finite(state)
        self._observed(state, self._tracker.errors_xy(state.x_m, state.y_m, state.yaw_rad))

    def _observed(self, state: VehicleState, err: PathErrors) -> None:
        t = state.time_s
        ref = self._speed_reference
        obs = make_observation(
            t,
            state,
            err,
            self.path.lazy_preview(err.s_m, self.preview_distances_m),
            self.speed_mps if ref is None else ref(t, err.s_m),
            self._path_length,
        )
        self.state, self.errors = state, err
        self.observation = obs if self._measure is None else self._measure(obs)
        if self.max_offset_m is not None and abs(err.offset_m) > self.max_offset_m:
            self.stop_reason = STOP_MAX_OFFSET
        elif self.stop_at_path_end and not self.path.closed and err.s_m >= self._end_s:
            self.stop_reason = STOP_PATH_END
        elif self.step_count >= self.n_steps:
            self.stop_reason = STOP_DURATION


# --- a whole run as a trace -----------------------------------------------------------------


@dataclass(frozen=True)
class Hooks:
    """Callbacks around each control step, adapted onto ``ClosedLoop``.

    ``observe(obs) -> obs`` is the loop's ``measure``; ``before_step(k, time_s,
    plant)`` runs before control step k; ``after_step(k, seen, command, state,
    physics_rows)`` after it (``seen``: the observation the command was made
    from; physics rows with ``physics_rows=True``).
    """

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
    """Run ``controller`` on ``plant`` along ``path`` to the end; see the module docstring."""
    hooks = hooks or Hooks()
    loop = ClosedLoop(
        plant,
        path,
        vehicle,
        controller=controller,
        duration_s=duration_s,
        control_dt_s=control_dt_s,
        speed_mps=speed_mps,
        initial_offset_m=initial_offset_m,
        initial_heading_error_rad=initial_heading_error_rad,
        preview_distances_m=preview_distances_m,
        stop_at_path_end=stop_at_path_end,
        max_offset_m=max_offset_m,
        measure=hooks.observe,
        physics_rows=hooks.physics_rows,
    )
    times, errors, commands, states = [], [], [], []
    command_names: tuple[str, ...] = ()
    loop.reset()
    while True:
        seen = loop.observation
        command = loop.controller_command()
        command_names, values = command_row(command)
        e = loop.errors
        times.append(loop.state.time_s)
        errors.append((e.s_m, e.offset_m, e.heading_error_rad, e.curvature_per_m))
        commands.append(values)
        states.append(state_to_row(loop.state))
        if loop.done:
            break
        k = loop.step_count
        if hooks.before_step:
            hooks.before_step(k, loop.state.time_s, plant)
        result = loop.step(command)
        if hooks.after_step:
            hooks.after_step(k, seen, command, loop.state, result.physics_rows)
    return ClosedLoopTrace(
        time_s=np.asarray(times),
        errors=np.asarray(errors),
        commands=np.asarray(commands),
        states=np.asarray(states),
        command_names=command_names,
        state_names=loop.signal_names,
        stop_reason=loop.stop_reason,
    )
