"""LQR path tracking on the MuJoCo plant (issue 4): a circle of radius 3 m and a lane
change at 1 m/s on CONCIC III.

The lane-change bound comes from the linear prediction: the error model
(7.22)-(7.25) with the plant's steering lag, driven by the path's curvature and
the controller's own gains and trim, integrated exactly between control
instants. MuJoCo's tyres, roll and servo are not in that model, so MuJoCo is
allowed 25 % more plus 2 mm.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from concic.controllers.lqr import LagAwareLqrController, LqrController, trim_curvatures
from concic.dynamics.tracking import tracking_model
from concic.paths.shapes import circle, lane_change
from concic.plants import make_plant
from concic.run.closed_loop import simulate
from concic.vehicles import PRESETS

V3 = PRESETS["concic3"]
SPEED, CONTROL_DT = 1.0, 0.02
LANE = lane_change(1.0, 5.0, 3.0, 4.0)


@pytest.fixture(scope="module")
def plant():
    return make_plant("mujoco", V3, 0.001)


def _run(plant, ctrl, path, duration_s):
    return simulate(
        plant, ctrl, path, V3, duration_s=duration_s, control_dt_s=CONTROL_DT, speed_mps=SPEED
    )


def test_lqr_holds_a_3_m_circle_within_2_cm(plant, record_property):
    trace = _run(plant, LqrController(), circle(3.0), 14.0)
    assert trace.stop_reason == "duration"
    steady = trace.time_s >= 8.0
    worst = float(np.max(np.abs(trace.offset_m[steady])))
    record_property("circle_steady_max_offset_m", float(worst))
    print(f"\nMuJoCo, LQR on a 3 m circle at 1 m/s: steady max |e_d| = {worst * 1000:.1f} mm")
    assert worst < 0.02
    # it is the trim that holds it there, not luck: the speed is held and it turns at V kappa
    v_u = trace.state("forward_speed_mps")[steady]
    v_w = trace.state("lateral_speed_mps")[steady]
    omega = trace.state("yaw_rate_radps")[steady]
    assert np.max(np.abs(v_u - SPEED)) < 1e-4  # the PI speed loop: no steady error (6e-8)
    assert np.mean(omega) == pytest.approx(SPEED / 3.0, rel=0.03)
    # in the steady turn the CG runs at hypot(V_u, V_w) on the circle of radius R - e_d with
    # a constant heading error, so Omega = hypot(V_u, V_w) / (R - e_d) at every instant
    # (geometry; measured within 1.4e-5). V kappa differs from it by the sideslip V_w / V_u
    # = 0.13 (0.9 %) and the 4 mm offset (0.1 %).
    np.testing.assert_allclose(
        omega, np.hypot(v_u, v_w) / (3.0 - trace.offset_m[steady]), rtol=1e-3
    )


def _linear_max_offset(ctrl, path) -> float:
    """Max |e_d| of the linear loop through the lane change (s = V t, zero initial error)."""
    ctrl.reset(V3, path)
    point = ctrl.schedule.at(SPEED)
    model = tracking_model(V3, SPEED, steer_lag_s=V3.steer_lag_s)
    n = model.a.shape[0]
    gain = np.zeros((1, n))
    gain[:, : point.gain.shape[1]] = point.gain
    x_ff = np.zeros(n)
    x_ff[: len(point.x_ff)] = point.x_ff
    x_ff[4] = point.u_ff[0]  # the lagged angle settles on the trim
    # exact discretisation with u and kappa held over a control step
    block = np.zeros((n + 2, n + 2))
    block[:n, :n], block[:n, n], block[:n, n + 1] = model.a, model.b[:, 0], model.e
    step = expm(block * CONTROL_DT)
    phi, gamma = step[:n, :n], step[:n, n:]
    x, worst = np.zeros(n), 0.0
    for k in range(int(path.length_m / SPEED / CONTROL_DT)):
        s = SPEED * k * CONTROL_DT
        k_state, k_input = trim_curvatures(path, s, V3.cg_to_rear_m, SPEED * ctrl.lead_s)
        u = point.u_ff[0] * k_input - gain[0] @ (x - x_ff * k_state)
        u = float(np.clip(u, -V3.max_steer_rad, V3.max_steer_rad))
        x = phi @ x + gamma @ np.array([u, path.curvature(s)])
        worst = max(worst, abs(x[0]))
    return worst


@pytest.mark.parametrize("controller", [LqrController, LagAwareLqrController])
def test_lane_change_max_offset_within_the_linear_prediction(plant, controller, record_property):
    predicted = _linear_max_offset(controller(), LANE)
    trace = _run(plant, controller(), LANE, 20.0)
    assert trace.stop_reason == "path_end"
    worst = float(np.max(np.abs(trace.offset_m)))
    record_property("lane_change_max_offset_m", float(worst))
    record_property("lane_change_linear_prediction_m", float(predicted))
    print(
        f"\nMuJoCo, {controller.name} through a 1 m lane change over 5 m at 1 m/s: "
        f"max |e_d| = {worst * 1000:.1f} mm (linear model {predicted * 1000:.1f} mm)"
    )
    assert worst < 1.25 * predicted + 0.002
    assert np.abs(trace.offset_m[-25:]).max() < 0.005  # settled on the new lane
