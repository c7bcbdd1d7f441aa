"""Control steps run in compiled code: the closed loop without Python between the steps.

``ClosedLoop.step`` costs a few tens of microseconds of Python per control step (the
controller's call, the observation, the bookkeeping): on MuJoCo that is a third of a
run, on the analytical plants most of it. When the loop's controller is a
``ScheduledSteerLaw`` (``compiled_law()``; the shipped LQR family), the plant can
command and step itself (``steer_block()``), the sensor is perfect, nothing pushes the
vehicle and the speed reference is constant, a block of control steps runs in one
kernel call here, each step exactly as ``ClosedLoop.step`` takes it:

1. the law's steer angles from the current observation (``steer_angles``), the
   reference speed;
2. the command held for the step's physics steps (the plant's own step kernel);
3. the finite check, the warm-started projection on the path (``tracking_errors`` from
   the last arc length), the stop rules (offset bound, an open path's end, duration).

Each step's physics rows and a record of the step (time, path errors, command) are
written into ``StepBlock``'s arrays, which observers with ``on_block`` take. The block
ends early when Python is needed: a stop rule fired, the plant failed (its error is
raised as ``step`` raises it), or an analytical plant's speed moved far enough from the
one its RK4 substeps were chosen for (``ClosedLoop`` then takes one ``step``, which
checks it, and goes on). The numbers are those of ``ClosedLoop.step`` bit for bit
(``tests/test_compiled_loop.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from concic.controllers.scheduled_law import steer_angles
from concic.core.errors import SimulationError
from concic.core.jit import kernel
from concic.core.types import SteerCommand
from concic.paths import kernels as path_kernels
from concic.plants.analytic import kinematic_rk4, linear_zoh, rk4

# a step's record (``StepBlock.record`` columns): at the step's end, and its command
R_TIME, R_S, R_OFFSET, R_HEADING_ERROR, R_CURVATURE, R_PATH_HEADING = range(6)
R_FRONT, R_REAR, R_SPEED = 6, 7, 8
N_RECORD = 9
# the loop's numbers
(
    P_SPEED_REF,
    P_HAS_MAX_OFFSET,
    P_MAX_OFFSET,
    P_STOP_AT_END,
    P_END_S,
    P_STEP0,
    P_N_STEPS,
    P_PHYSICS_STEP0,
    P_DT,
    P_WINDOW,
    P_MAX_SPACING,
    P_N_SUB,
) = range(12)
N_LOOP = 12
# the observation the law reads (in/out): s, then ``steer_angles``'s measured state
O_S, O_OFFSET, O_LATERAL, O_YAW_RATE, O_HEADING_ERROR, O_FORWARD, O_FRONT, O_REAR = range(8)
N_OBS = 8
# why a block ended
(
    BLOCK_LIMIT,
    BLOCK_MAX_OFFSET,
    BLOCK_PATH_END,
    BLOCK_DURATION,
    BLOCK_PYTHON,
    BLOCK_PLANT,
    BLOCK_NONFINITE,
) = range(7)
# the analytical plants' kernel modules, by the index the block kernel switches on
ANALYTIC_KERNELS = (rk4, kinematic_rk4, linear_zoh)
I_VU = 3  # forward speed in an analytical plant's state (concic.dynamics.nonlinear.I_VU)
# the body signals' columns (concic.core.types.BODY_SIGNALS)
S_X, S_Y, S_YAW, S_VU, S_VW, S_OMEGA, S_FRONT, S_REAR = 0, 1, 2, 3, 4, 5, 8, 9


@kernel
def close_step(table, closed, loop, obs, row, record, front, rear, step_count):
    """After a control step's physics: the finite check, the projection from the last arc
    length, the record, the observation for the next step and the stop rules (the order of
    ``ClosedLoop._observe``); returns BLOCK_LIMIT to go on, else why the loop stops."""
    total = row[S_X] + row[S_Y] + row[S_YAW] + row[S_VU] + row[S_VW] + row[S_OMEGA]
    if not math.isfinite(total):
        return BLOCK_NONFINITE
    s, offset, heading_error, kappa, heading = path_kernels.tracking_errors(
        table,
        closed,
        loop[P_MAX_SPACING],
        row[S_X],
        row[S_Y],
        row[S_YAW],
        True,
        obs[O_S],
        loop[P_WINDOW],
    )
    record[R_TIME] = (loop[P_PHYSICS_STEP0] + step_count * loop[P_N_SUB]) * loop[P_DT]
    record[R_S], record[R_OFFSET], record[R_HEADING_ERROR] = s, offset, heading_error
    record[R_CURVATURE], record[R_PATH_HEADING] = kappa, heading
    record[R_FRONT], record[R_REAR], record[R_SPEED] = front, rear, loop[P_SPEED_REF]
    obs[O_S], obs[O_OFFSET], obs[O_HEADING_ERROR] = s, offset, heading_error
    obs[O_LATERAL], obs[O_YAW_RATE], obs[O_FORWARD] = row[S_VW], row[S_OMEGA], row[S_VU]
    obs[O_FRONT], obs[O_REAR] = row[S_FRONT], row[S_REAR]
    if loop[P_HAS_MAX_OFFSET] != 0.0 and abs(offset) > loop[P_MAX_OFFSET]:
        return BLOCK_MAX_OFFSET
    if loop[P_STOP_AT_END] != 0.0 and not closed and s >= loop[P_END_S]:
        return BLOCK_PATH_END
    if loop[P_STEP0] + step_count >= loop[P_N_STEPS]:
        return BLOCK_DURATION
    return BLOCK_LIMIT


@kernel
def law_command(grid, law_rows, law, nodes, weights, table, closed, obs):
    """(front, rear) of the law for the observation ``obs`` (``O_*``)."""
    return steer_angles(
        grid, law_rows, law, nodes, weights, table, closed, obs[O_S], obs[O_OFFSET:]
    )


@kernel
def end_step(plant_ok, done, status, k, table, closed, loop, obs, out, record, front, rear):
    """After control step k's physics (``done`` steps, the plant's ``status``): the block's
    result if it ends here, (steps done, why, physics steps of a failed step, status), else
    why = BLOCK_LIMIT."""
    if not plant_ok:
        return k, BLOCK_PLANT, done, status
    n_sub = out.shape[0]
    why = close_step(table, closed, loop, obs, out[n_sub - 1], record, front, rear, k + 1)
    if why == BLOCK_NONFINITE:
        return k, why, n_sub, 0
    return k + 1, why, 0, 0


@kernel
def _analytic_steps(kind, buf, work, out, n_steps):
    if kind == 0:
        return rk4.run_interval(buf, work, out, n_steps)
    if kind == 1:
        return kinematic_rk4.run_interval(buf, work, out, n_steps)
    return linear_zoh.run_interval(buf, work, out, n_steps)


@kernel(
    aot=(
        "i8, i8, f8[::1], f8[:, ::1], i8, i8, b1, b1, f8, f8, "
        "f8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], const f8[:, ::1], b1, "
        "f8[::1], f8[::1], f8[:, ::1], f8[:, ::1]"
    )
)
def analytic_block(
    n_max,
    kind,
    buf,
    work,
    b_c,
    b_z,
    steers_front,
    steers_rear,
    steer_limit,
    checked_speed,
    grid,
    law_rows,
    law,
    nodes,
    weights,
    table,
    closed,
    loop,
    obs,
    rows,
    records,
):
    """Up to ``n_max`` control steps of an analytical plant (module docstring); returns as
    ``mujoco_block`` does. A step whose speed left +-20 % of ``checked_speed`` is left to
    Python (``AnalyticPlant.step`` re-chooses the RK4 substeps there)."""
    n_sub = int(loop[P_N_SUB])
    for k in range(n_max):
        if not abs(abs(buf[b_z + I_VU]) - checked_speed) <= 0.2 * checked_speed:
            return k, BLOCK_PYTHON, 0, 0
        front, rear = law_command(grid, law_rows, law, nodes, weights, table, closed, obs)
        speed = loop[P_SPEED_REF]
        rk4.apply_steer_speed(buf, b_c, steers_front, steers_rear, steer_limit, front, rear, speed)
        out = rows[k * n_sub : (k + 1) * n_sub]
        done, status = _analytic_steps(kind, buf, work, out, n_sub)
        ok = status == rk4.STATUS_OK
        end = end_step(ok, done, status, k, table, closed, loop, obs, out, records[k], front, rear)
        if end[1] != BLOCK_LIMIT:
            return end
    return n_max, BLOCK_LIMIT, 0, 0


@dataclass(frozen=True)
class StepBlock:
    """Control steps ``first_step`` .. ``first_step + steps - 1`` (0-based) run as a block.

    ``rows``: their physics rows (steps x steps_per_control, the plant's signal layout; none
    for a Python step of a loop without ``physics_rows``, ``one_step_block``);
    ``record``: per step, at its end, the time, arc length, offset, heading error,
    curvature and path heading, then the command held during it (front, rear, speed;
    ``R_*`` columns). Views of the loop's buffers: the next block overwrites them.
    """

    first_step: int
    steps: int
    rows: np.ndarray
    record: np.ndarray

    def column(self, index: int) -> np.ndarray:
        return self.record[: self.steps, index]

    def arc_length_m(self) -> np.ndarray:
        """The arc length at each step's end."""
        return self.column(R_S)

    def end_time_s(self) -> float:
        """The time at the last step's end."""
        return float(self.record[self.steps - 1, R_TIME])

    def final_errors(self) -> tuple[float, float, float, float, float]:
        """(s, offset, heading error, curvature, path heading) at the last step's end
        (``PathErrors``' fields)."""
        r = self.record[self.steps - 1]
        return (
            float(r[R_S]),
            float(r[R_OFFSET]),
            float(r[R_HEADING_ERROR]),
            float(r[R_CURVATURE]),
            float(r[R_PATH_HEADING]),
        )


def one_step_block(result, rows: np.ndarray | None, n_signals: int) -> StepBlock:
    """A Python step (``StepResult``) as a block of one, for observers that take blocks only:
    its physics rows (none without ``physics_rows``) and its record (a command without
    steer angles or speed, a ``WheelSpeedCommand``, records NaN there)."""
    record = np.full((1, N_RECORD), np.nan)
    e = result.errors
    record[0, :R_FRONT] = (
        result.observation.time_s,
        e.s_m,
        e.offset_m,
        e.heading_error_rad,
        e.curvature_per_m,
        e.path_heading_rad,
    )
    cmd = result.command
    if isinstance(cmd, SteerCommand):
        speed = np.nan if cmd.speed_mps is None else cmd.speed_mps
        record[0, R_FRONT:] = (cmd.front_steer_rad, cmd.rear_steer_rad, speed)
    held = np.empty((0, n_signals)) if rows is None else rows
    return StepBlock(result.step - 1, 1, held, record)


BLOCK_STEPS = 200  # control steps per block at most: 2 s of a 100 Hz loop
BLOCK_ROWS = 20_000  # physics rows per block at most (the buffer is rows x signals)


@dataclass(frozen=True)
class BlockOutcome:
    """What a block left to Python: ``python_step`` (the next step needs ``ClosedLoop.step``)
    or ``error`` (the plant failed or the state is not finite: raise it)."""

    python_step: bool = False
    error: Exception | None = None


class CompiledSteps:
    """A loop's block buffers and the kernel arguments that stay fixed over a run.

    ``set_rules`` takes the loop's speed reference and stop rules once; ``run`` runs one
    block from the loop's current state and errors and returns the ``StepBlock`` and its
    ``BlockOutcome``, from which ``ClosedLoop.advance`` takes the loop's new state.
    """

    def __init__(self, law, path, steps_per_control: int, n_signals: int, window_m: float):
        self.law_arrays = law.arrays()
        self.table = path.node_table
        self.closed = bool(path.closed)
        self.n_sub = int(steps_per_control)
        self.capacity = max(1, min(BLOCK_STEPS, BLOCK_ROWS // self.n_sub))
        self.rows = np.empty((self.capacity * self.n_sub, n_signals))
        self.records = np.empty((self.capacity, N_RECORD))
        self.obs = np.empty(N_OBS)
        self.numbers = np.zeros(N_LOOP)
        self.numbers[P_WINDOW] = window_m
        self.numbers[P_MAX_SPACING] = path.max_spacing_m
        self.numbers[P_N_SUB] = self.n_sub

    def set_rules(
        self,
        speed_ref_mps: float,
        max_offset_m: float | None,
        stop_at_end: bool,
        end_s_m: float,
        n_steps: int,
    ) -> None:
        p = self.numbers
        p[P_SPEED_REF] = speed_ref_mps
        p[P_HAS_MAX_OFFSET] = 0.0 if max_offset_m is None else 1.0
        p[P_MAX_OFFSET] = 0.0 if max_offset_m is None else max_offset_m
        p[P_STOP_AT_END] = 1.0 if stop_at_end else 0.0
        p[P_END_S] = end_s_m
        p[P_N_STEPS] = n_steps

    def run(self, plant, state, errors, step_count: int, max_steps: int):
        """One block of at most ``max_steps`` control steps from ``state`` and ``errors``;
        returns (StepBlock, BlockOutcome), or None when the plant cannot take one now."""
        bound = plant.steer_block()
        if bound is None:
            return None
        module, arguments = bound[0], bound[1:]
        obs, p = self.obs, self.numbers
        obs[O_S], obs[O_OFFSET], obs[O_HEADING_ERROR] = (
            errors.s_m,
            errors.offset_m,
            errors.heading_error_rad,
        )
        obs[O_LATERAL], obs[O_YAW_RATE], obs[O_FORWARD] = (
            state.lateral_speed_mps,
            state.yaw_rate_radps,
            state.forward_speed_mps,
        )
        obs[O_FRONT], obs[O_REAR] = state.front_steer_rad, state.rear_steer_rad
        dt = plant.physics_dt_s
        physics0 = round(plant.time_s / dt)
        p[P_STEP0], p[P_PHYSICS_STEP0], p[P_DT] = step_count, physics0, dt
        n = max(1, min(int(max_steps), self.capacity))
        tail = (*self.law_arrays, self.table, self.closed, p, obs, self.rows, self.records)
        if module in ANALYTIC_KERNELS:
            kind = ANALYTIC_KERNELS.index(module)
            result = analytic_block(n, kind, *arguments, *tail)
        else:
            from concic.run.compiled_mujoco import mujoco_block

            result = mujoco_block(n, *arguments[0], *arguments[1:], *tail)
        done, why, failed_steps, status = (int(v) for v in result)
        n_sub = self.n_sub
        block = StepBlock(step_count, done, self.rows[: done * n_sub], self.records[:done])
        physics = done * n_sub + failed_steps  # a block that ended on a failure took more
        last = None
        if done:
            r = self.records[done - 1]
            last = SteerCommand(float(r[R_FRONT]), float(r[R_REAR]), float(r[R_SPEED]))
        plant.finish_block(physics, last, why == BLOCK_PLANT)
        error = None
        if why == BLOCK_PLANT:
            error = plant.block_failure(status, failed_steps)
        elif why == BLOCK_NONFINITE:
            error = SimulationError(plant.time_s, "non-finite vehicle state")
        return block, BlockOutcome(why == BLOCK_PYTHON, error)
