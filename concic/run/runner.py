"""Run a scenario: plant, path, controller, disturbances, sensors; arrays, recording, summary.

Python API (for notebooks)::

    from concic.run.runner import run_scenario
    result = run_scenario("scenarios/fig7_7_nonlinear.toml")     # arrays only
    result = run_scenario(scenario, out_dir="runs")               # + DIR/<name>/<timestamp>/
    result.time_s, result.signal("x_m"), result.offset_m, result.summary

The loop is the closed loop of ``concic.run.closed_loop`` (observe, command, hold
for a whole number of physics steps) with what a scenario adds around it:
the speed reference, external forces, a steering misalignment, noisy, biased
and delayed measurements of the path errors (``concic.run.inputs``),
termination and recording (series layout: ``concic.run.series``). The summary's
metrics are ``concic.run.metrics``, its provenance ``concic.io.provenance``.
Everything random comes from ``numpy.random.default_rng(scenario.seed)``: the
same scenario and seed give the same numbers.
"""

from __future__ import annotations

import math
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError, ParameterError, SimulationError
from concic.core.threads import single_blas_thread
from concic.core.types import Observation, SteerCommand, signal_names, state_to_row
from concic.io.provenance import RevisionLookup, git_revision
from concic.paths.projection import project_rows
from concic.run.inputs import (
    ErrorSensor,
    ScenarioController,
    SpeedReference,
    disturbance_at,
    speed_range_mps,
)
from concic.run.metrics import summarize, travelled_m
from concic.run.monitors import check_plausibility
from concic.run.result import RunResult
from concic.run.scenario import Scenario, build_path, load_scenario
from concic.run.series import SeriesBlock, series_blocks

# simulated seconds between recording flushes: each send_columns call has a fixed cost, so
# fewer, larger blocks are cheaper; Ctrl-C and failures still flush everything, only a hard
# kill loses up to this much of the recording
FLUSH_EVERY_S = 15.0
# wall seconds between flushes too: a slow run (a stiff plant, a live viewer, a loaded
# machine) killed after minutes of wall time keeps all but its last few seconds
FLUSH_WALL_S = 3.0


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
        raise InputError(scenario.source, plant_field(scenario, err.field), err.message) from None
    except TypeError as err:  # an option of the wrong type the plant's code tripped on
        raise InputError(scenario.source, "plant_options", str(err).splitlines()[0]) from None


def plant_field(scenario: Scenario, field: str) -> str:
    """The scenario field behind a plant's refusal: a plant option, the physics step, or the
    vehicle field the plant cannot model (named where the scenario set it)."""
    from concic.vehicles.vehicle import vehicle_fields

    if field in scenario.plant_options:
        return f"plant_options.{field}"
    if field.startswith("options."):  # an option the plant does not take
        return f"plant_{field}"
    if field == "physics_dt_s":
        return "simulation.physics_dt_s"
    if field in vehicle_fields():
        if field in scenario.vehicle_spec.overrides:
            return f"vehicle.overrides.{field}"
        return f"vehicle.{field}"
    return "plant"


def _load_controller(scenario: Scenario) -> Any:
    from concic.controllers import resolve_controller
    from concic.run.scenario import scenario_folder

    spec = scenario.controller
    controller = resolve_controller(spec.name, dict(spec.params), scenario_folder(scenario.source))
    plan = getattr(controller, "plan_speeds", None)  # optional: gain-scheduled controllers
    if plan is not None:
        plan(*speed_range_mps(scenario))
    return controller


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
        self.c_cmd = np.full((n_ctrl + 1, 3), np.nan)  # front, rear, speed per control step
        self.errors = np.full((4, n_rows), np.nan)  # rows s, e_d, e_theta, kappa (contiguous)
        self.c_time = np.full(n_ctrl + 1, np.nan)
        self.c_measured = np.full((n_ctrl + 1, 3), np.nan)  # offset, heading, speed ref
        self.c_wheels = np.full((n_ctrl + 1, 2), np.nan)
        # the true arc length at each control instant: where the preview the controller is
        # shown starts (the recording draws the preview points from it, when it sends them)
        self.c_s = np.full(n_ctrl + 1, np.nan)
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
            self.errors[j, sl] = out[j]
        self.filled = upto

    def send(
        self,
        recorder: Any,
        path: Any,
        names: tuple[str, ...],
        preview_distances_m: Sequence[float],
        rows_from: int,
        ctrl_from: int,
    ) -> tuple[int, int]:
        """Send the rows and control instants filled since (rows_from, ctrl_from) to a
        ``RunRecorder`` (series, 3D frames, preview marks); returns where the next block
        starts. The preview points are the path at each instant's arc length plus
        ``preview_distances_m`` (the loop's ``LazyPreview``, evaluated for the whole block
        at once instead of once a control step)."""
        self.fill_errors(path, self.rows)
        sl, cs = slice(rows_from, self.rows), slice(ctrl_from, self.ctrl)
        recorder.send_blocks(self.blocks(sl, cs))
        errors = (self.errors[1, sl], self.errors[2, sl])
        recorder.send_frames(self.time[sl], self.signals[sl], names, errors=errors)
        ahead = np.asarray(preview_distances_m, dtype=float)
        s = self.c_s[cs]
        xy = path.states((s[:, None] + ahead[None, :]).reshape(-1))[:, :2]
        recorder.send_marks(self.c_time[cs], xy.reshape(len(s), len(ahead), 2))
        return self.rows, self.ctrl

    def held_commands(self, upto: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Front, rear and speed commands at the physics rate (rows 0 .. upto - 1): row r
        holds the command of the control step it ends (row 0, the initial state, that of
        the first)."""
        step = np.maximum(np.arange(upto) - 1, 0) // self.n_sub
        return self.c_cmd[step, 0], self.c_cmd[step, 1], self.c_cmd[step, 2]

    def blocks(self, sl: slice, cs: slice) -> dict[str, SeriesBlock]:
        """The recording's series blocks (``concic.run.series``) of rows ``sl`` and control
        instants ``cs``."""
        at_control = np.arange(cs.start, cs.stop) * self.n_sub
        return series_blocks(
            self.time[sl],
            self.c_time[cs],
            self.signals[sl],
            self.names,
            errors=(self.errors[1, sl], self.errors[2, sl]),
            control=(
                *(self.c_measured[cs, j] for j in range(3)),
                *(self.c_cmd[cs, j] for j in range(3)),
                self.errors[0, at_control],
                self.errors[3, at_control],
            ),
            wheel_commands=self.c_wheels[cs] if self.wheel_commanded else None,
        )


class _RunObserver:
    """Fills the run's buffers from the closed loop, flushes the recording, shows progress."""

    def __init__(
        self,
        buf: _RunBuffers,
        sensor: Any,
        vehicle: Any,
        flush: Callable[[], None],
        bar: _Progress,
        on_control_step: Callable[[float], None] | None,
    ) -> None:
        self.buf = buf
        self.sensor = sensor
        self.radius_m = vehicle.wheel_radius_m
        self.flush = flush
        self.bar = bar
        self.on_control_step = on_control_step
        self.last_flush_s = 0.0  # simulated and wall time of the last flush
        self.last_flush_wall_s = time.perf_counter()
        self.recording = False  # a recorder takes the run's blocks (flushed as it goes)

    def measure(self, obs: Observation) -> Observation:
        """The sensor: noisy, biased, delayed errors (the loop uses it only when imperfect)."""
        return Observation(
            obs.time_s,
            obs.state,
            self.sensor(obs.errors),
            obs.preview,
            obs.speed_ref_mps,
            obs.path_length_m,
        )

    def _seen(self, k: int, loop: Any) -> None:
        """What the controller is shown at control instant k, and the true arc length."""
        buf, n_sub, obs = self.buf, self.buf.n_sub, loop.observation
        buf.c_time[k] = obs.time_s
        e = obs.errors
        buf.c_measured[k] = (e.offset_m, e.heading_error_rad, obs.speed_ref_mps)
        s_m = loop.errors.s_m  # where the observation's (lazy) preview starts
        buf.s_hint[1 + k * n_sub : 1 + (k + 1) * n_sub] = s_m
        buf.c_s[k] = s_m

    def on_reset(self, loop: Any, obs: Observation) -> None:
        self.buf.signals[0] = state_to_row(loop.state)
        self.buf.s_hint[0] = loop.errors.s_m
        self._seen(0, loop)

    @property
    def takes_blocks(self) -> bool:
        """Whether the loop may run compiled blocks (the test hook wants every step)."""
        return self.on_control_step is None

    def on_block(self, loop: Any, block: Any) -> None:
        """A compiled block of steps (``concic.run.compiled_loop.StepBlock``): its rows and
        records into the buffers, as ``on_step`` puts each step's (a perfect sensor: what
        the controller was shown is the true errors)."""
        from concic.run import compiled_loop as cl

        buf, n_sub = self.buf, self.buf.n_sub
        k0, k1 = block.first_step, block.first_step + block.steps
        r0, r1 = 1 + k0 * n_sub, 1 + k1 * n_sub
        buf.signals[r0:r1] = block.rows
        for j, col in enumerate((cl.R_FRONT, cl.R_REAR, cl.R_SPEED)):
            buf.c_cmd[k0:k1, j] = block.column(col)
        seen = slice(k0 + 1, k1 + 1)  # the instants at the steps' ends
        buf.c_time[seen] = block.column(cl.R_TIME)
        buf.c_measured[seen, 0] = block.column(cl.R_OFFSET)
        buf.c_measured[seen, 1] = block.column(cl.R_HEADING_ERROR)
        buf.c_measured[seen, 2] = block.column(cl.R_SPEED)
        s = block.arc_length_m()
        buf.c_s[seen] = s
        # the rows of each step start from the arc length at its start (``_seen``)
        first = 1 + (k0 + 1) * n_sub
        hints = np.repeat(s, n_sub)
        end = min(first + len(hints), len(buf.s_hint))
        buf.s_hint[first:end] = hints[: end - first]
        buf.rows, buf.ctrl = r1, k1
        self._after(r1)

    def on_step(self, loop: Any, result: Any) -> None:
        buf, n_sub = self.buf, self.buf.n_sub
        k = result.step - 1
        r0, r1 = 1 + k * n_sub, 1 + (k + 1) * n_sub
        buf.signals[r0:r1] = result.physics_rows
        cmd = result.command
        if isinstance(cmd, SteerCommand):
            speed = math.nan if cmd.speed_mps is None else cmd.speed_mps
            buf.c_cmd[k] = (cmd.front_steer_rad, cmd.rear_steer_rad, speed)
        else:
            buf.c_wheels[k] = (cmd.left_wheel_radps, cmd.right_wheel_radps)
            r = self.radius_m
            buf.c_cmd[k, 2] = 0.5 * r * (cmd.left_wheel_radps + cmd.right_wheel_radps)
        buf.rows, buf.ctrl = r1, k + 1
        self._seen(k + 1, loop)  # the final one too: what the last observation showed
        self._after(r1)

    def _after(self, r1: int) -> None:
        """The test hook, the recording's flush and the progress bar after rows [.., r1)."""
        buf = self.buf
        if self.on_control_step is None and not self.recording and not self.bar.enabled:
            return
        t_end = buf.time[r1 - 1]
        if self.on_control_step is not None:
            self.on_control_step(t_end)
        if self.recording and (
            t_end - self.last_flush_s >= FLUSH_EVERY_S
            or time.perf_counter() - self.last_flush_wall_s >= FLUSH_WALL_S
        ):
            # rerun's batcher and file writer threads put it on disk within a fraction of a
            # second; no blocking flush here, where a Ctrl-C could land inside rerun
            self.flush()
            self.last_flush_s, self.last_flush_wall_s = t_end, time.perf_counter()
        self.bar.update(t_end)


def simulate(
    scenario: Scenario,
    *,
    recorder: Any = None,
    progress: bool = False,
    plant: Any = None,
    controller: Any = None,
    on_control_step: Callable[[float], None] | None = None,
    revision: str | bool | None = False,
    built: tuple[Any, Any] | None = None,
) -> RunResult:
    """Run the scenario on a ``concic.run.closed_loop.ClosedLoop`` to its end.

    Never raises for a diverged, interrupted or failed run: the result's
    ``status`` and ``reason`` say what happened and when, and the arrays hold
    every physics step finished before. ``recorder`` (a
    ``concic.io.recording.RunRecorder``) receives the arrays in blocks while the
    run goes. ``controller`` (an object) replaces the scenario's controller.
    ``on_control_step(t)`` is a test hook. ``built``: the ``build_loop`` pair, when the
    caller built it already (``run_scenario`` does, before it writes anything).
    """
    if built is None:
        built = build_loop(scenario, plant=plant, controller=controller, progress=progress)
    loop, run = built
    buf, path = run.buf, loop.path
    names = loop.signal_names
    sent = [0, 0]  # rows and control instants already sent to the recorder

    def flush() -> None:
        if recorder is None:
            return
        sent[:] = buf.send(recorder, path, names, loop.preview_distances_m, sent[0], sent[1])

    run.flush = flush
    run.recording = recorder is not None
    run.on_control_step = on_control_step
    error_text = None
    # the summary's git revision: the lookup runs alongside the loop, not after it
    lookup = RevisionLookup() if revision is False else None
    wall0 = time.perf_counter()
    try:
        with single_blas_thread():
            loop.reset()
            loop.advance()
        status, reason = end_status(loop)
    except SimulationError as err:
        status, reason = "diverged", f"at t = {err.time_s:.4f} s: {err.reason}"
    except KeyboardInterrupt as err:
        status = "interrupted"
        by = getattr(err, "by", "the user")  # concic.core.errors.Terminated names its signal
        reason = f"interrupted by {by} at t = {buf.time[buf.rows - 1]:.3f} s"
    except InputError:
        raise
    except Exception as err:  # a controller or plant bug mid-run: keep what was computed
        status = "error"
        first = str(err).splitlines()[0] if str(err) else ""
        reason = f"at t = {buf.time[buf.rows - 1]:.4f} s: {type(err).__name__}: {first}"
        error_text = traceback.format_exc()
    finally:
        run.bar.close()
        wall = time.perf_counter() - wall0
        if lookup is not None:  # on every way out, so no git child outlives the run
            revision = lookup.result()
    try:
        return _result(scenario, loop, buf, status, reason, wall, flush, revision, error_text)
    finally:
        # flush closes over the loop, whose observers hold run: without this cycle the run's
        # buffers go the moment the result does, and the next run reuses their memory
        # instead of faulting in fresh pages (~2 ms a MB on a sandboxed machine)
        run.flush = _no_flush


def end_status(loop: Any) -> tuple[str, str]:
    """The run status and reason of a ``ClosedLoop`` that has ended: left the path (past
    its ``max_offset_m``), reached an open path's end, or ran its full duration."""
    t_stop = loop.state.time_s
    if loop.stop_reason == "max_offset":
        return "left_path", (
            f"|offset| {abs(loop.errors.offset_m):.6g} m exceeded max_offset_m "
            f"{loop.max_offset_m:g} m at t = {t_stop:.3f} s"
        )
    if loop.stop_reason == "path_end":
        return "completed", f"reached the end of the path at t = {t_stop:.3f} s"
    return "completed", "ran the scenario's full duration"


def build_loop(
    scenario: Scenario,
    *,
    plant: Any = None,
    controller: Any = None,
    progress: bool = False,
    observers: Sequence[Any] = (),
    compiled_steps: bool = True,
) -> tuple[Any, _RunObserver]:
    """The scenario's ``ClosedLoop`` (not yet reset) and the observer filling its run arrays.

    ``compiled_steps=False`` keeps every control step in Python (``ClosedLoop.step``) even
    where the loop could run them compiled (``concic.run.compiled_loop``): the same numbers,
    slower; for checking one against the other.

    Everything the scenario adds sits around the loop: the speed reference,
    the sensor, the disturbances, the steering misalignment; the random
    numbers come from ``numpy.random.default_rng(scenario.seed)``.
    """
    from concic.run.closed_loop import ClosedLoop, steps_per_control
    from concic.vehicles import Layout

    sim = scenario.simulation
    vehicle = scenario.vehicle
    path = build_path(scenario.path, scenario.source)
    offset_rad = scenario.disturbances.steer_offset_rad
    inner = _load_controller(scenario) if controller is None else controller
    scenario_controller = ScenarioController(inner, offset_rad)
    if plant is None:
        plant = make_scenario_plant(scenario)
    rng = np.random.default_rng(scenario.seed)
    speed_ref = SpeedReference(scenario.speed, path, sim.control_dt_s)
    sensor = ErrorSensor(scenario, rng)
    n_sub = steps_per_control(sim.control_dt_s, plant.physics_dt_s)
    n_ctrl = math.floor(sim.duration_s / sim.control_dt_s + 1e-9)
    names = signal_names(tuple(plant.wheel_names))
    diffdrive = vehicle.layout is Layout.DIFFDRIVE
    buf = _RunBuffers(n_ctrl, n_sub, names, plant.physics_dt_s, diffdrive)
    run = _RunObserver(buf, sensor, vehicle, _no_flush, _Progress(sim.duration_s, progress), None)
    init = scenario.initial
    v0 = init.speed_mps if init.speed_mps is not None else speed_ref.target(0.0, 0.0)
    speed_ref.start(v0)
    loop = ClosedLoop(
        plant,
        path,
        vehicle,
        controller=scenario_controller,
        duration_s=sim.duration_s,
        control_dt_s=sim.control_dt_s,
        speed_mps=v0,
        initial_offset_m=init.offset_m,
        initial_heading_error_rad=init.heading_error_rad,
        preview_distances_m=scenario_controller.preview_distances_m,
        stop_at_path_end=sim.stop_at_path_end,
        max_offset_m=sim.max_offset_m,
        speed_reference=speed_ref,
        measure=None if sensor.perfect else run.measure,
        disturbance=_disturbance(scenario),
        observers=(run, *observers),
        physics_rows=True,
        compiled_steps=compiled_steps,
    )
    return loop, run


def _disturbance(scenario: Scenario) -> Callable[[float], tuple[float, float]] | None:
    """The scenario's external force and moment as a function of time; None when it has none
    (the plant's disturbance then stays zero, and nothing is set every control step)."""
    d = scenario.disturbances
    if d.side_wind_n == 0.0 and not d.pulses:
        return None
    return lambda t_s: disturbance_at(scenario, t_s)


def _no_flush() -> None:
    pass


def _result(
    scenario: Scenario,
    loop: Any,
    buf: _RunBuffers,
    status: str,
    reason: str,
    wall: float,
    flush: Callable[[], None],
    revision: str | bool | None,
    error_text: str | None = None,
) -> RunResult:
    """The run's arrays and summary from the buffers (only finished, finite rows)."""
    path = loop.path
    names = loop.signal_names
    # keep only finished, finite rows (a failing block may hold NaN)
    c = buf.col
    finite = np.isfinite(buf.signals[: buf.rows, : c["lateral_accel_mps2"] + 1])
    if not finite.all():  # one reduction over the block; the row search only when it fails
        buf.rows = max(1, int(np.flatnonzero(~finite.all(axis=1))[0]))
    buf.fill_errors(path, buf.rows)
    flush()
    n, m = buf.rows, buf.ctrl
    travelled = travelled_m(buf.errors[0, :n], path)
    front, rear, speed = buf.held_commands(n)

    def kept(a: np.ndarray, upto: int) -> np.ndarray:
        # the whole buffer as it is (nothing else holds it), a copy of the part a shorter run
        # filled (so a kept result does not hold the rest of the buffer)
        return a[:upto] if upto == len(a) else a[:upto].copy()

    result = RunResult(
        scenario=scenario,
        status=status,
        reason=reason,
        end_time_s=float(buf.time[n - 1]),
        time_s=kept(buf.time, n),
        signals=kept(buf.signals, n),
        signal_names=names,
        wheel_names=tuple(loop.plant.wheel_names),
        s_m=kept(buf.errors[0], n),
        offset_m=kept(buf.errors[1], n),
        heading_error_rad=kept(buf.errors[2], n),
        curvature_per_m=kept(buf.errors[3], n),
        front_steer_cmd_rad=front,
        rear_steer_cmd_rad=rear,
        speed_cmd_mps=speed,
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
        steps_per_control=loop.steps_per_control,
        python_steps_reason=loop.compiled_reason,
        traceback_text=error_text,
    )
    result.plausibility = check_plausibility(result.time_s, result.signals, names, scenario.vehicle)
    if result.plausibility and status in ("completed", "left_path"):
        result.status, result.reason = "implausible", result.plausibility[0].message
    result.summary = summarize(result, revision)
    return result


# --- output folder -----------------------------------------------------------------------------


def _new_run_dir(root: Path, name: str) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    base = root / name
    try:
        base.mkdir(parents=True, exist_ok=True)
        for i in range(1000):
            candidate = base / (stamp if i == 0 else f"{stamp}-{i}")
            try:
                candidate.mkdir()
                return candidate
            except FileExistsError:
                continue
    except OSError as err:  # /proc/x, a read-only or full file system
        raise ParameterError(
            "out_dir", f"cannot create a run folder in {root}: {err.strerror or err}"
        ) from None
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
    controller: Any = None,
    on_control_step: Callable[[float], None] | None = None,
    live_url: str | None = None,
) -> RunResult:
    """Run a scenario (object or file). With ``out_dir``, write ``out_dir/<name>/<timestamp>/``.

    ``controller`` (an object with ``reset(vehicle, path)`` and ``__call__(obs)``)
    replaces the scenario's named controller.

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
        return simulate(
            scenario,
            progress=progress,
            plant=plant,
            controller=controller,
            on_control_step=on_control_step,
        )

    # the loop is built before the folder exists: a refusal leaves nothing, and the run
    # starts as soon as the recording does (a Ctrl-C then always finds the loop running)
    built = build_loop(scenario, plant=plant, controller=controller, progress=progress)
    root = Path(out_dir)
    created = [d for d in (root / scenario.name, root) if not d.exists()]
    run_dir = _new_run_dir(root, scenario.name)
    revision = git_revision()  # once: summary and recording name the same revision
    try:
        resolved = scenario.to_toml()
        (run_dir / "scenario.toml").write_text(resolved)
        recorder = None
        if record:
            from concic.io.recording import RunRecorder

            recorder = RunRecorder(
                run_dir / "run.rrd",
                recording_name=f"{scenario.name} {run_dir.name}",
                geometry=vehicle_geometry(scenario, plant),
                record_3d_hz=scenario.simulation.record_3d_hz,
                live_url=live_url,  # also stream to a running viewer
            )
            record_static(recorder, scenario, resolved, revision)
        try:
            result = simulate(
                scenario,
                recorder=recorder,
                progress=progress,
                plant=plant,
                controller=controller,
                on_control_step=on_control_step,
                revision=revision,
                built=built,
            )
        finally:
            recording_failure = None
            if recorder is not None:
                try:
                    recorder.close()
                except RuntimeError as err:  # rerun's file writer died: a full disk, mostly
                    recording_failure = _recording_failure(run_dir, err)
        if recording_failure is not None:
            result.status, result.reason = "error", recording_failure
            result.summary.update(status=result.status, reason=result.reason)
    except KeyboardInterrupt as err:
        # Ctrl-C / SIGTERM while the run was being set up (compiling, resetting): the folder
        # exists, so it says what happened
        _write_stub_summary(
            run_dir,
            scenario,
            f"interrupted by {getattr(err, 'by', 'the user')} before the simulation started",
            revision,
        )
        raise
    except (InputError, OSError) as err:
        # a refusal found only when the run starts (e.g. a controller's reset), or a folder
        # that cannot take the run's first files: leave nothing
        shutil.rmtree(run_dir, ignore_errors=True)
        for folder in created:
            _remove_if_empty(folder)
        if isinstance(err, OSError):
            raise ParameterError(
                "out_dir", f"cannot write the run folder {run_dir}: {err.strerror or err}"
            ) from None
        raise
    result.run_dir = run_dir
    if recorder is not None:
        recorder_path = run_dir / "run.rrd"
        result.summary["recording"] = str(recorder_path)
    try:
        if result.traceback_text is not None:
            trace_path = run_dir / "traceback.txt"
            trace_path.write_text(result.traceback_text)
            result.summary["traceback"] = str(trace_path)
        write_summary(result)
        if figures:
            from concic.io.figures import write_figures

            try:
                result.summary["figures"] = [str(p) for p in write_figures(result, run_dir)]
            except KeyboardInterrupt as err:
                # the run itself finished; say so, and that its figures did not
                by = getattr(err, "by", "the user")
                result.summary["status"] = result.status = "interrupted"
                result.summary["reason"] = result.reason = (
                    f"interrupted by {by} while drawing the figures ({result.reason})"
                )
                write_summary(result)
                raise
            write_summary(result)
    except OSError as err:
        # a full disk or a folder that went away: the run is an error, told in one line;
        # whatever was already written (the recording, an earlier summary) stays readable
        result.status = "error"
        result.reason = f"could not write the run folder {run_dir}: {err.strerror or err}"
        result.summary.update(status=result.status, reason=result.reason)
        try:
            write_summary(result)
        except OSError:
            pass
    return result


def _recording_failure(run_dir: Path, err: Exception) -> str:
    """One line for a recording that could not be written to the end."""
    why = str(err).splitlines()[0] if str(err) else type(err).__name__
    try:
        if shutil.disk_usage(run_dir).free == 0:
            why = "no space left on the device"
    except OSError:
        pass
    return f"could not write the recording {run_dir / 'run.rrd'} to the end: {why}"


def _write_stub_summary(run_dir: Path, scenario: Scenario, reason: str, revision) -> None:
    """The summary of a run that never produced a row: its status, reason and provenance."""
    import json

    import concic

    stub = {
        "scenario": scenario.name,
        "status": "interrupted",
        "reason": reason,
        "end_time_s": 0.0,
        "plant": scenario.plant,
        "controller": scenario.controller.name,
        "vehicle": scenario.vehicle.name,
        "concic_version": concic.__version__,
        "git_revision": revision,
    }
    try:
        (run_dir / "summary.json").write_text(json.dumps(stub, indent=2) + "\n")
    except OSError:
        pass


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass


def vehicle_geometry(scenario: Scenario, plant: Any) -> Any:
    """The 3D geometry to draw: the MuJoCo model's when the plant offers it."""
    from concic.io.recording import VehicleGeometry

    model = getattr(plant, "model", None)  # the MuJoCo plant's mujoco.MjModel
    if model is not None:
        from concic.io.recording import geometry_from_mujoco

        built = geometry_from_mujoco(model, scenario.vehicle)
        if built is not None:
            return built
    return VehicleGeometry.from_vehicle(scenario.vehicle)


def record_static(recorder: Any, scenario: Scenario, resolved: str, revision: str | None) -> None:
    """What a recording holds before the run: the path, steer limits, scenario, provenance."""
    import json

    import concic

    path = build_path(scenario.path, scenario.source)
    # the path's own nodes (<= 0.034 m apart on the shipped shapes) draw it as finely as
    # sampling would, without evaluating the spline point by point (~4 ms a run)
    recorder.log_path(np.column_stack([path.x_m, path.y_m]))
    recorder.log_steer_limits(scenario.vehicle.max_steer_rad, scenario.simulation.duration_s)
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
    try:
        tmp.write_text(json.dumps(out, indent=2, default=_json_default) + "\n")
        tmp.replace(path)  # never leave a half-written summary
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, tuple):
        return list(value)
    return str(value)
