"""Chapter 6 sensitivity: derivatives, forward sensitivities, thesis findings, CLI contract."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import scipy.linalg

from concic.analysis.sensitivity import (
    PARAMETER_NAMES,
    PARAMETERS,
    VECTORS,
    matrix_derivatives,
    nominal_parameters,
    run_study,
    sixth_order_matrices,
)
from concic.cli import main
from concic.dynamics.linear import linear6, steady_yaw_rate_gain, steer_map
from concic.vehicles import PRESETS

ROLL_PARAMETERS = ("M_s", "I_x", "K_phi", "D_phi", "h")


def perturbed(v, speed, name, factor):
    """(vehicle, speed) with parameter ``name`` multiplied by ``factor``."""
    field = PARAMETERS[name]
    if field is None:
        return v, speed * factor
    return v.replace(**{field: getattr(v, field) * factor}), speed


def step_response(v, speed, mode, step_rad, time_s):
    """The foundation's linear6 step response, exact on a uniform grid (matrix exponential)."""
    a_mat, b_mat = linear6(v, speed)
    u = step_rad * steer_map(mode)[:, 0]
    n = a_mat.shape[0]
    big = np.zeros((n + 1, n + 1))
    big[:n, :n] = a_mat
    big[:n, n] = b_mat @ u
    phi = scipy.linalg.expm(big * (time_s[1] - time_s[0]))
    z = np.zeros(n + 1)
    z[n] = 1.0
    out = np.empty((len(time_s), n))
    for k in range(len(time_s)):
        out[k] = z[:n]
        z = phi @ z
    return out


@pytest.mark.parametrize("name,speed", [("concic3", 1.0), ("car_us", 20.0), ("tricycle", 1.5)])
def test_matrices_are_the_foundations_linear6(name, speed):
    v = PRESETS[name]
    a_mat, b_mat = sixth_order_matrices(nominal_parameters(v, speed), v.steer_lag_s)
    a_ref, b_ref = linear6(v, speed)
    scale = np.abs(a_ref).max()
    assert np.allclose(a_mat, a_ref, rtol=1e-12, atol=1e-12 * scale)
    assert np.allclose(b_mat, b_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name,speed", [("concic3", 1.0), ("car_os", 25.0)])
def test_matrix_derivatives_match_central_differences_of_linear6(name, speed):
    v = PRESETS[name]
    d_a, d_b = matrix_derivatives(nominal_parameters(v, speed), v.steer_lag_s)
    rel = 1e-5
    for j, pname in enumerate(PARAMETER_NAMES):
        hi = linear6(*perturbed(v, speed, pname, 1 + rel))
        lo = linear6(*perturbed(v, speed, pname, 1 - rel))
        alpha = nominal_parameters(v, speed)[j]
        fd_a = (hi[0] - lo[0]) / (2 * rel * alpha)
        fd_b = (hi[1] - lo[1]) / (2 * rel * alpha)
        tol = 1e-6 * max(np.abs(fd_a).max(), 1e-12)
        assert np.abs(d_a[j] - fd_a).max() <= tol, pname
        assert np.allclose(d_b[j], fd_b, atol=1e-9)  # B holds only 1/tau: no parameter


def test_chain_rule_entries_closed_form():
    """Entries where one coefficient of (6.28) depends on several parameters, by hand."""
    v = PRESETS["concic3"]
    speed = 1.3
    alpha = nominal_parameters(v, speed)
    d_a, _ = matrix_derivatives(alpha, v.steer_lag_s)
    m, m_s, i_x, i_z = v.mass_kg, v.sprung_mass_kg, v.roll_inertia_kgm2, v.yaw_inertia_kgm2
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    a, b, h = v.cg_to_front_m, v.cg_to_rear_m, v.roll_arm_m
    big_i = i_x * m - (m_s * h) ** 2  # (6.29)
    j = PARAMETER_NAMES.index
    # A[0,0] = -I_x (C_f + C_r) / (V I): h reaches it only through I.
    want = -i_x * (c_f + c_r) / speed * (2 * m_s**2 * h) / big_i**2
    assert d_a[j("h"), 0, 0] == pytest.approx(want, rel=1e-12)
    # A[1,1] = -(a^2 C_f + b^2 C_r) / (I_z V)
    assert d_a[j("a"), 1, 1] == pytest.approx(-2 * a * c_f / (i_z * speed), rel=1e-12)
    # A[1,0] = (b C_r - a C_f) / (I_z V): d/dV
    assert d_a[j("V"), 1, 0] == pytest.approx(-(b * c_r - a * c_f) / (i_z * speed**2), rel=1e-12)
    # A[2,1] = (M (-M_s h V) - M_s h ((b C_r - a C_f)/V - M V)) / I: M enters twice and via I.
    num = m * (-m_s * h * speed) - m_s * h * ((b * c_r - a * c_f) / speed - m * speed)
    d_num = -m_s * h * speed + m_s * h * speed
    want = d_num / big_i - num * i_x / big_i**2
    assert d_a[j("M"), 2, 1] == pytest.approx(want, rel=1e-10, abs=1e-15)


@pytest.mark.parametrize("name,speed,mode", [("concic3", 1.0, None), ("car_us", 20.0, None)])
def test_sensitivities_match_central_differences_of_the_simulation(name, speed, mode):
    v = PRESETS[name]
    study = run_study(v, speed, horizon_s=2.0, step_deg=10.0, steer_mode=mode, n_samples=201)
    t = study.time_s
    x0 = step_response(v, speed, study.steer_mode, study.step_rad, t)
    assert np.abs(study.nominal - x0).max() <= 1e-8 * np.abs(x0).max()
    rel = 1e-4
    size = np.maximum(np.abs(x0).max(axis=0), 1e-4 * np.abs(x0).max())  # rear lag may be 0
    for j, pname in enumerate(PARAMETER_NAMES):
        hi = step_response(
            *perturbed(v, speed, pname, 1 + rel), study.steer_mode, study.step_rad, t
        )
        lo = step_response(
            *perturbed(v, speed, pname, 1 - rel), study.steer_mode, study.step_rad, t
        )
        mu_fd = (hi - lo) / (2 * rel)  # dx / d ln(alpha_j)
        mu = study.sensitivity[j] * study.alpha[j]
        for i in range(6):
            ref = np.abs(mu_fd[:, i]).max()
            err = np.abs(mu[:, i] - mu_fd[:, i]).max()
            if ref > 1e-6 * size[i]:
                assert err <= 1e-4 * ref, (pname, i, err / ref)
            else:  # a state the parameter does not reach (the steering lag states)
                assert np.abs(mu[:, i]).max() <= 1e-6 * size[i], (pname, i)


def test_long_horizon_yaw_rate_sensitivity_is_that_of_the_steady_turn():
    """After the transient, dOmega/d alpha is the derivative of (V/L)/(1 + A_s V^2) delta."""
    v, speed = PRESETS["car_us"], 20.0
    study = run_study(v, speed, horizon_s=8.0, step_deg=2.0, n_samples=401)
    rel = 1e-5
    for j, pname in enumerate(PARAMETER_NAMES):
        gains = [steady_yaw_rate_gain(*perturbed(v, speed, pname, f)) for f in (1 + rel, 1 - rel)]
        want = (gains[0] - gains[1]) / (2 * rel * study.alpha[j]) * study.step_rad
        got = study.sensitivity[j, -1, 1]
        scale = steady_yaw_rate_gain(v, speed) * study.step_rad / study.alpha[j]
        assert got == pytest.approx(want, abs=1e-6 * scale), pname
    # the steady turn knows no inertia and no roll: those sensitivities die out
    for pname in ("I_z", "I_x", "D_phi", "K_phi", "M_s", "h"):
        j = PARAMETER_NAMES.index(pname)
        assert abs(study.delta_x[j, -1, 1]) < 1e-6 * abs(study.nominal[-1, 1]), pname


def test_scaling_all_masses_and_forces_together_changes_nothing():
    """Every term of (6.17)-(6.19) is linear in [M, M_s, I_x, I_z, C_f, C_r, K_phi, D_phi]
    (M_s g h with M_s), so scaling them all by one factor leaves the motion unchanged:
    sum_j alpha_j lambda_j = 0 over alpha_1 and alpha_2 (Euler), hence Delta x^(1) = -Delta x^(2)
    and equal L2 measures. M_s and h enter only as the product M_s h: equal log-sensitivities.
    """
    study = run_study(PRESETS["car_os"], 25.0, n_samples=201)
    mu = study.sensitivity * study.alpha[:, None, None]
    size = np.abs(study.nominal).max(axis=0) + 1e-300
    members = [PARAMETER_NAMES.index(p) for p in VECTORS["alpha_1"] + VECTORS["alpha_2"]]
    total = mu[members].sum(axis=0)
    assert np.all(np.abs(total).max(axis=0) <= 1e-7 * size)
    assert np.abs(mu[members]).max() > 1e-2 * size.max()  # the terms themselves are not small
    assert np.allclose(study.l2_measure("alpha_1"), study.l2_measure("alpha_2"), rtol=1e-5)
    m_s, h = PARAMETER_NAMES.index("M_s"), PARAMETER_NAMES.index("h")
    assert np.all(np.abs(mu[m_s] - mu[h]).max(axis=0) <= 1e-7 * size)


def test_concic3_roll_parameters_barely_move_lateral_and_yaw_motion():
    """Thesis 6.5-6.6: with CONCIC III's small roll number the roll parameters leave V_w
    and Omega almost unchanged, while the geometric-kinematic parameters V, a, b dominate."""
    study = run_study(PRESETS["concic3"])  # 1 m/s, +20 %, 10 deg counter-phase steps, 2 s
    eff = study.relative_effect()
    j = {p: PARAMETER_NAMES.index(p) for p in PARAMETER_NAMES}
    ranking = study.ranking()
    for state, col in (("lateral_speed_mps", 0), ("yaw_rate_radps", 1)):
        roll = max(eff[j[p], col] for p in ROLL_PARAMETERS)
        dominant = min(eff[j[p], col] for p in ("V", "a", "b"))
        assert roll < 0.1 * dominant, state
        assert set(ranking[state][:3]) == {"V", "a", "b"}, ranking[state]
    # Omega: a roll parameter's change is below 0.1 % of the yaw rate itself
    assert max(eff[j[p], 1] for p in ROLL_PARAMETERS) < 1e-3
    # ...yet they do shape the roll transient (figs 6.4, 6.5, 6.10, 6.11, 6.15)
    assert min(eff[j[p], 2] for p in ROLL_PARAMETERS) > 0.05
    # forward speed increases the yaw rate (fig 6.16), a longer wheelbase lowers it (6.13-6.14)
    assert study.delta_x[j["V"], -1, 1] > 0.1 * study.nominal[-1, 1] > 0
    assert study.delta_x[j["a"], -1, 1] < 0 and study.delta_x[j["b"], -1, 1] < 0


def run_json(capsys, *argv) -> dict:
    assert main(["sensitivity", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_json_and_files(capsys, tmp_path):
    data = run_json(
        capsys, "--vehicle", "concic3", "--speed", "1.5", "--perturb", "0.1", "--out", str(tmp_path)
    )
    assert data["vehicle"] == "concic3" and data["speed_mps"] == 1.5 and data["perturb"] == 0.1
    assert set(data["parameters"]) == set(PARAMETER_NAMES)
    assert data["parameters"]["M"]["delta"] == pytest.approx(15.0)
    assert set(data["l2_measures"]) >= set(VECTORS)
    assert set(data["ranking"]) == {"lateral_speed_mps", "yaw_rate_radps", "roll_rate_radps"}
    names = {p.rsplit("/", 1)[-1] for p in data["written"]}
    assert {"sensitivity_trajectories.csv", "l2_measures.csv", "l2_alpha_3.png"} <= names
    assert {f"param_{p}.png" for p in PARAMETER_NAMES} <= names
    # the trajectory table holds the nominal response and the per-parameter Delta x
    rows = np.genfromtxt(tmp_path / "sensitivity_trajectories.csv", delimiter=",", names=True)
    assert rows["time_s"][-1] == pytest.approx(2.0)
    dx_final = data["parameters"]["V"]["delta_x_final"]["yaw_rate_radps"]
    assert rows["dx_V_yaw_rate_radps"][-1] == pytest.approx(dx_final, rel=1e-12)


def test_cli_text_report(capsys):
    assert main(["sensitivity", "--vehicle", "tricycle", "--horizon", "1"]) == 0
    out = capsys.readouterr().out
    assert "front steer step" in out and "Ranking" in out and "alpha_3" in out


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--vehicle", "nope"], "unknown preset"),
        (["--vehicle", "concic3", "--speed", "0"], "--speed"),
        (["--vehicle", "concic3", "--speed", "-2"], "--speed"),
        (["--vehicle", "concic3", "--speed", "fast"], "--speed"),
        (["--vehicle", "concic3", "--perturb", "1.5"], "--perturb"),
        (["--vehicle", "concic3", "--perturb", "nan"], "--perturb"),
        (["--vehicle", "concic3", "--horizon", "0"], "--horizon"),
        (["--vehicle", "concic3", "--horizon", "1e9"], "--horizon"),
        (["--vehicle", "concic3", "--step-deg", "x"], "--step-deg"),
        (["--vehicle", "concic3", "--step-deg", "60"], "--step-deg"),
        (["--vehicle", "car_us", "--steer-mode", "rear"], "--steer-mode"),
        (["--vehicle", "diffdrive"], "layout"),
        (["--vehicle", "concic3", "--parameters", "a"], "--parameters"),
        (["--vehicle", "concic3", "--set", "seed=1"], "--set"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, needle):
    assert main(["sensitivity", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err


def test_zero_steering_lag_is_refused(capsys, tmp_path):
    f = tmp_path / "nolag.toml"
    f.write_text('name = "nolag"\nbase = "concic3"\nsteer_lag_s = 0.0\n')
    assert main(["sensitivity", "--vehicle", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "steer_lag_s" in err and "\n" not in err


def test_first_order_change_tracks_a_real_small_perturbation():
    """Delta x = lambda Delta alpha (6.34) is the first-order term: at +1 % its error against
    re-simulating the perturbed model is second order, about 1 % of the change itself."""
    v, speed = PRESETS["concic3"], 1.0
    study = run_study(v, speed, perturb=0.01, n_samples=201)
    t = study.time_s
    x0 = step_response(v, speed, study.steer_mode, study.step_rad, t)
    for pname in ("V", "b", "C_f"):
        j = PARAMETER_NAMES.index(pname)
        x1 = step_response(*perturbed(v, speed, pname, 1.01), study.steer_mode, study.step_rad, t)
        real = x1 - x0
        err = np.abs(study.delta_x[j] - real).max(axis=0)
        size = np.abs(real).max(axis=0)
        keep = size > 1e-9
        assert np.all(err[keep] <= 0.05 * size[keep]), pname
        assert math.isfinite(err.sum())


# --- beyond the thesis: closed-loop tracking sensitivity ----------------------------------

K_OFFSET, K_HEADING = 0.6, 0.6  # the proportional controller's gains, set in the scenario


def write_scenario(tmp_path, plant, path_toml, duration_s=4.0, offset_m=0.1, extra=""):
    f = tmp_path / f"{plant}.toml"
    f.write_text(
        f"""name = "sens_{plant}"
plant = "{plant}"
seed = 3
[vehicle]
preset = "concic3"
[path]
{path_toml}
[speed]
speed_mps = 1.0
[initial]
offset_m = {offset_m}
[controller]
name = "proportional"
[controller.params]
k_offset_rad_per_m = {K_OFFSET}
k_heading = {K_HEADING}
[simulation]
duration_s = {duration_s}
physics_dt_s = 0.005
control_dt_s = 0.02
{extra}
"""
    )
    return f


LANE_CHANGE = 'shape = "lane_change"\nwidth_m = 0.4\nchange_length_m = 2.5\nlead_in_m = 0.5\n'
STRAIGHT = 'shape = "line"\nlength_m = 20.0\n'


def test_closed_loop_parameters_the_plant_model_lacks_change_nothing(tmp_path):
    """nonlinear2 has no roll degree of freedom: the roll parameters cannot move its
    tracking; mass, yaw inertia, tyres, geometry and the steering lag do."""
    from concic.analysis.sensitivity import run_closed_loop_study

    sc = write_scenario(tmp_path, "nonlinear2", LANE_CHANGE, duration_s=3.0)
    study = run_closed_loop_study(sc, perturb=0.2)
    assert study.nominal.completed
    for metric in ("rms_offset_m", "max_abs_offset_m"):
        rel = study.relative_change(metric)
        j = {p: i for i, p in enumerate(study.parameters)}
        for p in ROLL_PARAMETERS:
            assert np.all(rel[j[p]] == 0.0), (p, metric, rel[j[p]])
        for p in ("M", "I_z", "C_f", "a", "b", "tau"):
            assert np.all(np.abs(rel[j[p]]) > 1e-4), (p, metric, rel[j[p]])
        assert set(study.ranking()[metric][-len(ROLL_PARAMETERS) :]) == set(ROLL_PARAMETERS)


def test_kinematic_plant_tracking_knows_only_geometry_and_lag(tmp_path):
    """A no-slip plant has no inertia or tyre in its motion (the speed loop's force scales
    with M and cancels): only a, b and tau reach the offset."""
    from concic.analysis.sensitivity import run_closed_loop_study

    sc = write_scenario(tmp_path, "kinematic", LANE_CHANGE, duration_s=3.0)
    study = run_closed_loop_study(sc, perturb=0.2)
    rel = study.relative_change("rms_offset_m")
    j = {p: i for i, p in enumerate(study.parameters)}
    for p in ("M", "I_z", "C_f", "C_r", *ROLL_PARAMETERS):
        assert np.all(np.abs(rel[j[p]]) < 1e-9), (p, rel[j[p]])
    for p in ("a", "b", "tau"):
        assert np.all(np.abs(rel[j[p]]) > 1e-3), (p, rel[j[p]])
    assert set(study.ranking()["rms_offset_m"][:3]) == {"a", "b", "tau"}


def linear_kinematic_offsets(v, speed, dt, n_sub, n_ctrl, e0):
    """Offset at physics rate of the linearised no-slip loop, computed independently:
    e_d' = V e_th + V (b/L) delta, e_th' = (V/L) delta, delta' = (delta_cmd - delta)/tau,
    delta_cmd = -(k_d e_d + k_th e_th) sampled every n_sub steps and held (front steer,
    CG reference point: V_w = V b tan(delta)/L, Omega = V tan(delta)/L)."""
    L, b, tau = v.wheelbase_m, v.cg_to_rear_m, v.steer_lag_s
    a_c = np.array([[0, speed, speed * b / L], [0, 0, speed / L], [0, 0, -1 / tau]])
    b_c = np.array([0.0, 0.0, 1 / tau])
    big = np.zeros((4, 4))
    big[:3, :3], big[:3, 3] = a_c, b_c
    phi = scipy.linalg.expm(big * dt)
    s = np.array([e0, 0.0, 0.0])
    out = [s[0]]
    for _ in range(n_ctrl):
        cmd = -(K_OFFSET * s[0] + K_HEADING * s[1])
        for _ in range(n_sub):
            s = phi[:3, :3] @ s + phi[:3, 3] * cmd
            out.append(s[0])
    return np.array(out)


def test_closed_loop_changes_match_the_linearised_kinematic_loop(tmp_path):
    """The +/-20 % changes of the RMS offset for a, b and the lag agree with the same changes
    of an independent linear discrete-time model of the loop (small offset: tan, sin linear)."""
    from concic.analysis.sensitivity import run_closed_loop_study

    e0, duration = 0.02, 6.0
    sc = write_scenario(tmp_path, "kinematic", STRAIGHT, duration_s=duration, offset_m=e0)
    study = run_closed_loop_study(sc, perturb=0.2, parameters=("a", "b", "tau"))
    v = study.scenario.vehicle
    n_ctrl, n_sub = round(duration / 0.02), 4

    def metrics(vehicle):
        e = linear_kinematic_offsets(vehicle, 1.0, 0.005, n_sub, n_ctrl, e0)
        return np.array([np.sqrt(np.mean(e**2)), np.abs(e).max()])

    nominal = metrics(v)
    got_nominal = np.array(study.nominal.metrics)
    assert got_nominal == pytest.approx(nominal, rel=1e-4)
    for j, p in enumerate(study.parameters):
        field = {"a": "cg_to_front_m", "b": "cg_to_rear_m", "tau": "steer_lag_s"}[p]
        for s, factor in enumerate((1.2, 0.8)):
            want = metrics(v.replace(**{field: getattr(v, field) * factor})) / nominal - 1
            got = study.relative_change("rms_offset_m")[j, s]
            assert got == pytest.approx(want[0], abs=0.01 * abs(want[0]) + 2e-5), (p, factor)
    # the run starts at its largest offset and the loop is well damped: max |e| = e(0), so
    # that metric ranks nothing (issue 10: its ranking was the initial offset's)
    assert study.nominal.metrics[1] == pytest.approx(e0, rel=1e-9)
    assert study.ranking()["max_abs_offset_m"] == []
    assert "initial offset" in study.unranked()["max_abs_offset_m"]


def test_cli_scenario_json_and_files(tmp_path, capsys):
    sc = write_scenario(tmp_path, "kinematic", LANE_CHANGE, duration_s=2.0)
    out = tmp_path / "out"
    argv = ["sensitivity", "--scenario", str(sc), "--perturb", "0.1", "--out", str(out)]
    assert main([*argv, "--set", "simulation.duration_s=1.5", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["scenario"] == "sens_kinematic" and data["plant"] == "kinematic"
    assert data["perturb"] == 0.1 and data["nominal"]["status"] == "completed"
    assert data["parameters"]["tau"]["plus"]["factor"] == pytest.approx(1.1)
    assert set(data["ranking"]) == {"rms_offset_m", "max_abs_offset_m"}
    assert {p.rsplit("/", 1)[-1] for p in data["written"]} == {
        "closed_loop_sensitivity.csv",
        "closed_loop_sensitivity.png",
    }
    rows = list(csv.reader((out / "closed_loop_sensitivity.csv").open()))
    assert len(rows) == 1 + 1 + 2 * len(data["parameters"])
    # the --set override reached the runs: 1.5 s at 1 m/s from x = 0
    assert data["nominal"]["end_time_s"] == pytest.approx(1.5)


def test_cli_scenario_text_report(tmp_path, capsys):
    sc = write_scenario(tmp_path, "kinematic", LANE_CHANGE, duration_s=1.0)
    assert main(["sensitivity", "--scenario", str(sc), "--parameters", "tau, b"]) == 0
    out = capsys.readouterr().out
    assert "Ranking" in out and "rms_offset_m" in out
    rows = [line.split()[0] for line in out.splitlines() if line.startswith("  ")]
    assert "tau" in rows and "b" in rows and "M" not in rows and "a" not in rows


@pytest.mark.parametrize(
    "extra_argv,needle",
    [
        (["--speed", "1"], "--speed"),
        (["--horizon", "1"], "--horizon"),
        (["--perturb", "1"], "--perturb"),
        (["--perturb", "-0.1"], "--perturb"),
        (["--set", "simulation.duration_s=-1"], "duration_s"),
        (["--parameters", "a,wheel"], "--parameters"),
        (["--parameters", "a,a"], "--parameters"),
        (["--parameters", ""], "--parameters"),
    ],
)
def test_cli_scenario_bad_input(tmp_path, capsys, extra_argv, needle):
    sc = write_scenario(tmp_path, "kinematic", LANE_CHANGE, duration_s=1.0)
    assert main(["sensitivity", "--scenario", str(sc), *extra_argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err


def test_cli_scenario_missing_file_and_both_sources(tmp_path, capsys):
    assert main(["sensitivity", "--scenario", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no such scenario file" in err and "\n" not in err
    with pytest.raises(SystemExit) as exc:  # argparse: the two sources exclude each other
        main(["sensitivity", "--scenario", "x.toml", "--vehicle", "concic3"])
    assert exc.value.code == 2


def test_nominal_run_that_leaves_the_path_is_a_simulation_error(tmp_path, capsys):
    from concic.run.runner import run_scenario
    from concic.run.scenario import load_scenario

    # the lane change pulls the offset out as the path turns away; a bound at half the
    # largest |offset| of the unbounded run is crossed on the way (a start beyond the bound
    # is refused before anything runs)
    free = run_scenario(
        load_scenario(write_scenario(tmp_path, "kinematic", LANE_CHANGE, 2.0, offset_m=0.0))
    )
    bound = 0.5 * float(abs(free.offset_m).max())
    sc = write_scenario(
        tmp_path, "kinematic", LANE_CHANGE, 2.0, offset_m=0.0, extra=f"max_offset_m = {bound}"
    )
    assert main(["sensitivity", "--scenario", str(sc)]) == 3
    err = capsys.readouterr().err.strip()
    assert "nominal run" in err and "left_path" in err and "\n" not in err


def test_closed_loop_runs_that_fail_or_are_refused(tmp_path):
    """A perturbed run that leaves the path ranks first (infinitely fragile); a perturbed
    vehicle that breaks the parameter rules (M below M_s) is reported, not run."""
    from concic.analysis.sensitivity import run_closed_loop_study

    # The limit is set from a first study without one: halfway between the largest
    # max |offset| of the runs that must complete and that of a x 1.25, so no snapshot
    # number decides which run leaves the path.
    names = ("M", "b", "a", "tau")
    free = run_closed_loop_study(
        write_scenario(tmp_path, "kinematic", LANE_CHANGE, duration_s=3.0, offset_m=0.0),
        perturb=0.25,
        parameters=names,
    )
    a_plus = free.plus[names.index("a")]
    others = [r for r in (free.nominal, *free.plus, *free.minus) if r.completed and r is not a_plus]
    widest_other = max(r.metrics[1] for r in others)
    assert a_plus.metrics[1] > 1.05 * widest_other  # a wide enough gap to put the limit in
    limit = 0.5 * (a_plus.metrics[1] + widest_other)
    sc = write_scenario(
        tmp_path,
        "kinematic",
        LANE_CHANGE,
        duration_s=3.0,
        offset_m=0.0,
        extra=f"max_offset_m = {limit!r}",
    )
    study = run_closed_loop_study(sc, perturb=0.25, parameters=names)
    plus = dict(zip(study.parameters, study.plus, strict=True))
    minus = dict(zip(study.parameters, study.minus, strict=True))
    assert study.nominal.completed and study.nominal.metrics[1] < limit
    assert study.nominal.metrics == pytest.approx(free.nominal.metrics, rel=1e-12)
    assert plus["a"].status == "left_path"
    # issue 10: -25 % mass scales the sprung mass with it, so the case runs (it was refused
    # as M_s > M); the kinematic plant knows no mass, so nothing changes
    assert minus["M"].status == "completed"
    effect = dict(zip(study.parameters, study.effect("max_abs_offset_m"), strict=True))
    assert math.isinf(effect["a"]) and math.isfinite(effect["tau"])
    assert effect["M"] == pytest.approx(0.0, abs=1e-9)  # kinematic: no change on either side
    assert study.ranking()["max_abs_offset_m"][0] == "a"
    data = json.loads(json.dumps(study.to_dict(), allow_nan=False))
    assert data["parameters"]["M"]["minus"]["status"] == "completed"
    assert data["parameters"]["a"]["max_abs_offset_m"]["relative_change_plus"] is None


def test_resimulated_change_is_the_perturbed_linear6_response():
    v, speed = PRESETS["car_os"], 25.0
    study = run_study(v, speed, perturb=0.2, n_samples=101)
    t = study.time_s
    x0 = step_response(v, speed, study.steer_mode, study.step_rad, t)
    exact = study.resimulated_delta_x()
    for pname in ("V", "C_r", "h"):
        j = PARAMETER_NAMES.index(pname)
        x1 = step_response(*perturbed(v, speed, pname, 1.2), study.steer_mode, study.step_rad, t)
        assert np.allclose(exact[j], x1 - x0, rtol=0, atol=1e-9 * np.abs(x0).max()), pname


def test_zero_roll_arm():
    """h = 0 decouples roll from the lateral motion: M_s (only ever in M_s h) then has no
    effect, while h itself still has a first-order one (M_s h enters linearly)."""
    v = PRESETS["concic3"].replace(roll_arm_m=0.0)
    study = run_study(v, n_samples=201)
    assert np.all(np.isfinite(study.sensitivity))
    j_ms, j_h = PARAMETER_NAMES.index("M_s"), PARAMETER_NAMES.index("h")
    assert np.abs(study.sensitivity[j_ms]).max() == 0.0
    assert np.abs(study.sensitivity[j_h][:, 2]).max() > 0.0
    assert np.all(study.delta_x[j_h] == 0.0)  # +20 % of nothing
    t = study.time_s
    x0 = step_response(v, 1.0, study.steer_mode, study.step_rad, t)
    eps = 1e-6  # h >= 0: one-sided; the h^2 term in I makes its error O(eps)
    hi = step_response(v.replace(roll_arm_m=eps), 1.0, study.steer_mode, study.step_rad, t)
    fd = (hi - x0) / eps
    assert np.abs(study.sensitivity[j_h] - fd).max() <= 1e-4 * np.abs(fd).max()
    assert np.abs(x0 - study.nominal).max() <= 1e-8 * np.abs(x0).max()
