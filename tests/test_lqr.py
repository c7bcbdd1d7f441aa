"""The LQR family and the preview controller: designs against closed forms and
independent Riccati solutions, closed-loop runs on the analytical plants.

Independent references: the error model is rebuilt here from equations.md
(``_error_model``), Riccati solutions come from separate python-control /
scipy calls, and settling times from the closed-loop eigenvalues of the
linearised loop (plant steering lag included).
"""

from __future__ import annotations

import math
from functools import cache

import control
import numpy as np
import pytest
from scipy import linalg

from concic.controllers.lqr import (
    LagAwareLqrController,
    LagAwareLqrParams,
    LqrController,
    LqrParams,
    trim_curvatures,
)
from concic.controllers.lqr_double import DoubleSteerLqrController, DoubleSteerLqrParams
from concic.controllers.lqr_slow import SlowLqrController, SlowLqrParams, slow_lqr_gain
from concic.controllers.preview import PreviewController, PreviewParams, predict_pose
from concic.core.errors import InputError
from concic.core.types import Observation, PathErrors, SteerCommand, VehicleState
from concic.dynamics.tracking import kinematic_slow_subsystem
from concic.paths.shapes import circle, sine, straight
from concic.plants import make_plant
from concic.run.closed_loop import simulate
from concic.vehicles import PRESETS

V3 = PRESETS["concic3"]
E0, TH0, SPEED = 0.2, math.pi / 8, 1.0  # the thesis's figure 7.7 case
CONTROL_DT = 0.02
LINE = straight(30.0)
SINE = sine(0.5, 6.0, 1.5)


def _error_model(veh, speed, columns=(0,), lag_s=None):
    """x = [e_d, V_w, Omega, e_theta] (+ lagged angles), written out from equations.md."""
    m, iz, a, b = veh.mass_kg, veh.yaw_inertia_kgm2, veh.cg_to_front_m, veh.cg_to_rear_m
    cf, cr = veh.cornering_stiffness_front_n_per_rad, veh.cornering_stiffness_rear_n_per_rad
    v = speed
    a_mat = np.array(
        [
            [0.0, 1.0, 0.0, v],
            [0.0, -(cf + cr) / (m * v), (b * cr - a * cf) / (m * v) - v, 0.0],
            [0.0, (b * cr - a * cf) / (iz * v), -(a * a * cf + b * b * cr) / (iz * v), 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    b_all = np.array([[0.0, 0.0], [cf / m, cr / m], [a * cf / iz, -b * cr / iz], [0.0, 0.0]])
    b_mat = b_all[:, list(columns)]
    if lag_s:
        k = len(columns)
        a_mat = np.block([[a_mat, b_mat], [np.zeros((k, 4)), -np.eye(k) / lag_s]])
        b_mat = np.vstack([np.zeros((4, k)), np.eye(k) / lag_s])
    return a_mat, b_mat


def _ready(ctrl, vehicle=V3, path=LINE):
    ctrl.reset(vehicle, path)
    return ctrl


# --- designs ----------------------------------------------------------------------------


@pytest.mark.parametrize(("q_1", "q_2", "r"), [(1.0, 1.0, 1.0), (4.0, 0.5, 2.0), (10.0, 0.0, 0.3)])
@pytest.mark.parametrize(("wheelbase", "speed"), [(0.8, 1.0), (0.8, 0.3), (2.7, 20.0)])
def test_slow_gains_equal_the_kinematic_closed_form(q_1, q_2, r, wheelbase, speed):
    """k_1 = sqrt(q_1/R), k_2 = sqrt(q_2/R + 2 L k_1), for any V (equations.md)."""
    k_1 = math.sqrt(q_1 / r)
    k_2 = math.sqrt(q_2 / r + 2.0 * wheelbase * k_1)
    gain = slow_lqr_gain(*kinematic_slow_subsystem(wheelbase, speed), q_1, q_2, r)
    assert gain == pytest.approx([k_1, k_2], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("speed", [0.3, 1.0, 1.7])
def test_slow_controller_kinematic_model_uses_the_closed_form(speed):
    params = SlowLqrParams(q_offset=2.0, q_heading=0.5, r_steer=0.5, model="kinematic")
    ctrl = _ready(SlowLqrController(params))
    k_1 = math.sqrt(2.0 / 0.5)
    k_2 = math.sqrt(0.5 / 0.5 + 2.0 * V3.wheelbase_m * k_1)
    point = ctrl.schedule.at(speed)
    # on x = [e_d, V_w, Omega, e_theta]: k_1 on the rear-axle offset e_d - b e_theta
    expected = [k_1, 0.0, 0.0, k_2 - V3.cg_to_rear_m * k_1]
    assert point.gain[0] == pytest.approx(expected, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("speed", [0.2, 1.0, 2.0])
def test_slow_dynamic_design_equals_riccati_on_the_left_invariant_subspace(speed):
    """The slow coordinates z = W x span the left invariant subspace of A for the double
    pole at 0 (W A = A_s W with A_s = [[0, V], [0, 0]], W = [I_slow, M]); the gain is
    control.lqr on (A_s, W B), mapped back through W."""
    a_mat, b_mat = _error_model(V3, speed)
    ctrl = _ready(SlowLqrController(SlowLqrParams(q_offset=3.0, q_heading=0.7, r_steer=0.4)))
    w = ctrl.slow_rows(V3, speed)
    a_s = np.array([[0.0, speed], [0.0, 0.0]])
    assert np.allclose(w @ a_mat, a_s @ w, atol=1e-10)
    assert np.allclose(w[:, [0, 3]], np.eye(2))
    k, _, _ = control.lqr(a_s, w @ b_mat, np.diag([3.0, 0.7]), 0.4)
    design = ctrl.design(V3, speed)
    assert design.gain == pytest.approx(np.asarray(k) @ w, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("speed", [0.2, 1.0, 2.0])
def test_full_designs_equal_independent_riccati_solutions(speed):
    q = np.diag([2.0, 0.1, 0.2, 0.5])
    weights = {"q_offset": 2.0, "q_lateral_speed": 0.1, "q_yaw_rate": 0.2, "q_heading": 0.5}
    cases = [
        (LqrController(LqrParams(r_steer=0.7, **weights)), (0,), None, np.array([[0.7]])),
        (
            LagAwareLqrController(LagAwareLqrParams(r_steer=0.7, steer_lag_s=0.25, **weights)),
            (0,),
            0.25,
            np.array([[0.7]]),
        ),
        (
            DoubleSteerLqrController(DoubleSteerLqrParams(r_front=0.7, r_rear=3.0, **weights)),
            (0, 1),
            None,
            np.diag([0.7, 3.0]),
        ),
    ]
    for ctrl, columns, lag, r in cases:
        a_mat, b_mat = _error_model(V3, speed, columns, lag)
        q_full = linalg.block_diag(q, np.zeros((a_mat.shape[0] - 4,) * 2))
        k_ref, _, _ = control.lqr(a_mat, b_mat, q_full, r)
        gain = _ready(ctrl).design(V3, speed).gain
        assert gain == pytest.approx(np.asarray(k_ref), rel=1e-9, abs=1e-11)
        # and scipy's Riccati solver agrees: K = R^-1 B' P
        p = linalg.solve_continuous_are(a_mat, b_mat, q_full, r)
        assert gain == pytest.approx(np.linalg.solve(r, b_mat.T @ p), rel=1e-7, abs=1e-9)


def test_gains_are_scheduled_on_speed():
    ctrl = _ready(LqrController(LqrParams(schedule_points=12)))
    grid = ctrl.schedule.speeds_mps
    assert grid[0] == pytest.approx(0.2) and grid[-1] == pytest.approx(V3.max_speed_mps)
    # on a grid speed the schedule is the design; between, within 2 % of it
    exact = ctrl.design(V3, float(grid[3])).gain
    assert ctrl.schedule.at(float(grid[3])).gain == pytest.approx(exact, rel=1e-12)
    mid = 0.5 * float(grid[3] + grid[4])
    between = ctrl.design(V3, mid).gain
    assert np.max(np.abs(ctrl.schedule.at(mid).gain - between)) < 0.02 * np.abs(between).max()
    # the V_w and Omega gains grow with V (the fast states matter more at speed)
    low, high = ctrl.schedule.at(0.3).gain[0], ctrl.schedule.at(1.9).gain[0]
    assert high[1] > 2.0 * low[1] and high[2] > 2.0 * low[2]


def test_double_steer_design_steers_in_phase_for_offset_and_counter_phase_for_heading():
    """Nothing in the design names a steering mode: an offset asks a crab (both axles the
    same way), an orientation error a yaw moment (the axles opposite)."""
    gain = _ready(DoubleSteerLqrController()).design(V3, 1.0).gain
    offset_front, offset_rear = -gain[0, 0], -gain[1, 0]
    heading_front, heading_rear = -gain[0, 3], -gain[1, 3]
    assert offset_front < 0.0 and offset_rear < 0.0  # left of the path: both steer right
    assert heading_front < 0.0 < heading_rear  # nose left: front right, rear left


# --- figure 7.7 case: converge within a time the eigenvalues justify -----------------------


def _closed_loop_matrix(name: str, speed: float = SPEED, tau: float = V3.steer_lag_s):
    """The linearised loop: controller gain on the lag-augmented error model (the plant's
    lag tau), straight path."""
    a_mat, b_mat = _error_model(V3, speed, (0, 1) if name == "lqr_double" else (0,), tau)
    ctrl = _ready(CONTROLLERS[name]())
    if name == "preview":
        t = ctrl.params.horizon_s
        pred = np.array([[1.0, t, speed * t * t / 2, speed * t], [0.0, 0.0, t, 1.0]])
        gain = ctrl.schedule.at(speed).gain @ pred
    else:
        gain = ctrl.schedule.at(speed).gain
    pad = a_mat.shape[0] - gain.shape[1]
    gain = np.hstack([gain, np.zeros((gain.shape[0], pad))])  # lag-blind: no lag feedback
    return a_mat - b_mat @ gain


def settle_bound_s(name: str) -> float:
    """From the closed-loop eigenvalues and eigenvectors: x(t) = sum c_i v_i exp(lambda_i t)
    from the figure 7.7 state, so |e_d(t)| <= sum |c_i v_i,0| exp(Re lambda_i t), an
    envelope the linear loop cannot leave; the time it falls under 1 cm, plus 10 % for
    what the linearisation leaves out (the steer limit the first command nearly reaches,
    sin e_theta at 22.5 degrees)."""
    a_cl = _closed_loop_matrix(name)
    lam, vec = np.linalg.eig(a_cl)
    assert np.max(lam.real) < 0.0
    x0 = np.zeros(a_cl.shape[0])
    x0[0], x0[3] = E0, TH0
    amplitude = np.abs(np.linalg.solve(vec, x0) * vec[0])
    times = np.arange(0.0, 20.0, 0.01)
    envelope = np.exp(np.outer(times, lam.real)) @ amplitude
    return 1.1 * float(times[np.flatnonzero(envelope >= 0.01)[-1] + 1])


CONTROLLERS = {
    "lqr_slow": SlowLqrController,
    "lqr": LqrController,
    "lqr_lag": LagAwareLqrController,
    "lqr_double": DoubleSteerLqrController,
    "preview": PreviewController,
}


@cache
def _fig77(name: str, kind: str):
    plant = make_plant(kind, V3, 0.01)
    return simulate(
        plant,
        CONTROLLERS[name](),
        LINE,
        V3,
        duration_s=9.0,
        control_dt_s=CONTROL_DT,
        speed_mps=SPEED,
        initial_offset_m=E0,
        initial_heading_error_rad=TH0,
    )


@pytest.mark.parametrize("kind", ["nonlinear3", "kinematic"])
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_fig_7_7_case_converges_within_the_eigenvalue_bound(name, kind):
    bound = settle_bound_s(name)
    assert 1.0 < bound < 10.0  # the run covers it, and it is not trivially long
    trace = _fig77(name, kind)
    after = trace.time_s >= bound
    worst = np.max(np.abs(trace.offset_m[after]))
    assert worst < 0.01, f"{name} on {kind}: |e_d| {worst:.4f} m after {bound:.2f} s"
    assert np.all(np.abs(trace.heading_error_rad[after]) < 0.02)
    for col in ("front_steer_rad", "rear_steer_rad"):
        assert np.all(np.abs(trace.command(col)) <= V3.max_steer_rad + 1e-12)
    # the bound is not slack: the offset is still above 1 cm at a third of it
    before = trace.time_s <= bound / 3.0
    assert np.max(np.abs(trace.offset_m[before])) > 0.01


# --- double steering, steering lag, preview ----------------------------------------------


def _run(ctrl, path, vehicle=V3, duration=12.0, **kwargs):
    plant = make_plant("nonlinear3", vehicle, 0.01)
    return simulate(
        plant,
        ctrl,
        path,
        vehicle,
        duration_s=duration,
        control_dt_s=CONTROL_DT,
        speed_mps=SPEED,
        **kwargs,
    )


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_double_steering_reduces_rms_offset_on_a_curved_path():
    """Same error weights and the same weight per steering input, lag-aware designs."""
    weights = {"q_offset": 1.0, "q_heading": 1.0}
    front = _run(LagAwareLqrController(LagAwareLqrParams(r_steer=1.0, **weights)), SINE)
    double = DoubleSteerLqrController(
        DoubleSteerLqrParams(r_front=1.0, r_rear=1.0, steer_lag_s=V3.steer_lag_s, **weights)
    )
    both = _run(double, SINE)
    assert front.stop_reason == both.stop_reason == "path_end"
    assert rms(both.offset_m) < 0.7 * rms(front.offset_m)
    # and it does so by steering the rear axle, out of phase on the bends
    rear = both.command("rear_steer_rad")
    assert np.max(np.abs(rear)) > 0.1
    assert np.corrcoef(rear, both.command("front_steer_rad"))[0, 1] < -0.5


def _damping(matrix) -> float:
    eig = np.linalg.eigvals(matrix)
    eig = eig[np.abs(eig) > 1e-9]
    return float(np.min(-eig.real / np.abs(eig)))


def test_lag_aware_design_is_better_damped_and_tracks_better_than_lag_blind():
    tau = 0.3  # a slow actuator makes the difference plain
    lagged = V3.replace(steer_lag_s=tau)
    weights = {"q_offset": 10.0, "q_heading": 1.0}
    blind = _ready(LqrController(LqrParams(**weights)), lagged)
    aware = _ready(LagAwareLqrController(LagAwareLqrParams(**weights)), lagged)
    a_mat, b_mat = _error_model(lagged, SPEED, (0,), tau)
    k_blind = np.hstack([blind.schedule.at(SPEED).gain, [[0.0]]])
    k_aware = aware.schedule.at(SPEED).gain
    zeta_blind, zeta_aware = _damping(a_mat - b_mat @ k_blind), _damping(a_mat - b_mat @ k_aware)
    assert zeta_blind < 0.4 < 0.7 < zeta_aware
    # cost of the linear loop from the figure 7.7 state: the aware one is the optimum
    q = np.diag([10.0, 0.0, 0.0, 1.0, 0.0])

    def cost(k):
        a_cl = a_mat - b_mat @ k
        p = linalg.solve_continuous_lyapunov(a_cl.T, -(q + k.T @ k))
        x0 = np.array([E0, 0.0, 0.0, TH0, 0.0])
        return float(x0 @ p @ x0)

    assert cost(k_aware) < cost(k_blind)
    # on the nonlinear plant with that lag: less overshoot, less integrated offset
    start = {"initial_offset_m": E0, "initial_heading_error_rad": TH0}
    t_blind = _run(LqrController(LqrParams(**weights)), LINE, lagged, 10.0, **start)
    t_aware = _run(LagAwareLqrController(LagAwareLqrParams(**weights)), LINE, lagged, 10.0, **start)
    over_blind, over_aware = -np.min(t_blind.offset_m), -np.min(t_aware.offset_m)
    assert over_aware < 0.5 * over_blind
    iae = [float(np.trapezoid(np.abs(t.offset_m), t.time_s)) for t in (t_blind, t_aware)]
    assert iae[1] < iae[0]


def test_lag_aware_trim_tracks_a_curved_path_better():
    """The lag-aware trim leads by tau; on the thesis's plant lag (0.1 s) it halves the RMS."""
    blind = _run(LqrController(), SINE)
    aware = _run(LagAwareLqrController(), SINE)
    assert rms(aware.offset_m) < 0.5 * rms(blind.offset_m)


def test_preview_on_the_predicted_posture_beats_the_present_one_on_a_curve():
    """Same slow-subsystem gains; the preview law acts on the posture T = 0.3 s ahead."""
    present = _run(SlowLqrController(), SINE)
    preview = _run(PreviewController(PreviewParams(horizon_s=0.3)), SINE)
    assert rms(preview.offset_m) < 0.7 * rms(present.offset_m)


@pytest.mark.parametrize(("vw", "om"), [(0.0, 0.0), (0.1, 0.8), (-0.05, -1.5), (0.02, 1e-9)])
def test_predicted_pose_is_the_arc_of_held_body_velocities(vw, om):
    from scipy.integrate import solve_ivp

    state = VehicleState(0.0, 1.0, -2.0, 0.7, 1.2, vw, om)

    def rates(t, x):
        c, s = math.cos(x[2]), math.sin(x[2])
        return [1.2 * c - vw * s, 1.2 * s + vw * c, om]

    ref = solve_ivp(rates, (0, 0.6), [1.0, -2.0, 0.7], rtol=1e-11, atol=1e-12).y[:, -1]
    pose = predict_pose(state, 0.6)
    assert (pose.x_m, pose.y_m, pose.yaw_rad) == pytest.approx(tuple(ref), abs=1e-9)


# --- trims, limits, guards -------------------------------------------------------------------


class _TrimOnly:
    """Open loop: the LQR's trim alone, u_ff(V) kappa_input(s), no feedback."""

    def __init__(self, lag_m, lead_s):
        self.lag_m, self.lead_s = lag_m, lead_s

    def reset(self, vehicle, path):
        self.vehicle, self.path = vehicle, path
        self.u_ff = vehicle.wheelbase_m * (1.0 + vehicle.stability_factor_s2_per_m2 * SPEED**2)

    def __call__(self, obs):
        _, k_in = trim_curvatures(self.path, obs.errors.s_m, self.lag_m, SPEED * self.lead_s)
        return SteerCommand(front_steer_rad=self.u_ff * k_in, speed_mps=SPEED)


@pytest.mark.parametrize("lag", [False, True])
def test_front_steer_trim_keeps_the_cg_on_a_varying_curvature_path_open_loop(lag):
    """delta + (b/V) delta' = L kappa (the CG's sideslip b delta / L turns the velocity too),
    led by tau for a lagged actuator: open loop on the kinematic plant the CG stays on a
    gentle S path, while the static trim L kappa(s) drifts off by more than ten times as much."""
    path = sine(0.2, 8.0, 1.0)
    tau = V3.steer_lag_s if lag else 0.0
    b = V3.cg_to_rear_m

    def drift(ctrl):
        plant = make_plant("kinematic", V3, 0.01, steer_lag=lag)
        trace = simulate(plant, ctrl, path, V3, duration_s=8.0, control_dt_s=0.01, speed_mps=SPEED)
        return float(np.max(np.abs(trace.offset_m)))

    filtered, static = drift(_TrimOnly(b, tau)), drift(_TrimOnly(0.0, 0.0))
    assert filtered < 0.006, (filtered, static)
    assert static > 10.0 * filtered, (filtered, static)


def test_understeer_trim_holds_a_circle_and_without_it_the_offset_stays():
    path = circle(3.0)
    with_ff = _run(LqrController(), path, duration=10.0)
    without = _run(LqrController(LqrParams(feedforward=False)), path, duration=10.0)
    steady = with_ff.time_s > 6.0
    assert np.max(np.abs(with_ff.offset_m[steady])) < 0.01
    # feedback alone needs an offset to make the turn: |e_d| ~ L kappa / k_1 order
    assert np.min(np.abs(without.offset_m[steady])) > 5.0 * np.max(np.abs(with_ff.offset_m[steady]))


def _observation(e_d, e_theta, speed):
    state = VehicleState(0.0, 0.0, e_d, e_theta, speed, 0.0, 0.0)  # on LINE: y = e_d
    return Observation(0.0, state, PathErrors(0.0, e_d, e_theta, 0.0), speed_ref_mps=speed)


@pytest.mark.parametrize("name", list(CONTROLLERS))
@pytest.mark.parametrize("speed", [0.0, 1.0])
def test_steer_limits_and_zero_speed(name, speed):
    ctrl = _ready(CONTROLLERS[name]())
    for e_d, e_theta in [(5.0, 1.0), (-5.0, -1.0), (0.3, -2.5)]:
        cmd = ctrl(_observation(e_d, e_theta, speed))
        for angle in (cmd.front_steer_rad, cmd.rear_steer_rad):
            assert math.isfinite(angle) and abs(angle) <= V3.max_steer_rad
    assert ctrl(_observation(0.1, 0.0, max(speed, 0.5))).front_steer_rad < 0.0


def test_parameters_refuse_bad_values():
    with pytest.raises(InputError, match="q_offset"):
        LqrParams(q_offset=0.0)
    with pytest.raises(InputError, match="r_steer"):
        SlowLqrParams(r_steer=-1.0)
    with pytest.raises(InputError, match="model"):
        SlowLqrParams(model="magic")
    with pytest.raises(InputError, match="r_rear"):
        DoubleSteerLqrParams(r_rear=float("nan"))
    with pytest.raises(InputError, match="horizon_s"):
        PreviewParams(horizon_s=-0.1)
    with pytest.raises(InputError, match="vehicle"):
        _ready(DoubleSteerLqrController(), PRESETS["tricycle"])


def test_lqr_gain_equals_python_controls_lqr():
    """The gain without python-control is python-control's gain (every shipped design)."""
    import control

    from concic.controllers.lqr import LqrController, lqr_gain

    ctrl = LqrController()
    for speed in (0.3, 1.0, 2.0):
        model = ctrl.model(V3, speed)
        q, r = ctrl.weights()
        expected, _, _ = control.lqr(model.a, model.b, q, r)
        np.testing.assert_array_equal(lqr_gain(model.a, model.b, q, r), expected)
