"""Compiled control steps (``concic.run.compiled_loop``) against ``ClosedLoop.step``.

The compiled blocks must give the numbers of the Python loop bit for bit: every physics
row, every command, every error, the stop reason and the summary, on each plant family
and controller that offers a compiled law, on open and closed paths, with the stop rules
and the plant's failures; and the loop must fall back to Python steps wherever a scenario
adds something the blocks do not model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from concic.controllers.lqr import LqrController
from concic.core.errors import SimulationError
from concic.core.resources import scenarios_dir
from concic.core.types import make_observation, make_path_errors, make_vehicle_state
from concic.paths.shapes import circle
from concic.run.closed_loop import ClosedLoop
from concic.run.runner import build_loop, simulate
from concic.run.scenario import load_scenario
from concic.vehicles import PRESETS

ARRAYS = (
    "time_s",
    "signals",
    "s_m",
    "offset_m",
    "heading_error_rad",
    "curvature_per_m",
    "front_steer_cmd_rad",
    "rear_steer_cmd_rad",
    "speed_cmd_mps",
    "control_time_s",
    "measured_offset_m",
    "measured_heading_error_rad",
    "speed_ref_mps",
)


class _Blocks:
    """Counts the compiled blocks a loop ran (with on_step too, it is not handed the Python
    steps as blocks of one)."""

    count = 0

    def on_step(self, loop, result) -> None:
        pass

    def on_block(self, loop, block) -> None:
        self.count += 1


def _both(scenario):
    """The scenario run with compiled steps and with Python steps: (results, loops); each
    loop's ``blocks`` counts the compiled blocks it ran."""
    runs = []
    for compiled in (True, False):
        blocks = _Blocks()
        built = build_loop(scenario, compiled_steps=compiled, observers=(blocks,))
        built[0].blocks = blocks
        runs.append((simulate(scenario, built=built), built[0]))
    return runs


def _summary_without_wall_time(summary: dict) -> dict:
    out = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            value = _summary_without_wall_time(value)
        if key not in ("wall_time_s", "real_time_factor", "compiled_steps", "python_steps_reason"):
            out[key] = value
    return out


def _assert_same_run(fast, slow) -> None:
    assert (fast.status, fast.reason) == (slow.status, slow.reason)
    for name in ARRAYS:
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape, name
        assert np.array_equal(a, b, equal_nan=True), name
    assert _summary_without_wall_time(fast.summary) == _summary_without_wall_time(slow.summary)


CASES = {
    # plant family x controller x path: the LQR family's laws, every analytical kernel module
    "mujoco circle lqr": ("circle.toml", ("simulation.duration_s=4",)),
    "nonlinear3 circle": ("circle.toml", ("plant=nonlinear3", "simulation.duration_s=6")),
    "nonlinear2 lane change": (
        "double_lane_change.toml",
        ("plant=nonlinear2", "simulation.duration_s=8"),
    ),
    "kinematic figure eight": (
        "figure_eight.toml",
        ("plant=kinematic", "simulation.duration_s=8", "controller.name=lqr"),
    ),
    "linear3 spiral, constant speed": (
        "circle.toml",
        ("plant=linear3", "simulation.duration_s=5", "path.radius_m=6"),
    ),
    "mujoco double steer": ("double_vs_front/double_steering.toml", ("simulation.duration_s=5",)),
    "nonlinear3 double steer, lag-aware": (
        "double_vs_front/double_steering.toml",
        ("plant=nonlinear3", "simulation.duration_s=8"),
    ),
    "mujoco lag-aware": ("steer_lag/lqr_lag.toml", ("simulation.duration_s=3",)),
    "nonlinear3 lag-aware, open path end": (
        "steer_lag/lqr_lag.toml",
        ("plant=nonlinear3",),
    ),
    "tricycle, misaligned steering": (
        "circle.toml",
        (
            "plant=nonlinear3",
            "vehicle.preset=tricycle",
            "disturbances.steer_offset_rad=0.02",
            "simulation.duration_s=5",
        ),
    ),
    "car at speed, no feedforward": (
        "circle.toml",
        (
            "plant=nonlinear2",
            "vehicle.preset=car_us",
            "speed.speed_mps=15",
            "path.radius_m=200",
            "controller.params.feedforward=false",
            "simulation.duration_s=4",
            "simulation.physics_dt_s=0.002",
            "simulation.control_dt_s=0.02",
        ),
    ),
    "mujoco car: two steered front wheels": (
        "circle.toml",
        (
            "vehicle.preset=car_us",
            "speed.speed_mps=8",
            "path.radius_m=60",
            "simulation.duration_s=3",
        ),
    ),
    "one physics step per control step": (
        "circle.toml",
        ("plant=nonlinear3", "simulation.control_dt_s=0.001", "simulation.duration_s=1"),
    ),
    "linear2 figure eight, lag-aware": (
        "figure_eight.toml",
        ("controller.name=lqr_lag", "plant=linear2", "simulation.duration_s=12"),
    ),
    "left the path": (
        "circle.toml",
        (
            "plant=nonlinear3",
            "initial.offset_m=-0.2",
            "initial.heading_error_rad=-0.8",
            "simulation.max_offset_m=0.3",
            "simulation.duration_s=5",
        ),
    ),
    "speeding up: the RK4 substeps re-chosen in Python": (
        "circle.toml",
        ("plant=nonlinear3", "initial.speed_mps=0.4", "speed.speed_mps=1.6"),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_steps_give_the_python_loops_numbers_bit_for_bit(case):
    name, overrides = CASES[case]
    scenario = load_scenario(scenarios_dir() / name, overrides)
    (fast, fast_loop), (slow, slow_loop) = _both(scenario)
    assert fast_loop.compiled_reason is None, fast_loop.compiled_reason
    assert slow_loop.compiled_reason == "compiled steps turned off"
    assert fast_loop.blocks.count > 0 and slow_loop.blocks.count == 0
    assert fast.summary["compiled_steps"] and fast.summary["python_steps_reason"] is None
    assert not slow.summary["compiled_steps"]
    _assert_same_run(fast, slow)


def test_an_open_path_end_stops_the_compiled_run_where_the_python_one_stops():
    scenario = load_scenario(scenarios_dir() / "double_lane_change.toml", ("plant=nonlinear2",))
    (fast, _), (slow, _) = _both(scenario)
    assert fast.status == "completed" and "end of the path" in fast.reason
    _assert_same_run(fast, slow)


def test_a_stop_rule_ends_the_compiled_run_where_the_python_one_ends():
    # 0.2 m outside the circle, heading 0.8 rad further out: the offset passes 0.3 m on the way
    scenario = load_scenario(scenarios_dir() / "circle.toml", CASES["left the path"][1])
    (fast, loop), (slow, _) = _both(scenario)
    # the run really stopped on the offset bound, inside a block, after steps within the bound
    assert fast.status == "left_path" and 0.05 < fast.end_time_s < 1.0
    at_control = fast.measured_offset_m  # the control instants, where the bound is checked
    assert abs(fast.offset_m[-1]) > 0.3 and np.all(np.abs(at_control[:-1]) <= 0.3)
    assert loop.blocks.count > 0
    _assert_same_run(fast, slow)


class _Sensor:
    """An observer that wants every step (no on_block)."""

    def __init__(self) -> None:
        self.steps = 0

    def on_step(self, loop, result) -> None:
        self.steps += 1


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        (("disturbances.offset_noise_std_m=0.01",), "measured"),
        (("disturbances.measurement_delay_s=0.02",), "measured"),
        (("disturbances.side_wind_n=5",), "external forces"),
        (("speed.mode=curvature", "speed.max_speed_mps=1.5"), "speed reference"),
        (("controller.name=stanley",), "no compiled law"),
        (('plant_options.integrator="solve_ivp"',), "cannot be stepped by compiled code"),
        (("plant=nonlinear4w",), "cannot be stepped by compiled code"),
        (('vehicle.overrides.tyre_model="fiala"', "plant=nonlinear3"), "cannot be stepped"),
        (("plant=mujoco", "plant_options.compiled_loop=false"), "cannot be stepped"),
    ],
)
def test_what_the_blocks_do_not_model_runs_in_python(overrides, reason):
    scenario = load_scenario(
        scenarios_dir() / "circle.toml", ("plant=kinematic", "simulation.duration_s=1", *overrides)
    )
    blocks = _Blocks()
    loop, run = build_loop(scenario, observers=(blocks,))
    result = simulate(scenario, built=(loop, run))
    assert result.status == "completed"
    assert loop.compiled_reason is not None and reason in loop.compiled_reason
    assert len(result.control_time_s) == 100 and blocks.count == 0
    assert not result.summary["compiled_steps"]
    assert reason in result.summary["python_steps_reason"]


def test_an_observer_that_needs_every_step_gets_every_step():
    scenario = load_scenario(
        scenarios_dir() / "circle.toml", ("plant=nonlinear3", "simulation.duration_s=1")
    )
    sensor = _Sensor()
    loop, run = build_loop(scenario, observers=(sensor,))
    simulate(scenario, built=(loop, run))
    assert "every step" in loop.compiled_reason
    assert sensor.steps == 100


class _Records:
    """Takes blocks only: every step's record, compiled or not."""

    def on_reset(self, loop, observation) -> None:
        self.rows = []

    def on_block(self, loop, block) -> None:
        self.rows.extend(block.record[: block.steps].tolist())


@pytest.mark.parametrize(
    "overrides", [(), ("disturbances.offset_noise_std_m=0.0", "disturbances.side_wind_n=1e-9")]
)
def test_an_observer_that_takes_blocks_only_sees_every_step_compiled_or_not(overrides):
    """The same records from compiled blocks and, where the loop takes Python steps (a side
    wind of 1e-9 N), from blocks of one; the step's time, errors and command."""
    base = ("plant=nonlinear3", "simulation.duration_s=1", *overrides)
    scenario = load_scenario(scenarios_dir() / "circle.toml", base)
    seen = []
    for compiled in (True, False):
        records = _Records()
        loop, run = build_loop(scenario, observers=(records,), compiled_steps=compiled)
        result = simulate(scenario, built=(loop, run))
        seen.append(np.array(records.rows))
    fast, slow = seen
    assert fast.shape == slow.shape == (100, 9)
    assert np.array_equal(fast, slow)
    np.testing.assert_array_equal(fast[:, 0], [*result.control_time_s[1:].tolist(), 1.0])
    np.testing.assert_array_equal(fast[:, 6], result.front_steer_cmd_rad[1::10])


def test_an_observer_added_after_the_reset_that_needs_every_step_gets_every_step():
    scenario = load_scenario(
        scenarios_dir() / "circle.toml", ("plant=nonlinear3", "simulation.duration_s=1")
    )
    loop, _ = build_loop(scenario)
    loop.reset()
    assert loop.compiled_reason is None
    sensor = _Sensor()
    loop.add_observer(sensor)
    loop.advance()
    assert "every step" in loop.compiled_reason and sensor.steps == 100


def _circle_loop(plant_kind: str, compiled: bool, **kw) -> ClosedLoop:
    from concic.plants import make_plant

    vehicle = PRESETS["concic3"]
    lqr = LqrController()
    lqr.plan_speeds(1.0, 1.3)
    return ClosedLoop(
        make_plant(plant_kind, vehicle, 0.001),
        circle(3.0),
        vehicle,
        controller=lqr,
        duration_s=6.0,
        control_dt_s=0.01,
        speed_mps=1.0,
        initial_offset_m=0.05,
        compiled_steps=compiled,
        **kw,
    )


def _trajectory(loop: ClosedLoop) -> tuple:
    st, e = loop.state, loop.errors
    return (loop.step_count, st.time_s, st.x_m, st.y_m, st.yaw_rad, e.s_m, e.offset_m)


@pytest.mark.parametrize("plant_kind", ["nonlinear3", "mujoco"])
def test_a_notebook_can_mix_advance_and_step_and_gets_the_same_numbers(plant_kind):
    slow = _circle_loop(plant_kind, compiled=False)
    slow.reset()
    while not slow.done:
        slow.step()
    mixed = _circle_loop(plant_kind, compiled=True)
    mixed.reset()
    assert mixed.compiled_reason is None
    taken = [mixed.advance(7), mixed.step().step, mixed.advance(250)]
    assert taken == [7, 8, 250] and mixed.step_count == 258
    mixed.advance()
    assert mixed.done and mixed.stop_reason == slow.stop_reason == "duration"
    assert _trajectory(mixed) == _trajectory(slow)
    assert mixed.observation.errors == slow.observation.errors
    assert mixed.state == slow.state


class _Faster:
    """A constant speed reference above the start speed (1 m/s)."""

    constant_mps = 1.3

    def __call__(self, t_s: float, s_m: float) -> float:
        return self.constant_mps


@pytest.mark.parametrize("bad", [-1, 2.5, "10"])
def test_advance_refuses_a_step_count_that_is_not_a_whole_number(bad):
    from concic.core.errors import InputError

    loop = _circle_loop("kinematic", compiled=True)
    loop.reset()
    with pytest.raises(InputError, match="max_steps"):
        loop.advance(bad)
    assert loop.advance(0) == 0 and loop.step_count == 0
    assert loop.advance(np.int64(3)) == 3


@pytest.mark.parametrize("plant_kind", ["nonlinear3", "mujoco"])
def test_a_plant_failing_inside_a_block_raises_what_step_raises(plant_kind):
    """The plant's speed bound lowered to 1.1 m/s while the reference asks 1.3 m/s: the
    step that crosses it fails, compiled or not, at the same time and for the same reason,
    and the steps before it reached the observers."""
    outcomes = []
    for compiled in (True, False):
        loop = _circle_loop(plant_kind, compiled, speed_reference=_Faster())
        loop.reset()
        if plant_kind == "mujoco":
            from concic.plants.mujoco import plant as mp

            loop.plant._ctl[mp.C_SPEED_MAX] = 1.1
        else:
            from concic.plants.analytic import rk4

            loop.plant._p[rk4.P_VMAX] = 1.1
        with pytest.raises(SimulationError) as caught:
            loop.advance()
        outcomes.append((caught.value.time_s, caught.value.reason, _trajectory(loop)))
    assert outcomes[0] == outcomes[1]
    t_fail, reason, trajectory = outcomes[0]
    assert "speed beyond" in reason
    # steps finished before it (inside the same block), and it fell in the step after them
    assert trajectory[0] >= 2
    assert trajectory[1] < t_fail <= trajectory[1] + 0.01 + 1e-9


def test_the_compiled_law_is_the_controllers_law_bit_for_bit():
    """``steer_angles`` against ``LqrController.__call__`` on random observations, for the
    LQR family (front, lag-aware, double steer), with and without feedforward, and a single
    design speed."""
    from concic.controllers import resolve_controller
    from concic.controllers.scheduled_law import steer_angles
    from concic.paths.shapes import straight

    rng = np.random.default_rng(7)
    paths = (circle(4.0), straight(30.0))
    cases = [
        ("lqr", {}, "concic3"),
        ("lqr", {"feedforward": False}, "tricycle"),
        ("lqr", {"schedule_points": 1}, "car_us"),
        ("lqr_lag", {"steer_lag_s": 0.15}, "concic3"),
        ("lqr_double", {}, "concic3"),
    ]
    for name, params, preset in cases:
        vehicle = PRESETS[preset]
        for path in paths:
            ctrl = resolve_controller(name, params)
            ctrl.plan_speeds(0.5, 0.9 * vehicle.max_speed_mps)
            ctrl.reset(vehicle, path)
            law = ctrl.compiled_law()
            assert law is not None
            grid, rows, numbers, nodes, weights = law.arrays()
            for _ in range(60):
                s = float(rng.uniform(-1.0, path.length_m + 1.0))
                speed = float(rng.uniform(-0.2, 1.1 * vehicle.max_speed_mps))
                values = rng.normal(0.0, [0.3, 0.2, 0.3, 0.2, 0.05, 0.05])
                e_d, v_w, omega, e_th, d_f, d_r = (float(v) for v in values)
                state = make_vehicle_state(
                    0.0, 0.0, 0.0, 0.0, speed, v_w, omega, 0.0, 0.0, d_f, d_r,
                    (), (), (), (), (), 0.0,
                )  # fmt: skip
                errors = make_path_errors(s, e_d, e_th, 0.0, 0.0)
                obs = make_observation(0.0, state, errors, (), 1.0, path.length_m)
                cmd = ctrl(obs)
                measured = np.array([e_d, v_w, omega, e_th, speed, d_f, d_r])
                front, rear = steer_angles(
                    grid, rows, numbers, nodes, weights, path.node_table, path.closed, s, measured
                )
                assert (front, rear) == (cmd.front_steer_rad, cmd.rear_steer_rad), (name, s)


def test_a_subclass_that_changes_the_law_offers_no_compiled_law():
    class Shifted(LqrController):
        def __call__(self, observation):
            cmd = super().__call__(observation)
            return type(cmd)(cmd.front_steer_rad + 0.01, 0.0, cmd.speed_mps)

    class Softer(LqrController):
        def steer(self, observation):
            return 0.5 * super().steer(observation)

    ctrl = Shifted()
    ctrl.reset(PRESETS["concic3"], circle(3.0))
    assert ctrl.compiled_law() is None
    # an own steer() is the law: half the plain LQR's angle, and no compiled law
    softer, plain = Softer(), LqrController()
    for c in (softer, plain):
        c.reset(PRESETS["concic3"], circle(3.0))
    assert softer.compiled_law() is None
    state = make_vehicle_state(
        0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (), (), (), (), (), 0.0
    )
    obs = make_observation(0.0, state, make_path_errors(1.0, 0.05, 0.02, 0.0, 0.0), (), 1.0, 9.0)
    assert softer(obs).front_steer_rad == 0.5 * plain(obs).front_steer_rad != 0.0
    plain = LqrController()
    plain.reset(PRESETS["concic3"], circle(3.0))
    assert plain.compiled_law() is not None


def test_compiled_runs_are_deterministic_and_fill_every_instant():
    scenario = load_scenario(scenarios_dir() / "circle.toml", ("simulation.duration_s=3",))
    first = simulate(scenario)
    second = simulate(scenario)
    for name in ARRAYS:
        assert np.array_equal(getattr(first, name), getattr(second, name), equal_nan=True)
    # no hole left between blocks: every row and instant holds a finite number
    assert np.all(np.isfinite(first.signals)) and np.all(np.isfinite(first.offset_m))
    assert len(first.control_time_s) == 300
    assert np.all(np.diff(first.control_time_s) > 0)
    assert math.isclose(first.control_time_s[-1], 2.99, abs_tol=1e-9)
