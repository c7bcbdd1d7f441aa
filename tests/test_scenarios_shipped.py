"""Each shipped scenario does what its description says, checked against closed forms.

The MuJoCo files run on their own plant, unrecorded, against numbers computed
here independently: kinematic turning geometry, linear tyre slip, the
Archimedean spiral's curvature, force balance. The thesis files (nonlinear3)
are checked against section 7.2.3's findings (test_scenario.py has the IAE
and g = 2.0 checks). Last, CLI output and refusals found by running the
shipped files end to end.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from concic.run.inputs import SPEED_REF_MAX_JERK_MPS3
from concic.run.metrics import SETTLE_BAND_M
from concic.run.runner import run_scenario
from concic.run.scenario import load_scenario

SCEN = Path(__file__).resolve().parents[1] / "scenarios"


def _run(name: str, *overrides: str):
    return run_scenario(load_scenario(SCEN / name, list(overrides)), record=False, figures=False)


def _last_outside_band(t: np.ndarray, e: np.ndarray, band: float) -> float:
    out = np.flatnonzero(np.abs(e) > band)
    if out.size and out[-1] == len(e) - 1:
        return math.inf  # still outside at the end
    return float(t[out[-1] + 1]) if out.size else 0.0


def test_lateral_pulse_leaves_the_band_and_recovers() -> None:
    r = _run("straight_lateral_pulse.toml")
    (pulse,) = r.scenario.disturbances.pulses
    t, e = r.time_s, r.offset_m
    t_end = pulse.start_s + pulse.duration_s
    assert np.max(np.abs(e[t < pulse.start_s])) < 1e-4  # on the path until the gust
    # force balance once the tyres have built up: the tyre side forces cancel the gust
    tyres = sum(r.signal(f"lateral_force_n/{w}") for w in r.wheel_names)
    held = (t > pulse.start_s + 0.3) & (t < t_end - 0.01)
    assert np.mean(tyres[held]) == pytest.approx(-pulse.force_n, rel=0.03)
    # a push to the left (+y body) moves the vehicle left of the path: e_d > 0
    peak = int(np.argmax(np.abs(e)))
    assert e[peak] > 0.0 and pulse.start_s < t[peak] < t_end + 0.5
    # the gust must push it out of the 2 cm band, else "settling" measures nothing
    assert e[peak] > 1.2 * SETTLE_BAND_M
    back = _last_outside_band(t, e, SETTLE_BAND_M)
    assert t_end < back < t_end + 1.0
    assert r.summary["settling_time_2cm_s"] == pytest.approx(back, abs=2e-3)
    assert np.max(np.abs(e[t > back + 2.0])) < 5e-3


def test_circle_steady_offset_and_kinematic_sideslip() -> None:
    """Steady |e_d| < 2 cm (issue 4); body heading lags the tangent by the CG's sideslip,
    asin(b/R) for a front-steered vehicle minus the rear tyre slip angle (linear tyre)."""
    r = _run("circle.toml", "simulation.duration_s=12.0")
    v, spec = r.scenario.vehicle, r.scenario.path
    radius, speed = spec["radius_m"], r.scenario.speed.speed_mps
    steady = r.time_s > 8.0
    assert np.max(np.abs(r.offset_m[steady])) < 0.02
    wheelbase = v.cg_to_front_m + v.cg_to_rear_m
    rear_force = v.mass_kg * speed**2 / radius * v.cg_to_front_m / wheelbase
    rear_slip = rear_force / v.cornering_stiffness_rear_n_per_rad
    expected = -(math.asin(v.cg_to_rear_m / radius) - rear_slip)  # left turn: e_theta < 0
    # 1.5 %: the kinematic value alone (-0.1405 rad) is 5 % away and would fail
    assert np.mean(r.heading_error_rad[steady]) == pytest.approx(expected, rel=0.015)


def test_double_steering_beats_front_steering_with_kinematic_steer_angles() -> None:
    double = _run("double_vs_front/double_steering.toml")
    front = _run("double_vs_front/front_steering.toml")
    assert double.summary["rms_offset_m"] < 0.7 * front.summary["rms_offset_m"]
    assert double.summary["max_abs_offset_m"] < front.summary["max_abs_offset_m"]
    v = front.scenario.vehicle
    wheelbase, b = v.cg_to_front_m + v.cg_to_rear_m, v.cg_to_rear_m
    radius = 3.0  # the arc of both files
    segs = front.scenario.path["segments"]
    assert [s["radius_m"] for s in segs if s["type"] == "arc"] == [radius]
    # the middle of the arc: after the 3 m line and 1.5 m clothoid, 2 pi R / 3 long
    arc_start = 4.5
    arc_len = radius * math.radians(120.0)
    for r in (front, double):
        mid = (r.s_m > arc_start + 2.0) & (r.s_m < arc_start + arc_len - 0.5)
        assert mid.sum() > 1000
        tan_f = np.tan(r.signal("front_steer_rad")[mid]).mean()
        tan_r = np.tan(r.signal("rear_steer_rad")[mid]).mean()
        if r is front:
            # rear unit straight: the turn centre is on the rear axle line, R0 = sqrt(R^2 - b^2)
            assert tan_r == pytest.approx(0.0, abs=1e-3)
            assert tan_f == pytest.approx(wheelbase / math.sqrt(radius**2 - b**2), rel=0.03)
        else:
            # no slip: tan(delta_f) - tan(delta_r) = L / R0, the centre near abeam the CG
            assert tan_r < 0.0 < tan_f
            assert tan_f - tan_r == pytest.approx(wheelbase / radius, rel=0.03)


def test_diffdrive_wheel_speeds_follow_the_turning_geometry() -> None:
    r = _run("diffdrive_composite.toml")
    v = r.scenario.vehicle
    assert r.status == "completed" and r.summary["path_completion"] == pytest.approx(1.0)
    left, right = (r.signal(f"wheel_speed_radps/{w}") for w in r.wheel_names[:2])
    # inside the first arc (R = 2 m, left turn) after the entry clothoid (s = 3 .. 4 m)
    arc = (r.s_m > 4.5) & (r.s_m < 4.0 + 2.0 * math.pi / 2.0 - 0.3)
    ratio = np.mean(((right - left) / (right + left))[arc])
    assert ratio == pytest.approx(v.half_track_m / 2.0, rel=0.02)
    rim_speed = np.mean(((right + left) / 2.0)[arc]) * v.wheel_radius_m
    assert rim_speed == pytest.approx(r.scenario.speed.speed_mps, rel=0.01)
    # converged from 0.2 m / 22.5 deg before the first curve ends
    assert np.max(np.abs(r.offset_m[r.time_s > 5.0])) < 0.015


def test_figure_eight_projection_stays_on_its_branch() -> None:
    r = _run("figure_eight.toml")
    ds = np.diff(r.s_m)
    wraps = ds < -0.5 * r.path_length_m
    assert r.path_closed and wraps.sum() == 1  # 45 m on a 34 m loop: one lap completed
    ds[wraps] += r.path_length_m
    # forward by about V dt at every step: no jump to the other branch at the crossing
    dt = np.diff(r.time_s)
    assert np.all(ds > 0.0) and np.all(ds < 1.5 * r.scenario.speed.speed_mps * dt)
    assert np.max(np.abs(r.offset_m)) < 0.02


def _archimedean(r0: float, r1: float, turns: float, n: int = 200_001):
    """Arc length and curvature of r = r0 + c theta (polar), from the closed form
    kappa = (r^2 + 2 c^2) / (r^2 + c^2)^1.5."""
    c = (r1 - r0) / (2.0 * math.pi * turns)
    theta = np.linspace(0.0, 2.0 * math.pi * turns, n)
    rad = r0 + c * theta
    speed = np.sqrt(rad**2 + c**2)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(theta))])
    return s, (rad**2 + 2.0 * c**2) / speed**3


def test_spiral_speed_follows_the_curvature_limit() -> None:
    r = _run("spiral_speed_regulation.toml")
    sc = r.scenario
    p, sp = sc.path, sc.speed
    s_ref, kappa = _archimedean(p["start_radius_m"], p["end_radius_m"], p["turns"])
    # the numbers the description states
    assert 1.0 / kappa[0] == pytest.approx(7.98, abs=0.01)
    assert 1.0 / kappa[-1] == pytest.approx(1.43, abs=0.01)
    assert r.status == "completed" and r.path_length_m == pytest.approx(s_ref[-1], rel=1e-3)
    # curvature grows along the spiral, so the previewed maximum is at s + preview
    k = r.steps_per_control
    s_ctl = r.s_m[::k][: len(r.control_time_s)]
    k_ahead = np.interp(np.minimum(s_ctl + sp.preview_m, s_ref[-1]), s_ref, kappa)
    limit = np.clip(
        np.sqrt(sp.max_lateral_accel_mps2 / k_ahead), sp.min_speed_mps, sp.max_speed_mps
    )
    ref = r.speed_ref_mps
    # never above the lateral-acceleration limit (the jerk-limited reference trails by
    # r^2 / (2 j) at most, and feeds the limit's own rate forward, so it does not lag)
    assert np.all(ref <= limit * 1.01 + 1e-3)
    # the preview reaches the path's end and the limit stops falling: a corner the jerk bound
    # rounds. Before it the reference is on the limit; after it, the reference's rate -r goes
    # back to 0 at j, so it passes below the now constant limit by r^2 / (2 j)
    corner = int(np.flatnonzero(s_ctl + sp.preview_m >= s_ref[-1])[0])
    assert ref[:corner] == pytest.approx(limit[:corner], rel=0.01, abs=1e-3)
    tc = r.control_time_s
    rate = (limit[corner - 1] - limit[corner - 6]) / (tc[corner - 1] - tc[corner - 6])
    under = np.max(limit[corner:] - ref[corner:])
    assert rate < 0.0 and under == pytest.approx(
        rate**2 / (2.0 * SPEED_REF_MAX_JERK_MPS3), rel=0.05
    )
    end_speed = math.sqrt(sp.max_lateral_accel_mps2 / kappa[-1])
    assert end_speed == pytest.approx(0.93, abs=0.01)
    forward = r.signal("forward_speed_mps")
    assert forward[-1] == pytest.approx(end_speed, rel=0.02)
    assert np.max(forward) < sp.max_speed_mps * 1.01
    settled = r.time_s > 3.0
    a_y = np.abs(r.signal("lateral_accel_mps2"))
    assert np.max(a_y[settled]) < 1.1 * sp.max_lateral_accel_mps2
    assert np.max(np.abs(r.offset_m[settled])) < 0.01


def _sign_changes(e: np.ndarray, floor_m: float = 1e-3) -> int:
    s = np.sign(e[np.abs(e) > floor_m])
    return int(np.sum(s[1:] != s[:-1]))


def test_g_sweep_goes_from_sluggish_to_hunting_as_its_description_says() -> None:
    """Section 7.2.3: oscillatory for g > 1.5; the per-g outcomes the files state."""
    runs = {}
    for path in sorted((SCEN / "g_sweep").glob("*.toml")):
        r = run_scenario(load_scenario(path), record=False, figures=False)
        runs[r.scenario.controller.params["g"]] = r
    assert sorted(runs) == [0.3, 0.6, 1.0, 1.5, 2.0]
    limit = runs[2.0].scenario.vehicle.max_steer_rad
    assert limit == pytest.approx(math.radians(45.0), abs=1e-3)  # the "45 deg" the files state

    def late(g: float) -> float:  # what is left after 6 s
        r = runs[g]
        return float(np.max(np.abs(r.offset_m[r.time_s > 6.0])))

    def peak_steer(g: float) -> float:
        return float(np.max(np.abs(runs[g].signal("front_steer_rad"))))

    settle = {g: _last_outside_band(r.time_s, r.offset_m, SETTLE_BAND_M) for g, r in runs.items()}
    # 0.3: sluggish, a deep undershoot and the slowest to settle of the non-hunting gains
    assert np.min(runs[0.3].offset_m) < -0.05 and settle[0.3] > 10.0
    # 0.6 and 1.0: settle in a few seconds without oscillating (at most one swing past zero)
    assert settle[0.6] < 3.0 and settle[1.0] < 1.5
    assert late(0.6) < 5e-3 and late(1.0) < 5e-3
    assert 0.9 * limit < peak_steer(1.0) < limit and peak_steer(0.6) < 0.6 * limit
    # 1.5: oscillates (many swings) but decays; 2.0: a sustained limit cycle at the steer limit
    assert _sign_changes(runs[1.5].offset_m) >= 6 and late(1.5) < 0.01
    assert _sign_changes(runs[2.0].offset_m) >= 10 and late(2.0) > 0.05
    assert peak_steer(2.0) > 0.99 * limit and math.isinf(settle[2.0])


def test_fig7_7_pair_matches_its_descriptions() -> None:
    nl = run_scenario(load_scenario(SCEN / "fig7_7_nonlinear.toml"), record=False, figures=False)
    prop = run_scenario(
        load_scenario(SCEN / "fig7_7_proportional.toml"), record=False, figures=False
    )
    g, k_1, k_2 = (nl.scenario.controller.params[k] for k in ("g", "k_1", "k_2"))
    assert (g, k_1, k_2) == (0.6, 1.0, 1.0)  # the thesis's settings for its figures
    # the proportional file is (7.15) without a*Omega: gains g K_2 on e_d and g K_1 on e_theta
    pp = prop.scenario.controller.params
    assert (pp["k_offset_rad_per_m"], pp["k_heading"]) == (g * k_2, g * k_1)
    # at t = 0 (Omega = 0) both laws command -g (K_1 e_theta + K_2 e_d)
    first = -g * (k_1 * math.pi / 8.0 + k_2 * 0.2)
    for r in (nl, prop):
        assert r.front_steer_cmd_rad[1] == pytest.approx(first, abs=1e-6)
    settle = [_last_outside_band(r.time_s, r.offset_m, SETTLE_BAND_M) for r in (nl, prop)]
    # section 7.2.3's finding, as the files state it: settles sooner and overshoots less
    assert settle[0] < 0.6 * settle[1] < 6.0
    over = [float(np.max(-r.offset_m)) for r in (nl, prop)]  # past zero, from e_d(0) > 0
    assert 0.0 < over[0] < 0.5 * over[1]


def test_k_ratio_set_equal_gains_do_best_as_section_7_2_3_says() -> None:
    """Section 7.2.3: "for equal values of K_1 and K_2 better performance is obtained".
    The set changes only the ratio K_1/K_2 (1/2, 1, 2) at K_1 K_2 = 1 and g = 0.6, on the
    figure 7.7 case; the equal gains settle first and integrate the least |e_d|."""
    runs = {}
    for path in sorted((SCEN / "k_ratio").glob("*.toml")):
        r = run_scenario(load_scenario(path), record=False, figures=False)
        p = r.scenario.controller.params
        assert p["g"] == 0.6 and p["k_1"] * p["k_2"] == pytest.approx(1.0, rel=1e-6)
        assert r.scenario.plant == "nonlinear3" and r.status == "completed"
        runs[round(p["k_1"] / p["k_2"], 6)] = r
    assert sorted(runs) == [0.5, 1.0, 2.0]
    g = 0.6
    for r in runs.values():  # at t = 0 (Omega = 0) the law is -g (K_1 e_theta + K_2 e_d)
        p = r.scenario.controller.params
        first = -g * (p["k_1"] * math.pi / 8.0 + p["k_2"] * 0.2)
        assert r.front_steer_cmd_rad[1] == pytest.approx(first, abs=1e-6)

    settle = {k: _last_outside_band(r.time_s, r.offset_m, SETTLE_BAND_M) for k, r in runs.items()}
    iae = {k: float(np.trapezoid(np.abs(r.offset_m), r.time_s)) for k, r in runs.items()}
    over = {k: float(np.max(-r.offset_m)) for k, r in runs.items()}  # past zero from 0.2 m
    others = (0.5, 2.0)
    assert all(settle[1.0] < 0.75 * settle[k] for k in others)
    assert all(iae[1.0] < 0.95 * iae[k] for k in others)
    # weighting the offset overshoots out of the 2 cm band; weighting the heading creeps in
    # from one side; equal gains swing past zero but stay inside the band
    assert over[0.5] > 2.0 * SETTLE_BAND_M
    assert over[2.0] < 1e-3
    assert 0.0 < over[1.0] < SETTLE_BAND_M


def _least_damping(a: np.ndarray) -> float:
    ev = np.linalg.eigvals(a)
    return float(np.min(-ev.real / np.abs(ev)))


def test_steer_lag_pair_lag_aware_design_is_better_damped_on_mujoco() -> None:
    """Section 7.5's point on the shipped pair: with a 0.3 s steering lag the lag-aware LQR is
    better damped and tracks the lane change closer than the lag-blind one. The damping comes
    from python-control here: both gains for the same weights, each closed around the
    lag-augmented error model built in this test (delta' = (delta_cmd - delta) / tau)."""
    import control

    from concic.dynamics.tracking import tracking_model

    runs = {}
    for name in ("lqr", "lqr_lag"):
        r = _run(f"steer_lag/{name}.toml", "simulation.duration_s=10.0")
        assert r.scenario.plant == "mujoco" and r.status == "completed"
        runs[name] = r
    v = runs["lqr"].scenario.vehicle
    tau, speed = v.steer_lag_s, runs["lqr"].scenario.speed.speed_mps
    assert tau == pytest.approx(0.3) and runs["lqr_lag"].scenario.vehicle.steer_lag_s == tau
    p = runs["lqr"].scenario.controller.params
    assert p == runs["lqr_lag"].scenario.controller.params
    q = np.diag([p["q_offset"], 0.0, 0.0, p["q_heading"]])
    r_w = np.array([[p["r_steer"]]])

    m = tracking_model(v, speed)  # the ideal-actuator model the lag-blind design uses
    a5 = np.zeros((5, 5))
    a5[:4, :4], a5[:4, 4:], a5[4, 4] = m.a, m.b, -1.0 / tau
    b5 = np.zeros((5, 1))
    b5[4, 0] = 1.0 / tau
    k_blind, *_ = control.lqr(m.a, m.b, q, r_w)
    q5 = np.zeros((5, 5))
    q5[:4, :4] = q
    k_aware, *_ = control.lqr(a5, b5, q5, r_w)
    zeta_blind = _least_damping(a5 - b5 @ np.hstack([k_blind, [[0.0]]]))
    zeta_aware = _least_damping(a5 - b5 @ k_aware)
    assert zeta_blind == pytest.approx(0.56, abs=0.01)  # the numbers the files state
    assert zeta_aware == pytest.approx(0.93, abs=0.01)

    blind, aware = (runs[n].offset_m for n in ("lqr", "lqr_lag"))
    t = runs["lqr"].time_s
    assert np.max(np.abs(blind)) > 5.0 * np.max(np.abs(aware))
    assert runs["lqr"].summary["rms_offset_m"] > 5.0 * runs["lqr_lag"].summary["rms_offset_m"]
    # the lag-blind loop rings past the 2 cm band three times (left, right, left of the path);
    # the lag-aware one never leaves it
    swings = np.sign(blind[np.abs(blind) > SETTLE_BAND_M])
    assert int(np.sum(swings[1:] != swings[:-1])) == 2 and np.max(np.abs(aware)) < SETTLE_BAND_M
    assert np.all(np.abs(blind[t < 3.0]) < 1e-3)  # both start on the path (3 m lead-in)
    effort = [runs[n].summary["integral_steer_sq_rad2s"] for n in ("lqr", "lqr_lag")]
    assert effort[1] < 0.8 * effort[0]


def _summary(**over) -> dict:
    base = {
        "scenario": "x",
        "controller": "lqr",
        "plant": "kinematic",
        "vehicle": "concic3",
        "status": "completed",
        "reason": "ran the scenario's full duration",
        "rms_offset_m": 0.01,
        "max_abs_offset_m": 0.02,
        "settling_time_2cm_s": None,
        "overshoot_m": 0.005,
        "rms_heading_error_rad": 0.01,
        "max_abs_heading_error_rad": 0.02,
        "integral_steer_sq_rad2s": 0.1,
        "max_abs_lateral_accel_mps2": 0.3,
        "path_completion": 0.5,
        "end_time_s": 10.0,
        "wall_time_s": 1.0,
        "real_time_factor": 10.0,
    }
    return base | over


def test_run_summary_text_says_na_and_laps_where_never_and_percent_were_wrong() -> None:
    """A run starting on the path (the pulse, lane change, figure-eight files) has no
    overshoot: it printed "overshoot never"; a closed path lapped printed "110.2 % of the path"."""
    from concic.cli.commands.run import format_summary

    text = format_summary(_summary(overshoot_m=None, path_completion=1.1022))
    assert "settling to 2 cm never" in text  # None there does mean it never settled
    assert "overshoot n/a" in text and "overshoot never" not in text
    assert "1.10 laps of the closed path" in text and "%" not in text
    assert "50.0 % of the path" in format_summary(_summary())
    assert "overshoot 5 mm" in format_summary(_summary())


def test_run_refuses_an_out_root_under_a_file_in_one_line(tmp_path: Path, capsys) -> None:
    from concic.cli import main

    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    scen = str(SCEN / "fig7_7_nonlinear.toml")
    argv = ["run", scen, "--set", "simulation.duration_s=0.2", "--no-figures"]
    assert main([*argv, "--out", str(blocker / "runs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and str(blocker) in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing written
    assert blocker.read_text() == "not a folder"


@pytest.mark.parametrize("content", [b"", b"garbage, not a recording\n"])
def test_replay_refuses_an_unreadable_rrd_in_one_line(tmp_path: Path, capsys, content) -> None:
    from concic.cli import main

    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(content)
    for extra in ([], ["--summary"], ["--table", str(tmp_path / "out.csv")]):
        assert main(["replay", str(tmp_path), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(rrd) in err[0] and "not a readable" in err[0]
    assert not (tmp_path / "out.csv").exists()
