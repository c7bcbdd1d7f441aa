"""The closed loop's per-step shortcuts give what the plain definitions give.

Each shortcut (one compiled call for the path errors, a preview evaluated on first use,
the LQR law on floats, the MuJoCo state read from the step's last signal row) is checked
against an independent computation of the same quantity.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from concic.controllers.lqr import LqrController
from concic.core.types import Pose2D, SteerCommand
from concic.paths import kernels
from concic.paths.base import LazyPreview
from concic.paths.projection import project_rows
from concic.paths.shapes import circle, lane_change, straight
from concic.plants import make_plant
from concic.vehicles import PRESETS


def _remainder_wrap(angle: float) -> float:
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def test_the_compiled_wrap_is_math_remainder_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    edges = [k * math.pi for k in range(-9, 10)] + [0.0, -0.0, 1e-300, -1e-12, 2.0 * math.pi]
    angles = np.concatenate([rng.uniform(-30.0, 30.0, 20000), rng.uniform(-1e5, 1e5, 5000), edges])
    got = [kernels._wrap(float(a)) for a in angles]
    want = [_remainder_wrap(float(a)) for a in angles]
    assert got == want


@pytest.mark.parametrize("path", [circle(3.0), straight(10.0)], ids=["circle", "line"])
def test_errors_in_one_call_match_projection_then_geometry(path) -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        s0 = rng.uniform(0.0, path.length_m)
        base = path.pose(s0)
        d = rng.uniform(-0.3, 0.3)
        x = base.x_m - d * math.sin(base.yaw_rad)
        y = base.y_m + d * math.cos(base.yaw_rad)
        yaw = base.yaw_rad + rng.uniform(-3.0, 3.0) + 2.0 * math.pi * rng.integers(-3, 4)
        err = path.errors_xy(x, y, yaw, s0)
        s = path.project(x, y, s0)
        px, py, th = path.pose(s).x_m, path.pose(s).y_m, path.pose(s).yaw_rad
        assert err.s_m == s
        assert err.offset_m == pytest.approx(-(x - px) * math.sin(th) + (y - py) * math.cos(th))
        assert err.heading_error_rad == pytest.approx(_remainder_wrap(yaw - th), abs=1e-12)
        assert err.path_heading_rad == pytest.approx(th, abs=1e-12)
        assert err.curvature_per_m == path.curvature(s)


def test_a_lazy_preview_is_the_preview_it_stands_for() -> None:
    path = circle(2.0)
    lazy = path.lazy_preview(1.3, (0.5, 1.0, 2.0))
    assert isinstance(lazy, LazyPreview) and len(lazy) == 3
    eager = path.preview(1.3, (0.5, 1.0, 2.0))
    assert lazy == eager and tuple(lazy) == eager and lazy[1] == eager[1]
    assert hash(lazy) == hash(eager)
    # a point a quarter circle ahead, from the circle's own geometry (centre (0, R))
    ahead = path.lazy_preview(0.0, (math.pi,))[0]
    assert (ahead.x_m, ahead.y_m) == pytest.approx((2.0, 2.0), abs=1e-9)


@pytest.mark.parametrize("vehicle", ["concic3", "car_us"])
def test_the_lqr_law_on_floats_is_the_matrix_law(vehicle) -> None:
    v = PRESETS[vehicle]
    ctrl = LqrController()
    ctrl.plan_speeds(0.5, 3.0)
    ctrl.reset(v, circle(5.0))
    rng = np.random.default_rng(0)
    for speed in rng.uniform(0.0, 4.0, 50):  # inside, between and beyond the design grid
        x = rng.normal(size=4) * [0.1, 0.05, 0.1, 0.05]
        k_state, k_input = rng.normal(size=2) * 0.2
        point = ctrl.schedule.at(speed)
        want = point.u_ff * k_input - point.gain @ (x - point.x_ff * k_state)
        got = ctrl.schedule.law(speed, x.tolist(), k_state, k_input)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_the_mujoco_state_read_from_the_rows_is_the_state_read_from_mjdata() -> None:
    vehicle = PRESETS["concic3"]
    with_rows = make_plant("mujoco", vehicle, 0.001)
    without = make_plant("mujoco", vehicle, 0.001)
    for plant in (with_rows, without):
        plant.reset(Pose2D(1.0, -2.0, 0.3), 1.0)
    out = np.empty((10, len(with_rows.signal_names)))
    for k in range(30):
        cmd = SteerCommand(0.2 * math.sin(0.1 * k), -0.1, speed_mps=1.2)
        a = with_rows.step(cmd, 10, out)
        b = without.step(cmd, 10)
        assert a == b


# --- the vectorised numpy definition the compiled row projection replaced -------------------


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


def _numpy_project_rows(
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


@pytest.mark.parametrize(
    "path",
    [circle(3.0), straight(10.0), lane_change(3.5, 20.0, 5.0, 5.0)],
    ids=["circle", "line", "lane"],
)
def test_row_projection_compiled_is_the_numpy_definition(path) -> None:
    rng = np.random.default_rng(11)
    n = 3000
    s_true = rng.uniform(-1.0, path.length_m + 1.0, n)  # beyond an open path's ends too
    base = path.states(s_true)
    d = rng.uniform(-0.4, 0.4, n)
    x = base[:, 0] - d * np.sin(base[:, 2])
    y = base[:, 1] + d * np.cos(base[:, 2])
    yaw = base[:, 2] + rng.uniform(-3.0, 3.0, n)
    hint = s_true + rng.uniform(-0.05, 0.05, n)
    got = project_rows(path, x, y, yaw, hint)
    want = _numpy_project_rows(path, x, y, yaw, hint)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)


class _Ramp:
    """Steers 1 mrad more every control step and asks for a speed that says which step."""

    def reset(self, vehicle, path) -> None:
        self.k = 0

    def __call__(self, obs) -> SteerCommand:
        cmd = SteerCommand(1e-3 * self.k, -1e-3 * self.k, speed_mps=1.0 + 1e-4 * self.k)
        self.k += 1
        return cmd


def test_the_run_holds_each_control_step_s_command_over_its_physics_rows() -> None:
    from concic.run.runner import simulate
    from concic.run.scenario import scenario_from_mapping

    scenario = scenario_from_mapping(
        {
            "name": "ramp",
            "plant": "kinematic",
            "vehicle": {"preset": "concic3"},
            "path": {"shape": "line", "length_m": 20.0},
            "speed": {"speed_mps": 1.0},
            "controller": {"name": "lqr"},
            "simulation": {"duration_s": 0.5, "control_dt_s": 0.02, "physics_dt_s": 0.005},
        },
        "ramp",
    )
    result = simulate(scenario, controller=_Ramp())
    n_sub, n_ctrl = 4, 25
    assert len(result.time_s) == 1 + n_sub * n_ctrl
    np.testing.assert_allclose(result.control_time_s, 0.02 * np.arange(n_ctrl), atol=1e-12)
    for k in range(n_ctrl):
        rows = slice(1 + k * n_sub, 1 + (k + 1) * n_sub)
        assert np.all(result.front_steer_cmd_rad[rows] == 1e-3 * k)
        assert np.all(result.rear_steer_cmd_rad[rows] == -1e-3 * k)
        assert np.all(result.speed_cmd_mps[rows] == 1.0 + 1e-4 * k)
    assert result.front_steer_cmd_rad[0] == 0.0  # the initial row carries the first command


def test_a_run_limits_blas_to_one_thread_and_gives_the_callers_setting_back() -> None:
    from threadpoolctl import threadpool_info, threadpool_limits

    from concic.core.threads import single_blas_thread

    def blas_threads() -> list[int]:
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    with threadpool_limits(limits=2, user_api="blas"):  # a caller with a threaded BLAS
        before = blas_threads()
        assert before == [2] * len(before) and before, "numpy's BLAS, seen by threadpoolctl"
        with single_blas_thread():
            assert blas_threads() == [1] * len(before)
        assert blas_threads() == before


def test_a_lazy_preview_s_positions_are_its_points_positions() -> None:
    path = circle(2.5)
    fresh = path.lazy_preview(4.0, (0.3, 1.1, 2.0))
    looked = path.lazy_preview(4.0, (0.3, 1.1, 2.0))
    points = looked.points()
    assert fresh.positions() == [(p.x_m, p.y_m) for p in points] == looked.positions()
