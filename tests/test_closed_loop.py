"""The minimal closed loop: timing, initial errors, hooks, stop reasons, divergence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from concic.core.errors import InputError, SimulationError
from concic.core.types import (
    Observation,
    PathErrors,
    SteerCommand,
    VehicleState,
    signal_names,
    state_to_row,
)
from concic.paths import make_path
from concic.plants import make_plant
from concic.run.closed_loop import Hooks, simulate, steps_per_control
from concic.vehicles import PRESETS

V3 = PRESETS["concic3"]
LINE = make_path({"shape": "line", "length_m": 20.0}, "test")


class ConstantSteer:
    """Holds one steer angle and records what it saw."""

    def __init__(self, steer_rad: float = 0.0, speed_mps: float | None = 1.0) -> None:
        self.steer_rad = steer_rad
        self.speed_mps = speed_mps
        self.seen: list[Observation] = []
        self.resets = 0

    def reset(self, vehicle, path) -> None:
        self.resets += 1

    def __call__(self, obs: Observation) -> SteerCommand:
        self.seen.append(obs)
        return SteerCommand(self.steer_rad, 0.0, self.speed_mps)


def _run(ctrl, path=LINE, plant=None, **kw):
    plant = plant or make_plant("kinematic", V3, 0.01, steer_lag=False)
    args = {"duration_s": 2.0, "control_dt_s": 0.02, "speed_mps": 1.0}
    args.update(kw)
    return simulate(plant, ctrl, path, V3, **args)


def test_control_step_must_be_a_whole_number_of_physics_steps():
    assert steps_per_control(0.02, 0.002) == 10
    for bad in (0.015, 0.0, -0.02, math.nan):
        with pytest.raises(InputError) as info:
            steps_per_control(bad, 0.01)
        assert info.value.field == "control_dt_s" and "\n" not in str(info.value)
    with pytest.raises(InputError):
        _run(ConstantSteer(), duration_s=0.0)


def test_rows_are_control_instants_with_initial_errors():
    ctrl = ConstantSteer()
    trace = _run(ctrl, duration_s=1.0, initial_offset_m=0.3, initial_heading_error_rad=0.0)
    assert ctrl.resets == 1
    assert len(trace.time_s) == 51 and trace.stop_reason == "duration"
    assert np.allclose(np.diff(trace.time_s), 0.02)
    assert trace.errors[0] == pytest.approx([0.0, 0.3, 0.0, 0.0], abs=1e-12)
    # driving straight and parallel at 1 m/s: s grows by V t, the offset stays
    assert trace.s_m == pytest.approx(trace.time_s, abs=1e-6)
    assert np.allclose(trace.offset_m, 0.3, atol=1e-9)
    # row k's command is the one made from row k's observation
    assert [o.time_s for o in ctrl.seen] == pytest.approx(list(trace.time_s))
    assert trace.command_names == ("front_steer_rad", "rear_steer_rad", "speed_mps")
    assert trace.state_names == signal_names(("front", "rear"))


def test_constant_steer_runs_the_no_slip_circle():
    # no-slip kinematics: the rear axle turns on radius L / tan(delta), the CG on
    # sqrt(b^2 + (L / tan delta)^2), its velocity beta = atan(b tan(delta) / L) left of the body
    delta = 0.3
    a, b = V3.cg_to_front_m, V3.cg_to_rear_m
    r_rear = (a + b) / math.tan(delta)
    r_cg = math.hypot(b, r_rear)
    beta = math.atan(b / r_rear)
    path = make_path({"shape": "circle", "radius_m": r_cg}, "test")
    trace = _run(ConstantSteer(delta), path, duration_s=8.0, initial_heading_error_rad=-beta)
    assert np.max(np.abs(trace.offset_m)) < 1e-6
    assert np.allclose(trace.heading_error_rad, -beta, atol=1e-6)
    assert np.allclose(trace.errors[:, 3], 1.0 / r_cg)
    assert trace.state("yaw_rate_radps")[5] == pytest.approx(math.tan(delta) / (a + b), rel=1e-6)


def test_hooks_see_noisy_errors_while_the_trace_keeps_the_true_ones():
    ctrl = ConstantSteer()
    calls: list[tuple[int, float]] = []
    rows: list[np.ndarray] = []

    def noisy(obs: Observation) -> Observation:
        e = obs.errors
        biased = PathErrors(e.s_m, e.offset_m + 0.05, e.heading_error_rad, e.curvature_per_m)
        return Observation(obs.time_s, obs.state, biased, obs.preview, obs.speed_ref_mps)

    def after(k, seen, cmd, state: VehicleState, buf) -> None:
        assert buf.shape == (5, len(signal_names(("front", "rear"))))
        assert np.allclose(buf[-1], state_to_row(state))
        rows.append(buf.copy())

    hooks = Hooks(
        observe=noisy,
        before_step=lambda k, t, plant: calls.append((k, t)),
        after_step=after,
        physics_rows=True,
    )
    plant = make_plant("kinematic", V3, 0.004, steer_lag=False)
    trace = _run(ctrl, plant=plant, duration_s=0.2, initial_offset_m=0.1, hooks=hooks)
    assert [k for k, _ in calls] == list(range(10))
    assert [t for _, t in calls] == pytest.approx(list(trace.time_s[:-1]))
    assert all(o.errors.offset_m == pytest.approx(0.15) for o in ctrl.seen)
    assert np.allclose(trace.offset_m, 0.1, atol=1e-9)
    # physics rows step at the physics rate: x grows 4 mm per row at 1 m/s
    x = np.concatenate([r[:, 0] for r in rows])
    assert np.allclose(np.diff(x), 0.004, atol=1e-9)


def test_preview_points_are_taken_at_the_requested_distances():
    ctrl = ConstantSteer()
    path = make_path({"shape": "circle", "radius_m": 2.0}, "test")
    _run(ctrl, path, duration_s=0.1, preview_distances_m=(0.25, 1.5))
    obs = ctrl.seen[-1]
    assert [p.distance_m for p in obs.preview] == [0.25, 1.5]
    for p in obs.preview:
        phi = (obs.errors.s_m + p.distance_m) / 2.0
        assert (p.x_m, p.y_m) == pytest.approx((2 * math.sin(phi), 2 * (1 - math.cos(phi))))
    assert obs.path_length_m == math.inf  # closed path


def test_stops_at_the_path_end_and_when_leaving_the_path():
    short = make_path({"shape": "line", "length_m": 1.0}, "test")
    trace = _run(ConstantSteer(), short, duration_s=5.0)
    assert trace.stop_reason == "path_end"
    assert trace.s_m[-1] >= 1.0 - 1e-6 and trace.time_s[-1] == pytest.approx(1.0, abs=0.03)
    off = _run(ConstantSteer(0.5), duration_s=10.0, max_offset_m=0.5)
    assert off.stop_reason == "max_offset"
    assert abs(off.offset_m[-1]) > 0.5 and np.all(np.abs(off.offset_m[:-1]) <= 0.5)


class NanPlant:
    """A plant that blows up on its third step."""

    physics_dt_s = 0.01
    wheel_names = ()

    def reset(self, pose, speed_mps):
        self.t = 0.0
        return VehicleState(0.0, pose.x_m, pose.y_m, pose.yaw_rad, speed_mps, 0.0, 0.0)

    def step(self, command, n_steps=1, out=None):
        self.t += n_steps * self.physics_dt_s
        x = math.nan if self.t > 0.05 else self.t
        return VehicleState(self.t, x, 0.0, 0.0, 1.0, 0.0, 0.0)

    def set_disturbance(self, lateral_force_n=0.0, yaw_moment_nm=0.0):
        pass


def test_non_finite_state_raises_simulation_error_with_the_time():
    with pytest.raises(SimulationError) as info:
        _run(ConstantSteer(), plant=NanPlant())
    assert info.value.time_s == pytest.approx(0.06)
    assert "non-finite" in info.value.reason


def test_a_controller_returning_no_command_is_named():
    class Bad(ConstantSteer):
        def __call__(self, obs):
            return 0.1

    with pytest.raises(TypeError, match="SteerCommand or WheelSpeedCommand"):
        _run(Bad())
