"""Chapter 7 claims of docs/thesis-claims.md: steering laws and the optimal controller.

Every bound comes from an independent linearised loop (tests/_claims.py: equations.md's
2-DOF tyre model with the plant's steering lag, eigen-decomposed), from python-control /
scipy, or from the thesis's own numbers; runs are short (2 ms physics on nonlinear3).
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg as la
from _claims import (
    E0_M,
    SPEED_MPS,
    TH0_RAD,
    effort,
    iae,
    lag_loop_matrix,
    lag_loop_response,
    last_outside_band_s,
    least_damping_ratio,
    nonlinear_law_gain,
    proportional_gain,
    sign_changes,
)

from concic.controllers import resolve_controller
from concic.controllers.lqr_slow import SlowLqrController, SlowLqrParams
from concic.dynamics.tracking import slow_fast_split, tracking_model
from concic.paths import make_path
from concic.plants import make_plant
from concic.run.closed_loop import simulate
from concic.run.runner import run_scenario
from concic.run.scenario import load_scenario
from concic.vehicles import PRESETS

TRI = PRESETS["tricycle"]  # figure 7.7's front-steered vehicle (assumed parameters)
LINE = make_path({"shape": "line", "length_m": 40.0}, "claims")
SCEN = Path(__file__).resolve().parents[1] / "scenarios"
BAND_M = 0.02


@cache
def run(name: str, params: tuple, duration_s: float = 10.0):
    plant = make_plant("nonlinear3", TRI, 0.002)
    return simulate(
        plant,
        resolve_controller(name, dict(params)),
        LINE,
        TRI,
        duration_s=duration_s,
        control_dt_s=0.01,
        speed_mps=SPEED_MPS,
        initial_offset_m=E0_M,
        initial_heading_error_rad=TH0_RAD,
    )


def steer(trace) -> np.ndarray:
    return trace.commands[:, list(trace.command_names).index("front_steer_rad")]


def test_offset_only_proportional_feedback_hunts():
    """Line 2730 (citing [27]): proportional feedback of the offset alone "can lead in hunting
    rather than following the path"; adding the orientation error improves it (line 2731).

    Kinematic loop of delta = -k e_d at the CG: s^2 + (b V k / L) s + V^2 k / L, damping
    zeta = (b / 2) sqrt(k / L) = 0.18 at k = 0.6 (the lag lowers it further); with k_theta = k
    the damping term grows by V k / L. Both from the linear lag loop, then the runs."""
    k = 0.6
    zeta_offset = least_damping_ratio(lag_loop_matrix(TRI, proportional_gain(k, 0.0)))
    zeta_both = least_damping_ratio(lag_loop_matrix(TRI, proportional_gain(k, k)))
    lag_free = (TRI.cg_to_rear_m / 2.0) * math.sqrt(k / TRI.wheelbase_m)
    assert zeta_offset < lag_free < 0.2 and zeta_both > 0.4
    hunt = run("proportional", (("k_offset_rad_per_m", k), ("k_heading", 0.0)), 16.0)
    good = run("proportional", (("k_offset_rad_per_m", k), ("k_heading", k)), 16.0)
    # hunting: swings from side to side, overshooting past the start, still going after 12 s
    assert sign_changes(hunt.offset_m, BAND_M) >= 4
    assert -np.min(hunt.offset_m) > E0_M
    assert np.max(np.abs(hunt.offset_m[hunt.time_s > 12.0])) > 0.05
    # with the orientation error: at most one swing past the path, settled by 10 s
    assert sign_changes(good.offset_m, BAND_M) <= 1
    assert last_outside_band_s(good.time_s, good.offset_m, BAND_M) < 10.0


def test_front_slip_stays_under_4_degrees_in_the_figure_7_7_case():
    """Line 2821: the front slip angle is "very small (typically less than 4 degrees)", the
    premise of (7.13) and of the linear tyre (4.7)-(4.8)."""
    r = run("nonlinear", (("g", 0.6), ("k_1", 1.0), ("k_2", 1.0)))
    slip = r.states[:, list(r.state_names).index("slip_angle_rad/front")]
    assert np.max(np.abs(slip)) < math.radians(4.0)
    assert np.max(np.abs(slip)) > math.radians(0.5)  # it is the steered tyre that slips


@pytest.mark.parametrize("vehicle", ["tricycle", "concic3"])
@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0])
def test_slow_subsystem_lqr_matches_the_full_lqr(vehicle, speed):
    """Lines 3025-3030: "an optimal control based on only the slow subsystem will suffice".

    The full-state LQR (python-control on (7.22)-(7.25), Q = diag(q_1, 0, 0, q_2)) is the
    optimum, so the slow design's cost from figure 7.7's errors is >= it; what the slow design
    leaves out is the fast modes' reaction, second order in the ratio of the closed loop's
    slow rate to the fast modes' rate. Costs by the Lyapunov equation."""
    v = PRESETS[vehicle]
    model = tracking_model(v, speed)
    x0 = np.array([E0_M, 0.0, 0.0, TH0_RAD])
    for q_1, q_2, r in ((1.0, 1.0, 1.0), (10.0, 1.0, 1.0), (1.0, 1.0, 0.1)):
        q, rr = np.diag([q_1, 0.0, 0.0, q_2]), np.array([[r]])
        k_full, _, _ = control.lqr(model.a, model.b, q, rr)
        k_slow = SlowLqrController(SlowLqrParams(q_offset=q_1, q_heading=q_2, r_steer=r))
        k_slow = k_slow.design(v, speed).gain

        def cost(k, q=q, rr=rr):
            a_cl = model.a - model.b @ k
            return x0 @ la.solve_continuous_lyapunov(a_cl.T, -(q + k.T @ rr @ k)) @ x0, a_cl

        j_full, _ = cost(np.asarray(k_full))
        j_slow, a_cl = cost(k_slow)
        fast = np.min(np.abs(np.linalg.eigvals(slow_fast_split(model.a, model.b).a_fast)))
        lam = np.linalg.eigvals(a_cl)
        slow_rate = np.max(np.abs(lam[np.abs(lam) < 0.5 * fast]))
        assert j_full <= j_slow * (1.0 + 1e-9)
        assert j_slow / j_full - 1.0 <= (slow_rate / fast) ** 2, (q_1, q_2, r)


def test_best_fixed_g_is_near_one_not_0_6_to_0_7_on_the_assumed_tricycle():
    """Lines 2873-2874, CONTRADICTED: "g around (0.6-0.7) has shown to be more appropriate for
    a fixed gain". On the assumed tricycle the law keeps getting faster and tighter past 0.7:
    g = 1.0 settles to 2 cm in about a third of g = 0.6's time and integrates less than half its
    |e_d|, at about twice the steering effort (int delta^2), touching the 45 deg limit.

    Why, independently: the linear lag loop (no steer limit) also tracks better at g = 0.8-0.9
    than at 0.6-0.7, so 0.6-0.7 is not an optimum of speed or accuracy for this vehicle; the
    yaw-rate term scales the gain by 1/(1 - g K_1 a/L), which depends on the vehicle's a/L
    (the thesis's CONCIC II set, appendix E, is lost), and the thesis's criterion weighed the
    overall results (its figure 7.7c shows the steering angle), not settling alone."""
    runs = {g: run("nonlinear", (("g", g), ("k_1", 1.0), ("k_2", 1.0))) for g in (0.6, 0.7, 1.0)}
    settle = {g: last_outside_band_s(r.time_s, r.offset_m, BAND_M) for g, r in runs.items()}
    err = {g: iae(r.time_s, r.offset_m) for g, r in runs.items()}
    work = {g: effort(r.time_s, steer(r)) for g, r in runs.items()}
    assert settle[1.0] < 0.5 * settle[0.6] and settle[1.0] < settle[0.7] < settle[0.6]
    assert err[1.0] < 0.5 * err[0.6] and err[1.0] < err[0.7] < err[0.6]
    assert 1.8 * work[0.6] < work[1.0] < 2.6 * work[0.6]
    assert np.max(np.abs(steer(runs[1.0]))) > 0.99 * TRI.max_steer_rad
    # the linear loop, lag included, gets better beyond 0.7 too
    lin = {}
    for g in (0.6, 0.7, 0.8, 0.9):
        t, x, _ = lag_loop_response(TRI, nonlinear_law_gain(TRI, g))
        lin[g] = (last_outside_band_s(t, x[:, 0], BAND_M), iae(t, x[:, 0]))
    assert lin[0.9][0] < lin[0.8][0] < lin[0.7][0] < lin[0.6][0]
    assert lin[0.9][1] < lin[0.8][1] < lin[0.7][1] < lin[0.6][1]
    # and each run's accuracy is the linear loop's (10 %: the 22.5 deg sin/tan it drops)
    assert err[0.6] == pytest.approx(lin[0.6][1], rel=0.1)
    assert err[0.7] == pytest.approx(lin[0.7][1], rel=0.1)


def effective_gain(vehicle, g: float, k_1: float = 1.0) -> float:
    """The a*Omega term with Omega = V delta / L: delta (1 - g K_1 a / L) = -g (K_1 e_theta +
    K_2 e_d), equations.md's (7.13)-(7.15) linearised."""
    return g / (1.0 - g * k_1 * vehicle.cg_to_front_m / vehicle.wheelbase_m)


@cache
def shipped(name: str):
    path = SCEN / name
    # 2 ms physics and 10 s: the files' outcome, quicker (the 1 ms files differ by < 1 %)
    scenario = load_scenario(path, ["simulation.physics_dt_s=0.002", "simulation.duration_s=10"])
    return run_scenario(scenario, record=False, figures=False)


def test_matched_gain_pair_nonlinear_law_equals_proportional_at_its_effective_gain():
    """Figure 7.7 (lines 2877-2889): the nonlinear law beats the proportional one, which is
    REPRODUCED at equal g (test_scenarios_shipped) but only because the a*Omega term raises the
    gain by 1/(1 - g K_1 a/L) = 1.40 on the tricycle. scenarios/matched_gain/ pits the law
    (g = 0.6) against the proportional law at 0.6 x 1.40 = 0.839: lag-free their linearised
    loops are identical (the closed form), with the steering lag they differ only in where the
    lag acts. Each run matches its own linear lag loop, and the pair match each other to what
    the linear loops predict, while the proportional law at the thesis's g = 0.6 is far
    behind."""
    nl, prop = shipped("matched_gain/nonlinear.toml"), shipped("matched_gain/proportional.toml")
    g = nl.scenario.controller.params["g"]
    k = prop.scenario.controller.params
    assert effective_gain(TRI, g) == pytest.approx(1.40 * g, rel=2e-3)
    assert k["k_offset_rad_per_m"] == k["k_heading"] == pytest.approx(effective_gain(TRI, g), 1e-3)
    # lag-free: delta = g (K_1 ((a/L) delta - e_theta) - K_2 e_d) solves to the proportional law
    a_over_l = TRI.cg_to_front_m / TRI.wheelbase_m
    k_nl = nonlinear_law_gain(TRI, g)
    solved = np.array([k_nl[0], 0.0, 0.0, k_nl[3]]) / (1.0 - g * a_over_l)
    assert solved == pytest.approx(proportional_gain(k["k_offset_rad_per_m"], k["k_heading"]), 1e-3)

    lin = {}
    for label, gain in (
        ("nl", k_nl),
        ("prop", proportional_gain(k["k_offset_rad_per_m"], k["k_heading"])),
        ("prop_g", proportional_gain(g, g)),
    ):
        t, x, cmd = lag_loop_response(TRI, gain)
        lin[label] = (iae(t, x[:, 0]), effort(t, cmd), last_outside_band_s(t, x[:, 0], BAND_M))
    runs = {"nl": nl, "prop": prop}
    err = {key: iae(r.time_s, r.offset_m) for key, r in runs.items()}
    work = {key: effort(r.time_s, r.front_steer_cmd_rad) for key, r in runs.items()}
    for key in runs:
        assert err[key] == pytest.approx(lin[key][0], rel=0.1), key
        assert work[key] == pytest.approx(lin[key][1], rel=0.1), key
    # the pair are alike to within what the lag makes of them (linear: 1.3 % and 0.3 %)
    lin_gap = abs(lin["nl"][0] / lin["prop"][0] - 1.0)
    assert abs(err["nl"] / err["prop"] - 1.0) <= lin_gap + 0.03
    assert work["nl"] == pytest.approx(
        work["prop"], rel=abs(lin["nl"][1] / lin["prop"][1] - 1) + 0.03
    )
    settle = {key: last_outside_band_s(r.time_s, r.offset_m, BAND_M) for key, r in runs.items()}
    assert settle["nl"] == pytest.approx(settle["prop"], rel=0.15)
    # ...while the proportional law at the thesis's equal g is the slow dotted line of fig 7.7
    assert lin["prop_g"][0] > 1.4 * lin["nl"][0] and lin["prop_g"][2] > 2.0 * settle["nl"]


def test_dual_axle_steering_gains_little_on_a_straight_track():
    """Lines 407-409 (section 1.2.3, citing [25]): "for straight line tracks, the performance
    of the dual-axle vehicle exhibits very little improvement over single-axle vehicle and
    their tracking errors are comparable". CONCIC III, the same weights (q_1 = q_2 = R = 1 per
    steering input): the optimal cost from an initial offset and/or heading error (scipy's
    Riccati solution on the error model, (7.22)-(7.25) with one or both steering columns) is
    lower with two inputs, as it must be, but by under a fifth; the runs' RMS offsets on the
    nonlinear model are within a quarter of each other. (On curves the gain is large:
    tests/test_lqr.py::test_double_steering_reduces_rms_offset_on_a_curved_path.)"""
    v = PRESETS["concic3"]
    q = np.diag([1.0, 0.0, 0.0, 1.0])
    for x0 in ([E0_M, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, TH0_RAD], [E0_M, 0.0, 0.0, TH0_RAD]):
        cost = []
        for double in (False, True):
            model = tracking_model(v, SPEED_MPS, double_steer=double)
            p = la.solve_continuous_are(model.a, model.b, q, np.eye(model.b.shape[1]))
            cost.append(np.asarray(x0) @ p @ np.asarray(x0))
        assert 0.8 * cost[0] < cost[1] < cost[0], x0
    rms = {}
    for name in ("lqr", "lqr_double"):
        trace = simulate(
            make_plant("nonlinear3", v, 0.002),
            resolve_controller(name, {}),
            LINE,
            v,
            duration_s=10.0,
            control_dt_s=0.01,
            speed_mps=SPEED_MPS,
            initial_offset_m=E0_M,
            initial_heading_error_rad=TH0_RAD,
        )
        rms[name] = float(np.sqrt(np.mean(trace.offset_m**2)))
    assert rms["lqr_double"] == pytest.approx(rms["lqr"], rel=0.25)
