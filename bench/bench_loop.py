"""The closed loop's speed, as ratios against baselines measured in the same run (issue 11).

* ``mujoco_loop_vs_bare``: physics steps per second of a closed-loop MuJoCo run
  (the circle scenario, 40 s: the LQR's design, tyre forces, recording buffers, the
  summary; no files) over
  those of ``mujoco.mj_step(nstep=N)`` on the same model for the same number
  of steps (the model has contact friction off, so bare steps carry no tyre forces).
  Goal >= 0.7. Also against the compiled step loop at a held command (mj_step1, the
  tyre kernel, mj_step2, N steps in one call): what the loop around the physics costs.
* ``analytic_vs_python_control``: the same closed loop on both sides. CONCIC III on the
  nonlinear bicycle 3-DOF model (no steering lag) starts 0.2 m beside a straight line and
  the shipped LQR brings it back, with the drive forces held at the rolling resistance:
  a ``ClosedLoop`` on the compiled-RK4 ``nonlinear3`` plant (physics 1 kHz, control 100 Hz)
  against python-control's ``input_output_response`` of ``control.interconnect`` of
  ``concic.dynamics.nonlinear.bicycle_iosystem`` and the same LQR law as a static
  ``nlsys`` (continuous feedback). Both trajectories are returned and compared (the
  sampled and the continuous loop agree within a millimetre). Goal >= 20. Also reported:
  the closed loop's real-time factor, and the same ratio for an open-loop manoeuvre (steer
  sine, constant drive force) whose commands come from outside the loop (no goal).
* ``per_step_vs_pythonrobotics``: time per control step of PythonRobotics'
  ``lqr_steer_control`` algorithm, re-implemented here as that script does it
  (kinematic bicycle, a discrete Riccati equation iterated every step, the
  nearest course point searched over the whole course in Python), over
  concic's control step (the runner's loop: nonlinear3 plant, shipped LQR, sensor,
  recording buffers; set-up and summary excluded) on the same circle.
  Goal >= 30.
* ``fixed_cost_s`` (absolute, not a ratio): wall time of a fresh interpreter
  importing concic and running the 0.1 s circle scenario with nothing written,
  caches warm (bytecode, the OS's file cache), once on the kinematic plant and
  once on MuJoCo (each the min of ROUNDS processes after a warm-up), also with
  OPENBLAS_NUM_THREADS=1 as ``concic run`` sets it. Goal <= 0.8 s each. The
  same runs on numba's JIT (``CONCIC_JIT=1``: its disk cache warm, as without an
  ahead-of-time build) are the baseline, measured in the same run.

Each ratio is the median of paired rounds (both sides timed back to back).
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from concic.core.resources import scenarios_dir
from concic.core.types import Pose2D, SteerCommand
from concic.plants import make_plant
from concic.run.closed_loop import ClosedLoop
from concic.run.runner import simulate
from concic.run.scenario import load_scenario

ROUNDS = 5  # this machine's neighbours make single rounds scatter by +/-20 %


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def mujoco_loop_vs_bare() -> dict:
    import mujoco

    # the shipped 40 s run, the one the issue measured (40 000 physics steps)
    scenario = load_scenario(scenarios_dir() / "circle.toml")
    plant = make_plant("mujoco", scenario.vehicle, scenario.simulation.physics_dt_s)
    simulate(scenario, plant=plant)  # compile
    n_steps = round(scenario.simulation.duration_s / scenario.simulation.physics_dt_s)
    model = plant.model
    data = mujoco.MjData(model)
    # the physics as concic steps it: mj_step1, the tyre kernel, mj_step2 in the compiled
    # loop, one call for the whole run at a held command (no controller, no Python between)
    held = SteerCommand(0.0, 0.0, speed_mps=scenario.speed.speed_mps)
    ratios, compiled_ratios, loops, bares, compiled = [], [], [], [], []
    for _ in range(ROUNDS):
        loop = _timed(lambda: simulate(scenario, plant=plant))
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        bare = _timed(lambda: mujoco.mj_step(model, data, nstep=n_steps))
        plant.reset(Pose2D(), scenario.speed.speed_mps)
        step_loop = _timed(lambda: plant.step(held, n_steps))
        loops.append(loop)
        bares.append(bare)
        compiled.append(step_loop)
        ratios.append(bare / loop)
        compiled_ratios.append(step_loop / loop)
    return {
        "ratio": statistics.median(ratios),
        "ratio_range": (min(ratios), max(ratios)),
        "goal": 0.7,
        "ratio_vs_compiled_step_loop": statistics.median(compiled_ratios),
        "ratio_vs_compiled_range": (min(compiled_ratios), max(compiled_ratios)),
        "loop_s": min(loops),
        "bare_s": min(bares),
        "compiled_step_loop_s": min(compiled),
        "physics_steps": n_steps,
    }


def _manoeuvre(duration_s: float, control_dt_s: float) -> np.ndarray:
    t = control_dt_s * np.arange(round(duration_s / control_dt_s))
    return 0.1 * np.sin(2.0 * math.pi * 0.5 * t)


def _held_drive(vehicle) -> tuple[tuple[float, ...], list[float]]:
    """Wheel torques and the (front, rear) axle forces that hold the speed about level."""
    force_n = vehicle.rolling_resistance * vehicle.weight_n
    driven = [w for w in vehicle.wheels() if w.driven]
    share = force_n / len(driven)
    n_front = sum(1 for w in driven if w.x_m > 0)
    torque = tuple(share * vehicle.wheel_radius_m for _ in driven)
    return torque, [share * n_front, share * (len(driven) - n_front)]


def _paired(ours_s, theirs_s) -> tuple[list[float], list[float], list[float]]:
    """ROUNDS back-to-back measurements of both sides (each callable returns its seconds):
    (theirs / ours per round, ours, theirs)."""
    ratios, ours, theirs = [], [], []
    for _ in range(ROUNDS):
        a = ours_s()
        b = theirs_s()
        ours.append(a)
        theirs.append(b)
        ratios.append(b / a)
    return ratios, ours, theirs


class _Offsets:
    """The offset at every control instant, from compiled blocks or from single steps."""

    def on_reset(self, loop, observation) -> None:
        self.values = [loop.errors.offset_m]

    def on_step(self, loop, result) -> None:
        self.values.append(result.errors.offset_m)

    def on_block(self, loop, block) -> None:
        from concic.run.compiled_loop import R_OFFSET

        self.values.extend(block.column(R_OFFSET).tolist())


def analytic_vs_python_control() -> dict:
    import control

    from concic.controllers.base import guarded_speed
    from concic.controllers.lqr import LqrController
    from concic.dynamics import nonlinear as nl
    from concic.paths.base import wrap_angle
    from concic.paths.shapes import straight
    from concic.vehicles import PRESETS

    vehicle = PRESETS["concic3"]
    duration, control_dt, dt, offset0, speed = 5.0, 0.01, 0.001, 0.2, 1.0
    torque, axle_forces = _held_drive(vehicle)
    path = straight(40.0)

    class DesignedOnce(LqrController):
        """The shipped LQR, its gains designed once (python-control's side reuses them)."""

        def reset(self, vehicle, path) -> None:
            if getattr(self, "schedule", None) is None:
                super().reset(vehicle, path)

    lqr = DesignedOnce()
    lqr.plan_speeds(speed, speed)
    lqr.reset(vehicle, path)
    lim = vehicle.max_steer_rad
    plant = make_plant("nonlinear3", vehicle, dt, steer_lag=False)

    def concic_closed() -> np.ndarray:
        # the shipped LQR as it is: its steer angles and the reference speed, which the
        # plant's PI speed loop holds (the loop runs its control steps compiled)
        loop = ClosedLoop(
            plant,
            path,
            vehicle,
            controller=lqr,
            duration_s=duration,
            control_dt_s=control_dt,
            speed_mps=speed,
            initial_offset_m=offset0,
        )
        offsets = _Offsets()
        loop.add_observer(offsets)
        loop.reset()
        loop.advance()
        return np.array(offsets.values)

    params = nl.BicycleParams(vehicle)
    vehicle_sys = nl.bicycle_iosystem(params)

    def law(t, x, u, p) -> list[float]:
        y, psi, vu, vw, om = u  # on a line along X: e_d = Y, e_theta = psi, no trim
        v = lqr.schedule.clamp(guarded_speed(vu))
        front = lqr.schedule.law(v, [y, vw, om, wrap_angle(psi)], 0.0, 0.0)[0]
        return [max(-lim, min(lim, front)), 0.0]

    lqr_sys = control.nlsys(
        None,
        law,
        inputs=["y_m", "yaw_rad", "forward_speed_mps", "lateral_speed_mps", "yaw_rate_radps"],
        outputs=["front_steer_rad", "rear_steer_rad"],
        name="lqr",
    )
    # the plant's PI speed loop (concic.plants.analytic.plant._SpeedLoop: both poles at -4
    # 1/s, rolling-resistance feedforward, the integral held while the force saturates),
    # its force shared by the driven wheels of each axle
    bandwidth = 4.0
    k_p, k_i = 2.0 * bandwidth, bandwidth**2
    feed_forward, limit = (
        vehicle.rolling_resistance * vehicle.weight_n,
        (vehicle.tyre_friction_coefficient * vehicle.weight_n),
    )
    driven = [w for w in vehicle.wheels() if w.driven]
    front_share = sum(1 for w in driven if w.x_m > 0) / len(driven)

    def pi_force(x, u) -> tuple[float, float]:
        error = speed - u[0]
        raw = feed_forward + vehicle.mass_kg * (k_p * error + k_i * x[0])
        if raw > limit:
            return limit, min(error, 0.0)
        if raw < -limit:
            return -limit, max(error, 0.0)
        return raw, error

    speed_sys = control.nlsys(
        lambda t, x, u, p: [pi_force(x, u)[1]],
        lambda t, x, u, p: [
            front_share * pi_force(x, u)[0],
            (1.0 - front_share) * pi_force(x, u)[0],
        ],
        states=["speed_integral"],
        inputs=["forward_speed_mps"],
        outputs=["front_drive_force_n", "rear_drive_force_n"],
        name="speed_loop",
    )
    closed = control.interconnect(
        [vehicle_sys, lqr_sys, speed_sys],
        inplist=["lateral_force_n", "yaw_moment_nm"],
        outlist=list(vehicle_sys.output_labels),
    )
    t = dt * np.arange(round(duration / dt) + 1)
    u = np.zeros((2, len(t)))
    x0 = np.zeros(closed.nstates)
    x0[nl.I_VU], x0[nl.I_Y] = speed, offset0

    def python_control_closed() -> np.ndarray:
        return control.input_output_response(closed, t, u, x0).outputs[nl.I_Y]

    ours_y = concic_closed()  # compile
    theirs_y = python_control_closed()[:: round(control_dt / dt)]
    ratios, ours, theirs = _paired(
        lambda: _timed(concic_closed), lambda: _timed(python_control_closed)
    )

    # the open-loop manoeuvre, commands from outside the loop
    steer = _manoeuvre(duration, control_dt)
    open_plant = make_plant("nonlinear3", vehicle, dt, steer_lag=False)

    def concic_open() -> None:
        loop = ClosedLoop(
            open_plant,
            straight(20.0),
            vehicle,
            duration_s=duration,
            control_dt_s=control_dt,
            speed_mps=1.0,
            stop_at_path_end=False,
        )
        loop.reset()
        for d in steer:
            loop.step(SteerCommand(float(d), float(-d), drive_torque_nm=torque))

    held = np.repeat(steer, round(control_dt / dt))
    held = np.append(held, held[-1])
    u_open = np.vstack(
        [held, -held, np.full_like(t, axle_forces[0]), np.full_like(t, axle_forces[1])]
        + [np.zeros_like(t)] * 2
    )
    x0_open = np.zeros(len(nl.bicycle_state_names(params)))
    x0_open[nl.I_VU] = 1.0

    def python_control_open() -> None:
        control.input_output_response(vehicle_sys, t, u_open, x0_open)

    concic_open()  # compile
    open_ratios, open_ours, _ = _paired(
        lambda: _timed(concic_open), lambda: _timed(python_control_open)
    )
    return {
        "ratio": statistics.median(ratios),
        "ratio_range": (min(ratios), max(ratios)),
        "goal": 20.0,
        "concic_s": min(ours),
        "python_control_s": min(theirs),
        "max_offset_difference_m": float(np.max(np.abs(ours_y - theirs_y[: len(ours_y)]))),
        "concic_x_real_time": duration / min(ours),
        "open_loop_ratio": statistics.median(open_ratios),
        "open_loop_concic_x_real_time": duration / min(open_ours),
    }


# --- PythonRobotics' lqr_steer_control, as that script computes it ---------------------------


def _pr_solve_dare(a, b, q, r, max_iter=150, eps=0.01):
    x = q
    for _ in range(max_iter):
        xn = a.T @ x @ a - a.T @ x @ b @ np.linalg.inv(r + b.T @ x @ b) @ b.T @ x @ a + q
        if (abs(xn - x)).max() < eps:
            break
        x = xn
    return xn


def _pr_angle(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _pr_run(cx, cy, cyaw, ck, n_steps, dt, wheelbase, speed):
    """The script's loop: nearest point over the whole course, DARE iterated each step."""
    x, y, yaw, v = cx[0], cy[0] + 0.1, cyaw[0], speed
    pe = pth_e = 0.0
    q, r = np.eye(4), np.eye(1)
    for _ in range(n_steps):
        dxl = [x - icx for icx in cx]
        dyl = [y - icy for icy in cy]
        d = [idx**2 + idy**2 for (idx, idy) in zip(dxl, dyl, strict=True)]
        mind = min(d)
        ind = d.index(mind)
        mind = math.sqrt(mind)
        angle = _pr_angle(cyaw[ind] - math.atan2(cy[ind] - y, cx[ind] - x))
        e = -mind if angle < 0 else mind
        th_e = _pr_angle(yaw - cyaw[ind])
        a = np.zeros((4, 4))
        a[0, 0], a[0, 1], a[1, 2], a[2, 2], a[2, 3] = 1.0, dt, v, 1.0, dt
        b = np.zeros((4, 1))
        b[3, 0] = v / wheelbase
        xm = _pr_solve_dare(a, b, q, r)
        k = np.linalg.inv(b.T @ xm @ b + r) @ (b.T @ xm @ a)
        state = np.array([[e], [(e - pe) / dt], [th_e], [(th_e - pth_e) / dt]])
        delta = math.atan2(wheelbase * ck[ind], 1) + _pr_angle((-k @ state)[0, 0])
        pe, pth_e = e, th_e
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += v / wheelbase * math.tan(delta) * dt


def per_step_vs_pythonrobotics() -> dict:
    scenario = load_scenario(
        scenarios_dir() / "circle.toml", ("plant=nonlinear3", "simulation.duration_s=10.0")
    )
    plant = make_plant(scenario.plant, scenario.vehicle, scenario.simulation.physics_dt_s)
    simulate(scenario, plant=plant)  # compile
    n_ctrl = round(scenario.simulation.duration_s / scenario.simulation.control_dt_s)
    from concic.paths import make_path

    path = make_path({"shape": "circle", "radius_m": 3.0}, "bench")
    s = np.arange(0.0, path.length_m, 0.1)  # the script's course: a point every 0.1 m
    states = path.states(s)
    cx, cy, cyaw, ck = (states[:, j].tolist() for j in range(4))
    wheelbase = scenario.vehicle.wheelbase_m
    n_pr = 300
    from concic.run.runner import build_loop

    def concic_steps() -> float:
        """Seconds per control step of the runner's own loop (set-up and summary excluded)."""
        loop, _ = build_loop(scenario, plant=plant)
        loop.reset()
        t0 = time.perf_counter()
        loop.advance()  # what the runner does
        return (time.perf_counter() - t0) / n_ctrl

    def pythonrobotics_step_s() -> float:
        return _timed(lambda: _pr_run(cx, cy, cyaw, ck, n_pr, 0.1, wheelbase, 1.0)) / n_pr

    ratios, ours, theirs = _paired(concic_steps, pythonrobotics_step_s)
    return {
        "ratio": statistics.median(ratios),
        "ratio_range": (min(ratios), max(ratios)),
        "goal": 30.0,
        "concic_us_per_step": 1e6 * min(ours),
        "pythonrobotics_us_per_step": 1e6 * min(theirs),
        # the runner's own loop (shipped LQR, sensor, buffers, the plant's speed loop): the
        # closed loop a user runs, in simulated time per wall time
        "x_real_time": scenario.simulation.control_dt_s / min(ours),
        "x_real_time_median": scenario.simulation.control_dt_s / statistics.median(ours),
    }


def _fresh_run_s(plant: str, **env_set: str) -> float:
    """Min wall time of ROUNDS fresh interpreters running the 0.1 s circle on ``plant``
    (imports, scenario load, model build, prebuilt or cached kernels, first steps), after one
    warm-up."""
    env = {**os.environ, **env_set}
    # a user's Python writes bytecode on the first import; a shell that forbids it would make
    # every process compile concic's sources again, which no warm install does
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    code = (
        "from concic.run.runner import run_scenario;"
        "from concic.core.resources import scenarios_dir;"
        f"run_scenario(scenarios_dir() / 'circle.toml', overrides=('plant={plant}',"
        "'simulation.duration_s=0.1'), record=False, figures=False)"
    )
    runs = []
    for _ in range(ROUNDS + 1):  # the first warms the caches (numba's, the OS's)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=env)
        runs.append(time.perf_counter() - t0)
    return min(runs[1:])


def fixed_cost_s() -> dict:
    # `concic run` sets OPENBLAS_NUM_THREADS=1 (concic.cli.main); a Python caller of
    # run_scenario keeps OpenBLAS's threads, which make the LQR designs' small LAPACK calls
    # several times slower on a busy machine: both are reported
    from concic.core import jit
    from concic.core.aot_build import KERNEL_MODULES

    return {
        "prebuilt": all(jit.prebuilt(m) for m in KERNEL_MODULES),
        "kinematic_s": _fresh_run_s("kinematic"),
        "mujoco_s": _fresh_run_s("mujoco"),
        "kinematic_one_blas_thread_s": _fresh_run_s("kinematic", OPENBLAS_NUM_THREADS="1"),
        "mujoco_one_blas_thread_s": _fresh_run_s("mujoco", OPENBLAS_NUM_THREADS="1"),
        "kinematic_jit_s": _fresh_run_s("kinematic", CONCIC_JIT="1"),
        "mujoco_jit_s": _fresh_run_s("mujoco", CONCIC_JIT="1"),
        "goal_s": 0.8,
    }


def main() -> dict:
    results = {}
    for name, fn in (
        ("per_step_vs_pythonrobotics", per_step_vs_pythonrobotics),
        ("analytic_vs_python_control", analytic_vs_python_control),
        ("mujoco_loop_vs_bare", mujoco_loop_vs_bare),
        ("fixed_cost_s", fixed_cost_s),
    ):
        results[name] = fn()
        print(f"  {name}: {results[name]}", flush=True)
    return results
