"""Run a scenario: plant, path, controller, disturbances, sensors; arrays, recording, summary.

Python API (for notebooks)::

    from concic.runner import run_scenario
    result = run_scenario("scenarios/fig7_7_nonlinear.toml")     # arrays only
    result = run_scenario(scenario, out_dir="runs")               # + DIR/<name>/<timestamp>/
    result.time_s, result.signal("x_m"), result.offset_m, result.summary

The loop is the closed loop of ``concic.closed_loop`` (observe, command, hold
for a whole number of physics steps) with what a scenario adds around it:
the speed reference, external forces, a steering misalignment, noisy, biased
and delayed measurements of the path errors, termination and recording.
Everything random comes from ``numpy.random.default_rng(scenario.seed)``: the
same scenario and seed give the same numbers.
"""

from __future__ import annotations

import math
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from concic.errors import InputError, SimulationError
from concic.scenario import Scenario, SpeedSpec, build_path, load_scenario
from concic.types import (
    Observation,
    PathErrors,
    SteerCommand,
    WheelSpeedCommand,
    signal_names,
    state_to_row,
)

SETTLE_BAND_M = 0.02
STATUSES = ("completed", "left_path", "diverged", "interrupted")
# simulated seconds between recording flushes: each send_columns call has a fixed cost, so
# fewer, larger blocks are cheaper; Ctrl-C and failures still flush everything, only a hard
# kill loses up to this much of the recording
FLUSH_EVERY_S = 15.0


# --- speed reference -----------------------------------------------------------------


# jerk bound of the curvature speed reference's S-curve: see SpeedReference
SPEED_REF_MAX_JERK_MPS3 = 0.1


class SpeedReference:
    """The speed the vehicle is asked to hold: constant, a profile, or curvature-limited.

    Curvature regulation (the chapter 9 speed regulator, lost text; derived
    in ``controllers.speed``, the one implementation shared with the
    ``speed_regulated`` controller): v_target = min(v_max, sqrt(a_lat,max /
    |kappa|max)) with |kappa|max taken over the previewed stretch [s, s +
    preview], clamped to v_min and rate-limited by the acceleration and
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
        from controllers.speed import RateLimiter

        self.spec = spec
        self.path = path
        self.dt = control_dt_s
        self._limiter = RateLimiter(spec.max_accel_mps2, spec.max_decel_mps2, max_jerk_mps3)
        if spec.mode == "profile":
            pts = np.asarray(spec.points, dtype=float)
            self._x, self._vals = pts[:, 0], pts[:, 1]

    def start(self, speed_mps: float) -> None:
        """Seed the rate limiter with the vehicle's initial speed.

        Without it the limiter starts at its first target, so a vehicle that
        starts slower than the regulated speed is commanded a step to it (and
        its speed loop accelerates well past the acceleration bound).
        """
        self._limiter.reset(speed_mps)

    def target(self, t_s: float, s_m: float) -> float:
        from controllers.speed import curvature_speed_limit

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

    def __call__(self, true: PathErrors) -> PathErrors:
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


# --- vectorised projection (physics-rate errors) -------------------------------------------


def _path_state_many(path: Any, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """x, y, heading, curvature at many arc lengths, the same Hermite scheme as ``Path``."""
    s_nodes = path.s_m
    length = path.length_m
    s = np.mod(s, length) if path.closed else np.asarray(s, dtype=float)
    sc = np.clip(s, 0.0, length)
    i = np.clip(np.searchsorted(s_nodes, sc, side="right") - 1, 0, len(s_nodes) - 2)
    h = s_nodes[i + 1] - s_nodes[i]
    u = (sc - s_nodes[i]) / h
    th0, th1 = path.heading_rad[i], path.heading_rad[i + 1]
    k0, k1 = path.curvature_per_m[i], path.curvature_per_m[i + 1]
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    x = h00 * path.x_m[i] + h10 * h * np.cos(th0) + h01 * path.x_m[i + 1] + h11 * h * np.cos(th1)
    y = h00 * path.y_m[i] + h10 * h * np.sin(th0) + h01 * path.y_m[i + 1] + h11 * h * np.sin(th1)
    th = h00 * th0 + h10 * h * k0 + h01 * th1 + h11 * h * k1
    k = (1.0 - u) * k0 + u * k1
    if not path.closed:
        # straight extensions beyond the ends, as Path does
        ds = s - sc
        beyond = ds != 0.0
        if np.any(beyond):
            x = np.where(beyond, x + ds * np.cos(th), x)
            y = np.where(beyond, y + ds * np.sin(th), y)
            k = np.where(beyond, 0.0, k)
    return x, y, th, k


def project_rows(
    path: Any, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, s_hint: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, e_d, e_theta, kappa) of many poses, Newton from nearby hints (the last control s).

    The hints come from the warm-started ``PathTracker`` so each row stays on
    its own branch; the Newton step is the one ``Path.project`` takes.
    """
    s = np.asarray(s_hint, dtype=float).copy()
    for _ in range(5):
        px, py, th, k = _path_state_many(path, s)
        c, sn = np.cos(th), np.sin(th)
        dx, dy = x - px, y - py
        along = dx * c + dy * sn
        offset = -dx * sn + dy * c
        denom = 1.0 - k * offset
        step = np.where(denom > 0.2, along / np.where(denom > 0.2, denom, 1.0), along)
        s = s + np.clip(step, -0.5, 0.5)
        if not path.closed:
            s = np.clip(s, 0.0, path.length_m)
    px, py, th, k = _path_state_many(path, s)
    offset = -(x - px) * np.sin(th) + (y - py) * np.cos(th)
    heading_err = np.remainder(yaw - th + np.pi, 2.0 * np.pi) - np.pi
    if path.closed:
        s = np.mod(s, path.length_m)
    return s, offset, heading_err, k


# --- result ------------------------------------------------------------------------------


@dataclass
class RunResult:
    """One run as arrays. Physics-rate arrays have one row per physics step, row 0 at t = 0.

    ``signals`` columns are ``signal_names`` (the plant's buffer layout);
    ``offset_m`` etc. are the true errors at physics rate; ``control_*`` are
    at control rate (commands and what the controller measured).
    """

    scenario: Scenario
    status: str
    reason: str
    end_time_s: float
    time_s: np.ndarray
    signals: np.ndarray
    signal_names: tuple[str, ...]
    wheel_names: tuple[str, ...]
    s_m: np.ndarray
    offset_m: np.ndarray
    heading_error_rad: np.ndarray
    curvature_per_m: np.ndarray
    front_steer_cmd_rad: np.ndarray  # held command at physics rate (zero-order hold)
    rear_steer_cmd_rad: np.ndarray
    speed_cmd_mps: np.ndarray
    control_time_s: np.ndarray
    measured_offset_m: np.ndarray
    measured_heading_error_rad: np.ndarray
    speed_ref_mps: np.ndarray
    wheel_speed_cmd_radps: np.ndarray  # (n_control, 2) left, right; NaN for steered layouts
    path_xy: np.ndarray
    path_length_m: float
    path_closed: bool
    travelled_m: float
    wall_time_s: float
    steps_per_control: int = 1  # physics steps per control step (the plant's)
    summary: dict[str, Any] = field(default_factory=dict)
    run_dir: Path | None = None

    def signal(self, name: str) -> np.ndarray:
        return self.signals[:, self.signal_names.index(name)]

    def series(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """What the recording holds under ``series/``: ``{entity: (time_s, values)}``."""
        m = len(self.control_time_s)
        n_sub = self.steps_per_control
        at_control = np.arange(m) * n_sub  # the physics row of each control instant
        held = np.minimum(at_control + 1, len(self.time_s) - 1)  # first row of each hold
        return series_columns(
            self.time_s,
            self.control_time_s,
            self.signals,
            self.signal_names,
            errors=(self.offset_m, self.heading_error_rad),
            control=(
                self.measured_offset_m,
                self.measured_heading_error_rad,
                self.speed_ref_mps,
                self.front_steer_cmd_rad[held],
                self.rear_steer_cmd_rad[held],
                self.speed_cmd_mps[held],
                self.s_m[at_control],
                self.curvature_per_m[at_control],
            ),
            wheel_commands=self.wheel_speed_cmd_radps if self._wheel_commanded() else None,
        )

    def _wheel_commanded(self) -> bool:
        from concic.vehicles import Layout

        return self.scenario.vehicle.layout is Layout.DIFFDRIVE


# plant signal -> series name; the parent path is the recording entity (one row of scalars
# per time, all channels of an entity at one rate), the leaf the channel's name
_SIGNAL_SERIES = {
    "x_m": "body/pose/x_m",
    "y_m": "body/pose/y_m",
    "yaw_rad": "body/pose/yaw_rad",
    "forward_speed_mps": "speed/forward_mps",
    "lateral_speed_mps": "speed/lateral_mps",
    "yaw_rate_radps": "body/motion/yaw_rate_radps",
    "lateral_accel_mps2": "body/motion/lateral_accel_mps2",
    "roll_rad": "body/roll/roll_rad",
    "roll_rate_radps": "body/roll/roll_rate_radps",
    "front_steer_rad": "steering/front_rad",
    "rear_steer_rad": "steering/rear_rad",
}


def series_columns(
    t: np.ndarray,
    tc: np.ndarray,
    signals: np.ndarray,
    names: Sequence[str],
    *,
    errors: tuple[np.ndarray, ...],
    control: tuple[np.ndarray, ...],
    wheel_commands: np.ndarray | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The recording's series: physics-rate ones at ``t``, control-rate ones at ``tc``.

    Keys are ``<entity>/<channel>``; the channels of one entity share one time
    base, so the recorder sends each entity as one row of scalars per time.
    What changes only at control instants (commands, held between them; the
    measured errors; the path point) is recorded at the control rate: the same
    information in a tenth of the rows.
    """
    offset, heading = errors
    meas_off, meas_head, v_ref, front_cmd, rear_cmd, speed_cmd, s_m, kappa = control
    out = {
        "errors/offset_m": (t, offset),
        "errors/heading_error_rad": (t, heading),
        "errors/measured/offset_m": (tc, meas_off),
        "errors/measured/heading_error_rad": (tc, meas_head),
        "path/s_m": (tc, s_m),
        "path/curvature_per_m": (tc, kappa),
        "steering/command/front_rad": (tc, front_cmd),
        "steering/command/rear_rad": (tc, rear_cmd),
        "speed/command/speed_mps": (tc, speed_cmd),
        "speed/reference/speed_mps": (tc, v_ref),
    }
    if wheel_commands is not None:  # differential drive steers by its wheel speeds
        out["steering/wheel_command/left_radps"] = (tc, wheel_commands[:, 0])
        out["steering/wheel_command/right_radps"] = (tc, wheel_commands[:, 1])
    for i, name in enumerate(names):
        # per-wheel channels are "<signal>/<wheel>": one entity per signal, a channel per wheel
        key = _SIGNAL_SERIES.get(name, f"tyres/{name}" if "/" in name else f"body/other/{name}")
        out[key] = (t, signals[:, i])
    return out


# --- the loop ---------------------------------------------------------------------------


def plant_available(kind: str) -> bool:
    """Whether the plant kind's module is importable here (the MuJoCo plant may be absent)."""
    import importlib.util

    from concic.plants import PLANT_KINDS

    module_name, factory = PLANT_KINDS[kind]
    try:
        spec = importlib.util.find_spec(module_name)
    except ImportError:
        return False
    if spec is None:
        return False
    module = importlib.import_module(module_name)
    return hasattr(module, factory)


def make_scenario_plant(scenario: Scenario) -> Any:
    """The scenario's plant; a plant that cannot be built is the scenario's refusal."""
    from concic.plants import PLANT_KINDS, make_plant

    options = dict(scenario.plant_options)
    if not plant_available(scenario.plant):
        available = [k for k in PLANT_KINDS if k != scenario.plant and plant_available(k)]
        raise InputError(
            scenario.source,
            "plant",
            f"{scenario.plant!r} is not available in this install; available: "
            + ", ".join(available),
        )
    try:
        return make_plant(
            scenario.plant, scenario.vehicle, scenario.simulation.physics_dt_s, **options
        )
    except InputError as err:
        field_name = f"plant_options.{err.field}" if err.field in options else "plant"
        raise InputError(scenario.source, field_name, err.message) from None
    except TypeError as err:  # an option the plant does not take
        raise InputError(scenario.source, "plant_options", str(err).splitlines()[0]) from None


def _load_controller(scenario: Scenario) -> Any:
    from controllers import resolve_controller

    return resolve_controller(scenario.controller.name, dict(scenario.controller.params))


def _controller_preview(controller: Any) -> tuple[float, ...]:
    from concic.closed_loop import DEFAULT_PREVIEW_M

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

    def __call__(self, obs: Observation) -> Any:
        cmd = self.inner(obs)
        if isinstance(cmd, WheelSpeedCommand):
            return cmd
        if not isinstance(cmd, SteerCommand):
            raise SimulationError(obs.time_s, f"controller returned {cmd!r}, not a Command")
        speed = cmd.speed_mps
        if speed is None and cmd.drive_torque_nm is None:
            speed = obs.speed_ref_mps
        return SteerCommand(
            front_steer_rad=cmd.front_steer_rad + self.steer_offset_rad,
            rear_steer_rad=cmd.rear_steer_rad,
            speed_mps=speed,
            drive_torque_nm=cmd.drive_torque_nm,
        )


class _Progress:
    """A one-line progress bar on a terminal (stderr), silent otherwise."""

    def __init__(self, total_s: float, enabled: bool) -> None:
        self.total = total_s
        self.enabled = enabled
        self._last = 0.0

    def update(self, t_s: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.2:
            return
        self._last = now
        frac = min(1.0, t_s / self.total)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r  [{bar:<30}] {t_s:6.2f}/{self.total:.2f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()


class _RunBuffers:
    """Preallocated arrays of a run, filled block by block from the closed loop's hooks."""

    def __init__(
        self, n_ctrl: int, n_sub: int, names: tuple[str, ...], dt: float, wheel_commanded: bool
    ) -> None:
        self.wheel_commanded = wheel_commanded
        n_rows = n_ctrl * n_sub + 1
        self.n_sub = n_sub
        self.names = names
        self.col = {n: i for i, n in enumerate(names)}
        self.time = np.arange(n_rows) * dt
        self.signals = np.full((n_rows, len(names)), np.nan)
        self.s_hint = np.zeros(n_rows)
        self.cmd = np.full((n_rows, 3), np.nan)  # front, rear, speed (held at physics rate)
        self.errors = np.full((n_rows, 4), np.nan)  # s, e_d, e_theta, kappa
        self.c_time = np.full(n_ctrl + 1, np.nan)
        self.c_measured = np.full((n_ctrl + 1, 3), np.nan)  # offset, heading, speed ref
        self.c_wheels = np.full((n_ctrl + 1, 2), np.nan)
        self.rows = 1  # rows [0, rows) hold finished physics steps
        self.ctrl = 0  # control instants [0, ctrl) hold commands
        self.filled = 0  # rows with errors computed
        self.travelled_m = 0.0

    def fill_errors(self, path: Any, upto: int) -> None:
        if upto <= self.filled:
            return
        sl = slice(self.filled, upto)
        c = self.col
        out = project_rows(
            path,
            self.signals[sl, c["x_m"]],
            self.signals[sl, c["y_m"]],
            self.signals[sl, c["yaw_rad"]],
            self.s_hint[sl],
        )
        for j in range(4):
            self.errors[sl, j] = out[j]
        self.filled = upto

    def columns(self, sl: slice, cs: slice) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        at_control = np.arange(cs.start, cs.stop) * self.n_sub
        held = at_control + 1
        return series_columns(
            self.time[sl],
            self.c_time[cs],
            self.signals[sl],
            self.names,
            errors=(self.errors[sl, 1], self.errors[sl, 2]),
            control=(
                *(self.c_measured[cs, j] for j in range(3)),
                *(self.cmd[held, j] for j in range(3)),
                self.errors[at_control, 0],
                self.errors[at_control, 3],
            ),
            wheel_commands=self.c_wheels[cs] if self.wheel_commanded else None,
        )


def simulate(
    scenario: Scenario,
    *,
    recorder: Any = None,
    progress: bool = False,
    plant: Any = None,
    on_control_step: Callable[[float], None] | None = None,
    revision: str | bool | None = False,
) -> RunResult:
    """Run the scenario on ``concic.closed_loop.simulate`` with the scenario's hooks.

    Never raises for a diverged, interrupted or failed run: the result's
    ``status`` and ``reason`` say what happened and when, and the arrays hold
    every physics step finished before. ``recorder`` (a
    ``concic.recording.RunRecorder``) receives the arrays in blocks while the
    run goes. ``on_control_step(t)`` is a test hook.
    """
    from concic import closed_loop

    sim = scenario.simulation
    vehicle = scenario.vehicle
    path = build_path(scenario.path, scenario.source)
    offset_rad = scenario.disturbances.steer_offset_rad
    controller = ScenarioController(_load_controller(scenario), offset_rad)
    if plant is None:
        plant = make_scenario_plant(scenario)
    rng = np.random.default_rng(scenario.seed)
    speed_ref = SpeedReference(scenario.speed, path, sim.control_dt_s)
    sensor = ErrorSensor(scenario, rng)

    n_sub = closed_loop.steps_per_control(sim.control_dt_s, plant.physics_dt_s)
    n_ctrl = math.floor(sim.duration_s / sim.control_dt_s + 1e-9)
    wheel_names = tuple(plant.wheel_names)
    names = signal_names(wheel_names)
    from concic.vehicles import Layout

    diffdrive = vehicle.layout is Layout.DIFFDRIVE
    buf = _RunBuffers(n_ctrl, n_sub, names, plant.physics_dt_s, diffdrive)
    sent = [0, 0]  # rows and control instants already sent to the recorder
    last_flush = [0.0]
    bar = _Progress(sim.duration_s, progress)

    def flush() -> None:
        if recorder is None:
            return
        buf.fill_errors(path, buf.rows)
        sl, cs = slice(sent[0], buf.rows), slice(sent[1], buf.ctrl)
        recorder.send_series(buf.columns(sl, cs))
        recorder.send_frames(buf.time[sl], buf.signals[sl], names)
        sent[0], sent[1] = buf.rows, buf.ctrl

    def observe(obs: Observation) -> Observation:
        k = buf.ctrl
        v_ref = speed_ref(obs.time_s, obs.errors.s_m)
        measured = sensor(obs.errors)
        if k == 0:
            buf.signals[0] = state_to_row(obs.state)
            buf.s_hint[0] = obs.errors.s_m
        buf.c_time[k] = obs.time_s
        buf.c_measured[k] = (measured.offset_m, measured.heading_error_rad, v_ref)
        buf.s_hint[1 + k * n_sub : 1 + (k + 1) * n_sub] = obs.errors.s_m
        return Observation(
            time_s=obs.time_s,
            state=obs.state,
            errors=measured,
            preview=obs.preview,
            speed_ref_mps=v_ref,
            path_length_m=obs.path_length_m,
        )

    def before_step(k: int, t_s: float, plant_: Any) -> None:
        force, moment = disturbance_at(scenario, t_s)
        plant_.set_disturbance(lateral_force_n=force, yaw_moment_nm=moment)

    def after_step(k: int, seen: Observation, cmd: Any, state: Any, rows: np.ndarray) -> None:
        r0, r1 = 1 + k * n_sub, 1 + (k + 1) * n_sub
        buf.signals[r0:r1] = rows
        if isinstance(cmd, SteerCommand):
            speed = math.nan if cmd.speed_mps is None else cmd.speed_mps
            buf.cmd[r0:r1] = (cmd.front_steer_rad, cmd.rear_steer_rad, speed)
        else:
            buf.c_wheels[k] = (cmd.left_wheel_radps, cmd.right_wheel_radps)
            r = vehicle.wheel_radius_m
            buf.cmd[r0:r1, 2] = 0.5 * r * (cmd.left_wheel_radps + cmd.right_wheel_radps)
        if k == 0:
            buf.cmd[0] = buf.cmd[1]
        buf.rows, buf.ctrl = r1, k + 1
        t_end = buf.time[r1 - 1]
        if on_control_step is not None:
            on_control_step(t_end)
        if t_end - last_flush[0] >= FLUSH_EVERY_S:
            flush()
            last_flush[0] = t_end
        bar.update(t_end)

    hooks = closed_loop.Hooks(
        observe=observe, before_step=before_step, after_step=after_step, physics_rows=True
    )
    init = scenario.initial
    v0 = init.speed_mps if init.speed_mps is not None else speed_ref.target(0.0, 0.0)
    speed_ref.start(v0)
    status, reason = "completed", "ran the scenario's full duration"
    wall0 = time.perf_counter()
    try:
        trace = closed_loop.simulate(
            plant,
            controller,
            path,
            vehicle,
            duration_s=sim.duration_s,
            control_dt_s=sim.control_dt_s,
            speed_mps=v0,
            initial_offset_m=init.offset_m,
            initial_heading_error_rad=init.heading_error_rad,
            preview_distances_m=controller.preview_distances_m,
            stop_at_path_end=sim.stop_at_path_end,
            max_offset_m=sim.max_offset_m,
            hooks=hooks,
        )
        t_stop = float(trace.time_s[-1])
        if trace.stop_reason == "max_offset":
            status = "left_path"
            reason = (
                f"|offset| {abs(trace.offset_m[-1]):.3g} m exceeded max_offset_m "
                f"{sim.max_offset_m:g} m at t = {t_stop:.3f} s"
            )
        elif trace.stop_reason == "path_end":
            reason = f"reached the end of the path at t = {t_stop:.3f} s"
    except SimulationError as err:
        status, reason = "diverged", f"at t = {err.time_s:.4f} s: {err.reason}"
    except KeyboardInterrupt:
        status = "interrupted"
        reason = f"interrupted by the user at t = {buf.time[buf.rows - 1]:.3f} s"
    except InputError:
        raise
    except Exception as err:  # a controller or plant bug mid-run: keep what was computed
        status = "diverged"
        reason = f"at t = {buf.time[buf.rows - 1]:.4f} s: {type(err).__name__}: {err}"
    finally:
        bar.close()
    wall = time.perf_counter() - wall0

    # keep only finished, finite rows (a failing block may hold NaN)
    c = buf.col
    finite = np.all(np.isfinite(buf.signals[: buf.rows, : c["lateral_accel_mps2"] + 1]), axis=1)
    if not np.all(finite):
        buf.rows = max(1, int(np.flatnonzero(~finite)[0]))
    buf.fill_errors(path, buf.rows)
    flush()
    n, m = buf.rows, buf.ctrl
    travelled = _travelled(buf.errors[:n, 0], path)
    result = RunResult(
        scenario=scenario,
        status=status,
        reason=reason,
        end_time_s=float(buf.time[n - 1]),
        time_s=buf.time[:n].copy(),
        signals=buf.signals[:n].copy(),
        signal_names=names,
        wheel_names=wheel_names,
        s_m=buf.errors[:n, 0].copy(),
        offset_m=buf.errors[:n, 1].copy(),
        heading_error_rad=buf.errors[:n, 2].copy(),
        curvature_per_m=buf.errors[:n, 3].copy(),
        front_steer_cmd_rad=buf.cmd[:n, 0].copy(),
        rear_steer_cmd_rad=buf.cmd[:n, 1].copy(),
        speed_cmd_mps=buf.cmd[:n, 2].copy(),
        control_time_s=buf.c_time[:m].copy(),
        measured_offset_m=buf.c_measured[:m, 0].copy(),
        measured_heading_error_rad=buf.c_measured[:m, 1].copy(),
        speed_ref_mps=buf.c_measured[:m, 2].copy(),
        wheel_speed_cmd_radps=buf.c_wheels[:m].copy(),
        path_xy=path.sample(0.05)[:, 1:3],
        path_length_m=path.length_m,
        path_closed=path.closed,
        travelled_m=travelled,
        wall_time_s=wall,
        steps_per_control=n_sub,
    )
    result.summary = summarize(result, revision)
    return result


def _travelled(s: np.ndarray, path: Any) -> float:
    """Arc length progressed, counting laps of a closed path."""
    if len(s) < 2:
        return 0.0
    ds = np.diff(s)
    if path.closed:
        ds = np.remainder(ds + 0.5 * path.length_m, path.length_m) - 0.5 * path.length_m
    return float(np.sum(ds))


# --- metrics ------------------------------------------------------------------------------


def settling_time_s(t: np.ndarray, e: np.ndarray, band: float = SETTLE_BAND_M) -> float | None:
    """First time after which |e| stays within ``band`` to the end; None if it never does."""
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last == len(e) - 1:
        return None
    return float(t[last + 1])


def wheel_speed_effort(
    control_time_s: np.ndarray, wheel_cmd_radps: np.ndarray, end_time_s: float
) -> float:
    """Steering effort of a differential drive: integral of (omega_R - omega_L)^2 dt (rad^2/s).

    The wheel-speed difference is what turns a differential drive (yaw rate
    r (omega_R - omega_L) / (2 d)), as the steering angle turns a steered
    vehicle, so this is the counterpart of the integral of delta^2. The
    commands are held between control instants (zero-order hold), so the
    integral is a sum over the holds; the last one lasts to the run's end.
    """
    if len(control_time_s) == 0:
        return 0.0
    diff = wheel_cmd_radps[:, 1] - wheel_cmd_radps[:, 0]
    ends = np.append(control_time_s[1:], max(end_time_s, float(control_time_s[-1])))
    return float(np.sum(diff**2 * (ends - control_time_s)))


def time_decimals(dt_s: float) -> int:
    """Fewest decimals that write the step ``dt_s`` exactly (0.001 -> 3, 0.0025 -> 4)."""
    for d in range(13):
        if abs(round(dt_s, d) - dt_s) <= 1e-12 * max(1.0, dt_s):
            return d
    return 12


def summarize(result: RunResult, revision: str | bool | None = False) -> dict[str, Any]:
    """The run's summary (summary.json): status, error metrics, effort, provenance.

    ``revision`` is the git revision when the caller has it (False: look it up).
    """
    import concic

    t = result.time_s
    e = result.offset_m
    th = result.heading_error_rad
    e0 = float(e[0]) if len(e) else 0.0
    steer_effort, wheel_effort = None, None
    if result._wheel_commanded():
        wheel_effort = wheel_speed_effort(
            result.control_time_s, result.wheel_speed_cmd_radps, float(t[-1]) if len(t) else 0.0
        )
    else:  # a differential drive has no steering angle: its effort is not 0 but n/a
        steer_sq = np.zeros_like(t)
        for name in ("front_steer_rad", "rear_steer_rad"):
            if name in result.signal_names:
                steer_sq = steer_sq + result.signal(name) ** 2
        steer_effort = float(np.trapezoid(steer_sq, t)) if len(t) > 1 else 0.0
    overshoot = None
    if abs(e0) > 1e-9:
        overshoot = float(max(0.0, np.max(-np.sign(e0) * e)))
    completion = result.travelled_m / result.path_length_m if result.path_length_m > 0 else 0.0
    if not result.path_closed:
        completion = min(1.0, max(0.0, completion))
    sim_time = float(t[-1]) if len(t) else 0.0
    # the run's times are whole physics steps; rounding to the step's decimals drops the
    # float noise of k * dt (22.990000000000002) from the summary, not from the arrays
    decimals = time_decimals(result.scenario.simulation.physics_dt_s)
    settling = settling_time_s(t, e)
    summary = {
        "scenario": result.scenario.name,
        "status": result.status,
        "reason": result.reason,
        "end_time_s": round(sim_time, decimals),
        "plant": result.scenario.plant,
        "controller": result.scenario.controller.name,
        "vehicle": result.scenario.vehicle.name,
        "rms_offset_m": float(np.sqrt(np.mean(e**2))),
        "max_abs_offset_m": float(np.max(np.abs(e))),
        "rms_heading_error_rad": float(np.sqrt(np.mean(th**2))),
        "max_abs_heading_error_rad": float(np.max(np.abs(th))),
        "settling_time_2cm_s": None if settling is None else round(settling, decimals),
        "overshoot_m": overshoot,
        "integral_steer_sq_rad2s": steer_effort,
        "integral_wheel_speed_diff_sq_rad2ps": wheel_effort,
        "max_abs_lateral_accel_mps2": float(np.max(np.abs(result.signal("lateral_accel_mps2")))),
        "path_completion": float(completion),
        "wall_time_s": result.wall_time_s,
        "real_time_factor": sim_time / result.wall_time_s if result.wall_time_s > 0 else None,
        "seed": result.scenario.seed,
        "concic_version": concic.__version__,
        "git_revision": git_revision() if revision is False else revision,
    }
    return summary


def git_revision() -> str | None:
    """The checkout's commit (with ``-dirty`` when modified), or None outside a checkout."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{rev}-dirty" if dirty else rev


# --- output folder -----------------------------------------------------------------------------


def _new_run_dir(root: Path, name: str) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    base = root / name
    base.mkdir(parents=True, exist_ok=True)
    for i in range(1000):
        candidate = base / (stamp if i == 0 else f"{stamp}-{i}")
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue
    raise InputError(str(base), "output_dir", "could not create a fresh run folder")


def run_scenario(
    scenario: Scenario | str | Path,
    out_dir: str | Path | None = None,
    *,
    overrides: Sequence[str] = (),
    record: bool = True,
    figures: bool = True,
    progress: bool = False,
    plant: Any = None,
    on_control_step: Callable[[float], None] | None = None,
) -> RunResult:
    """Run a scenario (object or file). With ``out_dir``, write ``out_dir/<name>/<timestamp>/``.

    The folder holds ``run.rrd`` (when ``record``), ``summary.json``, the
    figures and ``scenario.toml`` (the resolved scenario). Without ``out_dir``
    nothing is written and the arrays come back in the ``RunResult``.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        raise InputError("run_scenario", "overrides", "apply overrides when loading the file")
    # everything that can refuse the scenario happens before anything is written
    if plant is None:
        plant = make_scenario_plant(scenario)
    if out_dir is None:
        return simulate(scenario, progress=progress, plant=plant, on_control_step=on_control_step)

    root = Path(out_dir)
    created = [d for d in (root / scenario.name, root) if not d.exists()]
    run_dir = _new_run_dir(root, scenario.name)
    revision = git_revision()  # once: summary and recording name the same revision
    try:
        resolved = scenario.to_toml()
        (run_dir / "scenario.toml").write_text(resolved)
        recorder = None
        if record:
            from concic.recording import RunRecorder

            recorder = RunRecorder(
                run_dir / "run.rrd",
                recording_name=f"{scenario.name} {run_dir.name}",
                geometry=vehicle_geometry(scenario, plant),
                record_3d_hz=scenario.simulation.record_3d_hz,
            )
            _record_static(recorder, scenario, resolved, revision)
        try:
            result = simulate(
                scenario,
                recorder=recorder,
                progress=progress,
                plant=plant,
                on_control_step=on_control_step,
                revision=revision,
            )
        finally:
            if recorder is not None:
                recorder.close()
    except InputError:
        # a refusal found only when the run starts (e.g. a controller's reset): leave nothing
        shutil.rmtree(run_dir, ignore_errors=True)
        for folder in created:
            _remove_if_empty(folder)
        raise
    result.run_dir = run_dir
    if recorder is not None:
        recorder_path = run_dir / "run.rrd"
        result.summary["recording"] = str(recorder_path)
    write_summary(result)
    if figures:
        from concic.run_figures import write_figures

        result.summary["figures"] = [str(p) for p in write_figures(result, run_dir)]
        write_summary(result)
    return result


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass


def vehicle_geometry(scenario: Scenario, plant: Any) -> Any:
    """The 3D geometry to draw: the MuJoCo model's when the plant offers it."""
    from concic.recording import VehicleGeometry

    physics = getattr(plant, "physics", None)  # the MuJoCo plant's dm_control Physics
    model = getattr(getattr(physics, "model", None), "ptr", None)
    if model is not None:
        from concic.recording import geometry_from_mujoco

        built = geometry_from_mujoco(model, scenario.vehicle)
        if built is not None:
            return built
    return VehicleGeometry.from_vehicle(scenario.vehicle)


def _record_static(recorder: Any, scenario: Scenario, resolved: str, revision: str | None) -> None:
    import json

    import concic

    path = build_path(scenario.path, scenario.source)
    # the path's own nodes (<= 0.034 m apart on the shipped shapes) draw it as finely as
    # sampling would, without evaluating the spline point by point (~4 ms a run)
    recorder.log_path(np.column_stack([path.x_m, path.y_m]))
    recorder.log_text("meta/scenario", f"```toml\n{resolved}```", markdown=True)
    recorder.log_text(
        "meta/vehicle", json.dumps(scenario.vehicle.to_dict(derived=True), indent=2, default=str)
    )
    recorder.log_text(
        "meta/provenance",
        json.dumps(
            {
                "concic_version": concic.__version__,
                "git_revision": revision,
                "scenario_file": scenario.source,
            },
            indent=2,
        ),
    )


def write_summary(result: RunResult) -> Path:
    import json

    assert result.run_dir is not None
    out = dict(result.summary)
    out["resolved_scenario"] = result.scenario.to_dict()
    out["vehicle_parameters"] = result.scenario.vehicle.to_dict(derived=True)
    path = result.run_dir / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=2, default=_json_default) + "\n")
    tmp.replace(path)  # never leave a half-written summary
    return path


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, tuple):
        return list(value)
    return str(value)
