"""Runs that fail, exceed their models' physics or are stopped (issue 10): every failure told
truthfully, with the time and the cause, and what was saved left readable."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from concic.cli import main
from concic.core.units import GRAVITY_MPS2
from concic.io.recording import read_series
from concic.run.monitors import check_plausibility, tip_over_angle_rad
from concic.run.runner import run_scenario
from concic.run.scenario import scenario_from_mapping
from concic.vehicles import PRESETS


def make(**sections):
    data = {
        "name": "robust_case",
        "plant": "nonlinear2",
        "vehicle": {"preset": "tricycle"},
        "path": {"shape": "line", "length_m": 100.0},
        "speed": {"speed_mps": 1.0},
        "controller": {"name": "proportional"},
        "simulation": {"duration_s": 3.0},
    }
    data.update(sections)
    return scenario_from_mapping(data, "test")


def test_an_exception_is_an_error_with_its_traceback_and_null_metrics(tmp_path: Path):
    scenario = make(controller={"name": "_standin:FailingController"})
    result = run_scenario(scenario, out_dir=tmp_path, figures=False)
    assert result.status == "error"
    assert "RuntimeError: controller bug for the test" in result.reason
    summary = json.loads((result.run_dir / "summary.json").read_text())
    trace = Path(summary["traceback"]).read_text()
    assert "_standin.py" in trace and "raise RuntimeError" in trace
    for key in ("rms_offset_m", "max_abs_offset_m", "integral_steer_sq_rad2s"):
        assert summary[key] is None  # never 0: the run produced no tracking result
    # what it computed before failing is in the recording: straight at 1 m/s until t = 1 s
    x = read_series(result.run_dir / "run.rrd")["body/pose/x_m"][1]
    assert x[-1] == pytest.approx(1.0, rel=0.02)


def test_cli_names_the_traceback_file(tmp_path: Path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "fail"\nplant = "kinematic"\n[vehicle]\npreset = "concic3"\n'
        '[path]\nshape = "line"\nlength_m = 20.0\n[controller]\nname = "lqr"\n'
        "[simulation]\nduration_s = 2.0\n"
    )
    argv = ["run", str(path), "--out", str(tmp_path / "o"), "--no-figures"]
    assert main([*argv, "--controller", "_standin:FailingController"]) == 4
    err = capsys.readouterr().err
    assert "traceback: " in err and err.split("traceback: ")[1].strip().endswith("traceback.txt")


def test_monitors_against_closed_forms():
    """Each monitor fires first where the signal crosses its limit: a ramp crossing it at a
    known time."""
    v = PRESETS["concic3"]
    t = np.linspace(0.0, 2.0, 2001)
    names = ("lateral_accel_mps2", "roll_rad", "wheel_load_n/front", "wheel_load_n/rear")
    mu_g = v.tyre_friction_coefficient * GRAVITY_MPS2
    signals = np.zeros((t.size, 4))
    signals[:, 0] = mu_g * t  # crosses 1.02 mu g at t = 1.02 s
    signals[:, 1] = -tip_over_angle_rad(v) * t / 1.5  # reaches the angle at t = 1.5 s
    signals[:, 2] = 500.0 * (1.9 - t)  # unloads at t = 1.9 s
    signals[:, 3] = 500.0
    found = check_plausibility(t, signals, names, v)
    assert [f.monitor for f in found] == ["grip_exceeded", "tip_over", "wheel_lift_off"]
    assert [f.time_s for f in found] == pytest.approx([1.021, 1.5, 1.9], abs=1.5e-3)
    assert "front" in found[2].message
    # the static tip-over angle: CG over the wheel line
    assert tip_over_angle_rad(v) == pytest.approx(math.atan(v.half_track_m / v.cg_height_m))


def test_an_overspeed_turn_is_implausible_not_completed():
    """A car at 30 m/s on a 60 m circle asks for V^2 / R = 15 m/s^2 > mu g: with linear tyres
    the model follows anyway; the run must say it left the tyres' grip, and when."""
    scenario = scenario_from_mapping(
        {
            "name": "overspeed",
            "plant": "nonlinear3",
            "vehicle": {"preset": "car_us", "overrides": {"tyre_friction_coefficient": 2.0}},
            "path": {"shape": "circle", "radius_m": 60.0},
            "speed": {"speed_mps": 30.0},
            "controller": {"name": "lqr"},
            "simulation": {"duration_s": 3.0},
        },
        "test",
    )
    # the scenario is valid for mu = 2 (15 < 19.6 m/s^2); the run's vehicle has mu = 1.2
    run_vehicle = scenario.vehicle.replace(tyre_friction_coefficient=1.2)
    from dataclasses import replace

    result = run_scenario(replace(scenario, vehicle=run_vehicle), record=False, figures=False)
    assert result.status == "implausible"
    a_y = np.abs(result.signal("lateral_accel_mps2"))
    first = result.plausibility[0]
    assert first.monitor == "grip_exceeded"
    k = int(np.flatnonzero(a_y > 1.02 * 1.2 * GRAVITY_MPS2)[0])
    assert first.time_s == result.time_s[k]
    assert result.summary["plausibility"][0]["monitor"] == "grip_exceeded"


def test_out_folder_that_cannot_be_created_is_one_line(tmp_path: Path, capsys):
    scen = tmp_path / "s.toml"
    scen.write_text(
        'name = "o"\nplant = "kinematic"\n[vehicle]\npreset = "concic3"\n'
        '[path]\nshape = "line"\nlength_m = 20.0\n[controller]\nname = "lqr"\n'
        "[simulation]\nduration_s = 0.5\n"
    )
    assert main(["run", str(scen), "--out", "/proc/concic_x", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "/proc/concic_x" in err[0]


def test_replay_table_that_cannot_be_written_is_one_line(tmp_path: Path, capsys):
    result = run_scenario(make(simulation={"duration_s": 0.3}), out_dir=tmp_path, figures=False)
    assert main(["replay", str(result.run_dir), "--table", "/proc/concic_x.csv"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/proc/concic_x.csv" in err[0]


def test_broken_pipe_is_quiet():
    """``concic vehicles --json | head -c 10``: no BrokenPipeError traceback."""
    proc = subprocess.run(
        f"{sys.executable} -m concic.cli vehicles --json | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


def _start_long_run(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    scen = tmp_path / "long.toml"
    scen.write_text(
        'name = "long"\nplant = "nonlinear4w"\n[vehicle]\npreset = "concic3"\n'
        '[path]\nshape = "line"\nlength_m = 900.0\n[controller]\nname = "lqr"\n'
        "[simulation]\nduration_s = 600.0\n"
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "concic.cli", "run", str(scen), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--no-figures"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    return proc, out


@pytest.mark.parametrize("delay_s", [0.0, 4.0])
def test_sigterm_leaves_a_summary_saying_so(tmp_path: Path, delay_s: float):
    """A scheduler's SIGTERM, right after the run folder appears and well into the run."""
    proc, out = _start_long_run(tmp_path)
    try:
        deadline = time.monotonic() + 120.0
        while not list(out.glob("*/*/scenario.toml")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.02)
        time.sleep(delay_s)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (130, 143), stderr
    assert "Traceback" not in stderr
    (run_dir,) = list(out.glob("*/*"))
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "SIGTERM" in summary["reason"]


def test_a_full_disk_ends_the_run_as_an_error_in_one_line(tmp_path: Path):
    """A 400 kB tmpfs (in a private mount namespace: `unshare -rm`) fills up mid-recording:
    exit 4, the reason says so, no half-written summary is left, the CLI does not crash."""
    import shutil

    if shutil.which("unshare") is None:
        raise AssertionError("util-linux's unshare is needed for the full-disk test")
    scen = tmp_path / "disk.toml"
    scen.write_text(
        'name = "disk"\nplant = "kinematic"\n[vehicle]\npreset = "concic3"\n'
        '[path]\nshape = "circle"\nradius_m = 3.0\n[controller]\nname = "lqr"\n'
        "[simulation]\nduration_s = 60.0\n"
    )
    mnt, copy = tmp_path / "mnt", tmp_path / "copy"
    mnt.mkdir()
    script = (
        f"mount -t tmpfs -o size=400k tmpfs {mnt} && "
        f"{sys.executable} -m concic.cli run {scen} --out {mnt} --no-figures; rc=$?; "
        f"cp -r {mnt} {copy}; exit $rc"
    )
    proc = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 4, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "no space left on device" in proc.stdout.lower()
    (run_dir,) = list((copy / "disk").iterdir())
    assert not list(run_dir.glob("*.tmp"))
    assert (run_dir / "scenario.toml").is_file()
