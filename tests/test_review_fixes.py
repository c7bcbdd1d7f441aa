"""Fixes from a user review of the runner, scenarios, figures and commands, each against a
closed form or an independent computation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from concic.run.runner import run_scenario
from concic.run.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_curvature_speed_ramps_from_the_initial_speed() -> None:
    """Starting at 0.3 m/s under a 2 m/s curvature-regulated reference, the reference starts
    from the initial speed (no step to 2 m/s) and follows a jerk-limited S-curve, so the
    vehicle neither passes max_speed_mps (+0.5 %) nor the acceleration bound (+2 %).

    The analytic plants' PI speed loop (both poles at -w, w = 4 1/s) has the tracking error
    E(s) = s^2 / (s + w)^2 R(s): the plain ramp's corner left the speed a / (e w) = 0.046 m/s
    past 2 m/s (2.3 %) and the acceleration e^-2 = 13.5 % past a. The S-curve's jerk j bounds
    them by j / w^2 and j / (e w). The loop's response to the reference is computed here
    with scipy (lsim of T(s)), independently of the plant, and the plant is checked against
    it; the same loop on the old corner ramp is shown to break the bounds the test asserts."""
    from scipy import signal

    from concic.controllers.speed import RateLimiter
    from concic.run.inputs import SPEED_REF_MAX_JERK_MPS3

    scenario = load_scenario(
        SCENARIOS / "spiral_speed_regulation.toml",
        ["initial.speed_mps=0.3", "simulation.duration_s=10"],
        plant="nonlinear3",
    )
    spec = scenario.speed
    a, w, j = spec.max_accel_mps2, 4.0, SPEED_REF_MAX_JERK_MPS3
    v_max = spec.max_speed_mps
    result = run_scenario(scenario, record=False, figures=False)
    ref, tc = result.speed_ref_mps, result.control_time_s
    dt = scenario.simulation.control_dt_s
    assert ref[0] == pytest.approx(0.3 + j * dt * dt)  # the first step of the S-curve
    rate = np.diff(ref) / dt
    assert np.max(rate) <= a * (1 + 1e-9)
    assert np.max(np.abs(np.diff(rate))) / dt <= j * (1 + 1e-6)
    assert np.max(ref) <= v_max + 1e-5
    assert ref[-1] == pytest.approx(v_max)  # it gets there (8 s of S-curve)
    v, t = result.signal("forward_speed_mps"), result.time_s
    accel = np.diff(v) / np.diff(t)
    assert np.max(v) <= 1.005 * v_max
    assert np.max(accel) <= 1.02 * a

    loop = signal.lti([2.0 * w, w * w], [1.0, 2.0 * w, w * w])

    def loop_speed(reference: np.ndarray) -> np.ndarray:
        # the loop settled at 0.3 m/s before t = 0: simulate the departure from it
        return 0.3 + signal.lsim(loop, reference - 0.3, tc)[1]

    # the reference is held over each control step
    expected = loop_speed(np.concatenate([[0.3], ref[:-1]]))
    on_ctl = np.interp(tc, t, v)
    assert np.max(np.abs(on_ctl - expected)) < 0.01  # curve and rolling resistance couple in
    assert np.max(expected) - v_max <= j / w**2 * 1.01

    # the plain ramp (no jerk bound) on the same loop breaks both bounds asserted above
    ramp = RateLimiter(a, spec.max_decel_mps2)
    ramp.reset(0.3)
    corner = np.array([ramp(v_max, dt) for _ in tc])
    old = loop_speed(np.concatenate([[0.3], corner[:-1]]))
    assert np.max(old) - v_max == pytest.approx(a / (math.e * w), rel=0.05)
    assert np.max(old) > 1.005 * v_max
    assert np.max(np.diff(old) / dt) > 1.02 * a


def diffdrive_circle(radius_m: float, speed_mps: float, duration_s: float):
    from concic.run.scenario import scenario_from_mapping

    return scenario_from_mapping(
        {
            "name": "diffdrive_circle",
            "plant": "kinematic",
            "vehicle": {"preset": "diffdrive"},
            "path": {"shape": "circle", "radius_m": radius_m, "direction": "left"},
            "speed": {"speed_mps": speed_mps},
            "controller": {"name": "diffdrive"},
            "simulation": {"duration_s": duration_s},
        },
        "test_review_fixes",
    )


def test_diffdrive_effort_is_the_wheel_speed_difference_not_a_zero_steer() -> None:
    """On a circle of radius R at V from on the path, Omega = V / R, so the commanded
    omega_R - omega_L = 2 d V / (R r) throughout and its integral of squares is that squared
    times the duration; the steering-angle effort is n/a (None), not 0."""
    from concic.cli.commands.run import format_summary

    radius, speed, duration = 2.0, 0.8, 5.0
    scenario = diffdrive_circle(radius, speed, duration)
    v = scenario.vehicle
    result = run_scenario(scenario, record=False, figures=False)
    s = result.summary
    assert s["integral_steer_sq_rad2s"] is None
    diff = 2.0 * v.half_track_m * speed / (radius * v.wheel_radius_m)
    assert s["integral_wheel_speed_diff_sq_rad2ps"] == pytest.approx(diff**2 * duration, rel=1e-3)
    text = format_summary(s)
    assert "int steer^2 n/a" in text and "(w_R - w_L)^2" in text

    steered = run_scenario(
        load_scenario(SCENARIOS / "circle.toml", ["simulation.duration_s=1"], plant="kinematic"),
        record=False,
        figures=False,
    )
    assert steered.summary["integral_wheel_speed_diff_sq_rad2ps"] is None
    assert steered.summary["integral_steer_sq_rad2s"] > 0.0


def test_overspeed_on_the_tightest_curve_is_refused(tmp_path: Path, capsys) -> None:
    """V^2 / R above mu g: a 0.45 m circle at 2 m/s needs 8.9 m/s^2, concic3's tyres give
    0.8 g = 7.85 m/s^2, so speeds up to sqrt(mu g R) = 1.879 m/s load and faster ones are
    refused naming speed.speed_mps and that maximum; the CLI exits 2 and writes nothing."""
    from concic.cli import main
    from concic.core.errors import InputError
    from concic.core.units import GRAVITY_MPS2

    circle = SCENARIOS / "circle.toml"
    radius = 0.45
    mu = load_scenario(circle).vehicle.tyre_friction_coefficient
    v_max = math.sqrt(mu * GRAVITY_MPS2 * radius)
    load_scenario(circle, [f"path.radius_m={radius}", f"speed.speed_mps={0.995 * v_max}"])
    with pytest.raises(InputError) as err:
        load_scenario(circle, [f"path.radius_m={radius}", f"speed.speed_mps={1.005 * v_max}"])
    assert err.value.field == "speed.speed_mps"
    assert f"<= {v_max:.3g} m/s" in err.value.message

    out = tmp_path / "out"
    argv = ["run", str(circle), "--set", f"path.radius_m={radius}", "--set", "speed.speed_mps=2"]
    assert main([*argv, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "speed.speed_mps" in lines[0] and "1.88 m/s" in lines[0]
    assert not out.exists()


def test_curvature_speed_checks_its_own_bound_against_mu_g() -> None:
    """A curvature-regulated speed holds V^2 kappa <= max_lateral_accel_mps2, so that bound
    (not max_speed_mps) is what must stay below mu g; 2 m/s on the spiral's 1.43 m radius end
    is allowed because the regulator slows down there."""
    from concic.core.errors import InputError
    from concic.core.units import GRAVITY_MPS2

    spiral = SCENARIOS / "spiral_speed_regulation.toml"
    scenario = load_scenario(spiral, ["speed.max_speed_mps=5.0"])
    mu_g = scenario.vehicle.tyre_friction_coefficient * GRAVITY_MPS2
    assert 5.0**2 / 1.43 > mu_g  # constant 5 m/s would be refused on this path
    load_scenario(spiral, [f"speed.max_lateral_accel_mps2={0.99 * mu_g}"])
    with pytest.raises(InputError) as err:
        load_scenario(spiral, [f"speed.max_lateral_accel_mps2={1.01 * mu_g}"])
    assert err.value.field == "speed.max_lateral_accel_mps2"
    # the regulator's floor is held on the tightest curve too
    with pytest.raises(InputError) as err:
        load_scenario(spiral, ["speed.min_speed_mps=4.0", "speed.max_speed_mps=5.0"])
    assert err.value.field == "speed.min_speed_mps"


def _titles(fig) -> list[str]:
    return [a.get_title() for a in fig.axes]


def test_figures_name_what_they_plot_and_show_speed_and_offset_along_the_path() -> None:
    """A diffdrive run has no steering angle: its wheel-speed figure says so in its name,
    title and axis. Every run gets a speed figure (actual forward speed and command) and an
    offset-along-path panel under the trace, scaled to the offset (a 3 cm offset on a 14 m
    straight is a 2 mm band at the plane's equal aspect)."""
    import matplotlib.pyplot as plt

    from concic.io.figures import build_figures
    from concic.run.scenario import scenario_from_mapping

    diff = run_scenario(diffdrive_circle(2.0, 0.8, 2.0), record=False, figures=False)
    figs = build_figures(diff)
    assert "steering.png" not in figs and "wheel_speeds.png" in figs
    ax = figs["wheel_speeds.png"].axes[0]
    assert "wheel" in ax.get_title().lower() and "rad/s" in ax.get_ylabel()
    assert "steer" not in ax.get_title().lower()
    plt.close("all")

    straight = scenario_from_mapping(
        {
            "name": "straight_offset",
            "plant": "kinematic",
            "vehicle": {"preset": "concic3"},
            "path": {"shape": "line", "length_m": 14.0},
            "speed": {"speed_mps": 1.0},
            "initial": {"offset_m": 0.03},
            "controller": {"name": "proportional"},
            "simulation": {"duration_s": 12.0},
        },
        "test_review_fixes",
    )
    run = run_scenario(straight, record=False, figures=False)
    figs = build_figures(run)
    assert "steering.png" in figs and "wheel_speeds.png" not in figs
    speed_ax = figs["speed.png"].axes[0]
    lines = {ln.get_label(): ln for ln in speed_ax.get_lines()}
    assert np.allclose(lines["actual"].get_ydata(), run.signal("forward_speed_mps"))
    assert np.allclose(lines["command"].get_ydata()[1:], 1.0)  # the constant reference
    plane, along = figs["trajectory.png"].axes
    x0, x1 = plane.get_xlim()
    assert x1 - x0 >= 12.0  # the plane shows the whole straight ...
    lo, hi = along.get_ylim()
    assert "mm" in along.get_ylabel() and "path" in along.get_xlabel()
    assert hi - lo <= 3.0 * 30.0 and hi >= 30.0 * 0.99  # ... and the panel the 30 mm offset
    s_line = along.get_lines()[0].get_xdata()
    assert s_line[-1] == pytest.approx(run.travelled_m, rel=1e-9)
    plt.close("all")


def test_batch_table_tells_a_g_sweep_apart(tmp_path: Path) -> None:
    """Every row of the g sweep is the 'nonlinear' law: the table names each scenario and the
    parameter that differs (g), not k_1 or k_2, which are the same in every file."""
    from concic.cli.commands.batch import format_table, run_one

    files = [SCENARIOS / "g_sweep" / f"g{g}.toml" for g in ("0.3", "1.5")]
    summaries = [
        run_one(str(f), None, ["simulation.duration_s=0.2"], None, str(tmp_path), False)
        for f in files
    ]
    header, _, *rows = format_table(summaries).splitlines()
    assert header.split()[:3] == ["scenario", "controller", "params"]
    assert rows[0].split()[:3] == ["g_sweep_g0.3", "nonlinear", "g=0.3"]
    assert rows[1].split()[:3] == ["g_sweep_g1.5", "nonlinear", "g=1.5"]
    assert "k_1" not in format_table(summaries)
    # runs with the same parameters get no params column; steered runs no wheel-effort one
    same = format_table([summaries[0], summaries[0]])
    assert "params" not in same and "int dw^2" not in same


def _wait_for(predicate, timeout_s: float = 20.0) -> bool:
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as sock:
        sock.settimeout(0.5)
        return sock.connect_ex(("127.0.0.1", port)) == 0


def test_two_web_replays_print_urls_that_open_their_recordings(tmp_path: Path) -> None:
    """The printed address is the viewer page with the recording's gRPC proxy in its url
    query (the bare address opens an empty viewer), and each replay takes its own free ports:
    both serve at once, the page over HTTP and the proxy on the port the url names."""
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.parse
    import urllib.request

    run = run_scenario(diffdrive_circle(2.0, 0.8, 0.5), out_dir=tmp_path, figures=False)
    rrd = run.run_dir / "run.rrd"
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "concic.cli", "replay", str(rrd), "--web"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
        for _ in range(2)
    ]
    try:
        ports = []
        for proc in procs:
            line = proc.stdout.readline()
            url = re.search(r"http://\S+", line)[0]
            parsed = urllib.parse.urlsplit(url)
            assert parsed.hostname == "127.0.0.1"
            proxy = urllib.parse.parse_qs(parsed.query)["url"][0]
            match = re.fullmatch(r"rerun\+http://127\.0\.0\.1:(\d+)/proxy", proxy)
            assert match, proxy
            ports.append((parsed.port, int(match[1])))
        assert len({p for pair in ports for p in pair}) == 4  # no clash
        for web_port, grpc_port in ports:
            assert _wait_for(lambda p=grpc_port: _listening(p)), grpc_port
            assert _wait_for(lambda p=web_port: _listening(p)), web_port
            with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=5) as page:
                assert page.status == 200
    finally:
        for proc in procs:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            proc.wait(timeout=10)
            proc.stdout.close()


@pytest.mark.parametrize("argv", [["--speeds", "-1:40:20"], ["--speeds=-1:40:20"]])
def test_loci_negative_speed_is_a_concic_refusal(argv, tmp_path: Path, capsys) -> None:
    """argparse took '-1:40:20' for an option and stopped with its own usage error; the
    speed grid is refused by concic in one line, exit 2, nothing written."""
    from concic.cli import main

    out = tmp_path / "loci"
    assert main(["loci", "--vehicle", "concic3", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "speeds must be > 0" in err[0] and "--speeds" in err[0]
    assert not out.exists()


def test_summary_times_are_whole_physics_steps_without_float_noise(tmp_path: Path) -> None:
    """102 steps of 1 ms end at 102 * 0.001 = 0.10200000000000001 in float arithmetic; the
    arrays keep that, summary.json writes 0.102 (the step's resolution)."""
    import json

    from concic.run.scenario import scenario_from_mapping

    scenario = scenario_from_mapping(
        {
            "name": "noise",
            "plant": "kinematic",
            "vehicle": {"preset": "concic3"},
            "path": {"shape": "line", "length_m": 14.0},
            "speed": {"speed_mps": 1.0},
            "initial": {"offset_m": 0.0205, "heading_error_rad": -0.05},
            "controller": {"name": "proportional"},
            "simulation": {"duration_s": 0.102, "physics_dt_s": 0.001, "control_dt_s": 0.001},
        },
        "test_review_fixes",
    )
    run = run_scenario(scenario, out_dir=tmp_path, record=False, figures=False)
    assert repr(float(run.time_s[-1])) == repr(102 * 0.001) != "0.102"  # the noise is real
    text = (run.run_dir / "summary.json").read_text()
    assert '"end_time_s": 0.102,' in text
    written = json.loads(text)
    for key in ("end_time_s", "settling_time_2cm_s"):
        value = written[key]
        assert value is not None and value == round(value, 3), (key, value)
        assert abs(value / 0.001 - round(value / 0.001)) < 1e-9  # a whole number of steps


def test_jerk_limited_rate_limiter_lands_without_passing_and_follows_a_ramp() -> None:
    """RateLimiter with max_jerk_mps3: to a still target the value's rate changes by at most
    j dt a step and the value never passes the target; the S-curve's closed form (accel rises
    at j, then falls at j: Delta v = a_peak^2 / j when a_peak < a) sets its peak rate; a
    target moving at r is followed with no lag (its rate is fed forward), where the sqrt law
    alone would trail it by r^2 / (2 j)."""
    from concic.controllers.speed import RateLimiter

    a, d, j, dt = 0.5, 1.0, 0.1, 0.01
    lim = RateLimiter(a, d, j)
    lim.reset(0.3)
    values = np.array([lim(1.0, dt) for _ in range(1500)])
    rates = np.diff(np.concatenate([[0.3], values])) / dt
    assert np.max(values) <= 1.0 + 1e-5 and values[-1] == pytest.approx(1.0)
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], rates])))) <= j * dt * (1 + 1e-9)
    assert np.max(rates) == pytest.approx(math.sqrt(j * 0.7), rel=0.01)  # 0.26 < a
    # and up against the acceleration bound when the step is large enough to reach it
    lim.reset(0.0)
    big = np.array([lim(10.0, dt) for _ in range(3000)])
    assert np.max(np.diff(big)) / dt == pytest.approx(a, rel=1e-9)

    r, t = -0.08, np.arange(2000) * dt
    for feed_forward in (True, False):
        lim = RateLimiter(a, d, j)
        lim.reset(2.0)
        out = []
        for tk in t:
            target = 2.0 + r * tk
            if not feed_forward:
                lim._last_target = None  # what the sqrt law alone does
            out.append(lim(target, dt) - target)
        lag = np.array(out)[t > 10.0]
        if feed_forward:
            assert np.max(np.abs(lag)) < 1e-6
        else:
            assert np.mean(lag) == pytest.approx(r**2 / (2.0 * j), rel=0.05)
