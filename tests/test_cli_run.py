"""The CLI: run, batch, replay and demo; refusals exit 2 and write nothing."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from test_scenario import BASE, REFUSALS, edited, write

from concic.cli import main
from concic.cli.commands import demo as demo_cmd
from concic.io.recording import read_series

SUMMARY_KEYS = (
    "status",
    "rms_offset_m",
    "max_abs_offset_m",
    "rms_heading_error_rad",
    "max_abs_heading_error_rad",
    "settling_time_2cm_s",
    "overshoot_m",
    "integral_steer_sq_rad2s",
    "max_abs_lateral_accel_mps2",
    "path_completion",
    "wall_time_s",
    "real_time_factor",
    "concic_version",
    "git_revision",
)


def one_run_dir(out: Path) -> Path:
    dirs = [p for p in out.glob("*/*") if p.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_refused_scenario_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, capsys, case: str
) -> None:
    changes, field, _ = REFUSALS[case]
    path = write(tmp_path, edited(**changes))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err and f": {field}: " in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--plant", "warp"], "plant"),
        (["--controller", "telepathy"], "controller.name"),
        (["--set", "simulation.control_dt_s=0.0015"], "simulation.control_dt_s"),
        (["--set", "nonsense"], "nonsense"),
    ],
)
def test_refused_flags_exit_2_and_write_nothing(tmp_path: Path, capsys, argv, field) -> None:
    path = write(tmp_path, BASE)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f": {field}: " in err
    assert not out.exists()


def test_run_writes_the_run_folder_and_prints_json(tmp_path: Path, capsys) -> None:
    path = write(tmp_path, edited(simulation__duration_s=3.0))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    for key in SUMMARY_KEYS:
        assert key in summary, key
    assert summary["status"] == "completed"
    assert "\r" not in captured.err  # no progress bar when stderr is not a terminal
    run_dir = one_run_dir(out)
    assert run_dir.parent.name == "base"
    assert Path(summary["run_dir"]) == run_dir
    for name in (
        "run.rrd",
        "summary.json",
        "scenario.toml",
        "offset.png",
        "orientation_error.png",
        "steering.png",
        "trajectory.png",
    ):
        assert (run_dir / name).stat().st_size > 0, name
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert on_disk["rms_offset_m"] == summary["rms_offset_m"]
    assert on_disk["resolved_scenario"]["controller"]["name"] == "proportional"

    # the resolved scenario re-runs to the same numbers: a result can be traced and repeated
    assert main(["run", str(run_dir / "scenario.toml"), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((one_run_dir(tmp_path / "again") / "summary.json").read_text())
    for key in ("rms_offset_m", "max_abs_offset_m", "integral_steer_sq_rad2s", "overshoot_m"):
        assert again[key] == summary[key], key


def test_set_and_controller_flags_reach_the_run(tmp_path: Path, capsys) -> None:
    path = write(tmp_path, edited(simulation__duration_s=1.0))
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--json", "--no-figures"]
    argv += ["--controller", "nonlinear", "--set", "controller.params.g=0.9"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    resolved = tomllib.loads((one_run_dir(out) / "scenario.toml").read_text())
    assert summary["controller"] == "nonlinear"
    assert resolved["controller"]["params"] == {"g": 0.9}
    assert not list(one_run_dir(out).glob("*.png"))


def test_failing_run_exits_4_and_keeps_its_summary(tmp_path: Path, capsys) -> None:
    path = write(tmp_path, edited(simulation__duration_s=3.0))
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--controller", "_standin:FailingController"]
    assert main(argv) == 4  # issue 10: an exception is an error, not a divergence (3)
    summary = json.loads((one_run_dir(out) / "summary.json").read_text())
    assert summary["status"] == "error" and "t = 1.0" in summary["reason"]


def test_batch_runs_in_parallel_and_prints_one_table(tmp_path: Path, capsys) -> None:
    a = write(tmp_path, edited(name="a_prop", simulation__duration_s=2.0), "a.toml")
    b = write(
        tmp_path,
        edited(name="b_nonlinear", controller={"name": "nonlinear"}, simulation__duration_s=2.0),
        "b.toml",
    )
    out = tmp_path / "out"
    argv = ["batch", str(a), str(b), "--jobs", "2", "--out", str(out), "--no-figures"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    header, rule, row_a, row_b = text.splitlines()[:4]
    assert "controller" in header and "rms e_d mm" in header and set(rule) <= {"-", " "}
    assert row_a.split()[:4] == ["a_prop", "proportional", "nonlinear2", "completed"]
    assert row_b.split()[:4] == ["b_nonlinear", "nonlinear", "nonlinear2", "completed"]
    assert len(list(out.glob("*/*/run.rrd"))) == 2


def test_batch_runs_each_scenario_per_controller(tmp_path: Path, capsys) -> None:
    a = write(tmp_path, edited(name="a", simulation__duration_s=1.0), "a.toml")
    out = tmp_path / "out"
    argv = ["batch", str(a), "--controllers", "nonlinear,proportional", "--jobs", "1"]
    assert main([*argv, "--out", str(out), "--json"]) == 0
    summaries = json.loads(capsys.readouterr().out)
    assert [s["controller"] for s in summaries] == ["nonlinear", "proportional"]
    assert len(list(out.glob("a/*/run.rrd"))) == 2
    # the runs overlaid, as figure 7.7 overlays its two laws
    for name in ("offset.png", "orientation_error.png", "steering.png", "trajectory.png"):
        assert len(list(out.glob(f"batch/*/{name}"))) == 1, name
    assert not list(out.glob("batch/*/wheel_speeds.png"))  # steered runs: no wheel speeds
    assert main([*argv[:3], "nonlinear,telepathy", "--out", str(tmp_path / "no")]) == 2
    assert "controller.name" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def test_batch_overlays_diffdrive_wheel_speeds(tmp_path: Path, capsys) -> None:
    """A batch of differential-drive runs gets wheel_speeds.png beside the other overlays.
    Its lines are the recorded wheel speeds: on a left circle of radius R at V, from on the
    path, omega_L,R = V (1 -+ d / R) / r (the wheels' rolling speeds at the half track d)."""
    import matplotlib.pyplot as plt

    from concic.cli.commands.batch import wheel_speed_figure
    from concic.vehicles import resolve_vehicle

    radius = 2.0
    speeds = {"dd_slow": 0.5, "dd_fast": 0.8}
    files = []
    for name, speed in speeds.items():
        data = {
            "name": name,
            "plant": "kinematic",
            "vehicle": {"preset": "diffdrive"},
            "path": {"shape": "circle", "radius_m": radius, "direction": "left"},
            "speed": {"speed_mps": speed},
            "controller": {"name": "diffdrive"},
            "simulation": {"duration_s": 3.0},
        }
        files.append(str(write(tmp_path, data, f"{name}.toml")))
    out = tmp_path / "out"
    assert main(["batch", *files, "--jobs", "1", "--out", str(out)]) == 0
    assert "comparison figures" in capsys.readouterr().out
    assert len(list(out.glob("batch/*/wheel_speeds.png"))) == 1

    v = resolve_vehicle("diffdrive")
    d, r = v.half_track_m, v.wheel_radius_m
    runs = [(name, read_series(next(out.glob(f"{name}/*/run.rrd")))) for name in speeds]
    fig = wheel_speed_figure(runs)
    lines = {line.get_gid() or line.get_label(): line for line in fig.axes[0].get_lines()}
    for name, speed in speeds.items():
        for side, sign in (("left", -1.0), ("right", 1.0)):
            expected = speed * (1.0 + sign * d / radius) / r
            for label in (f"{name} {side}", f"{name} {side} command"):
                y = np.asarray(lines[label].get_ydata())
                assert y[-1] == pytest.approx(expected, rel=1e-3), label
    plt.close(fig)
    # steered runs have no wheel-speed commands: nothing to draw
    assert wheel_speed_figure([("steered", {"steering/front_rad": ([0.0], [0.0])})]) is None


def test_batch_refuses_before_running_anything(tmp_path: Path, capsys) -> None:
    good = write(tmp_path, BASE, "good.toml")
    bad = write(tmp_path, edited(plant="warp"), "bad.toml")
    out = tmp_path / "out"
    assert main(["batch", str(good), str(bad), "--out", str(out)]) == 2
    assert "bad.toml: plant:" in capsys.readouterr().err
    assert not out.exists()


@pytest.fixture
def recorded_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("replay")
    path = write(tmp, edited(simulation__duration_s=2.0))
    assert main(["run", str(path), "--out", str(tmp / "out"), "--no-figures"]) == 0
    return one_run_dir(tmp / "out")


def test_replay_without_display_describes_the_recording(
    recorded_run: Path, capsys, monkeypatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    capsys.readouterr()
    assert main(["replay", str(recorded_run)]) == 0
    text = capsys.readouterr().out
    assert "sim_time: 0.000 .. 2.000 s" in text
    assert "series/errors" in text and "status completed" in text
    assert "--web" in text  # says how to look at it without a display


def test_replay_table_export_equals_the_recording(recorded_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "series.csv"
    assert main(["replay", str(recorded_run / "run.rrd"), "--table", str(out)]) == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    series = read_series(recorded_run / "run.rrd")
    t = np.array([float(r["sim_time_s"]) for r in rows])
    for name in ("errors/offset_m", "errors/measured/offset_m", "tyres/wheel_load_n/front"):
        t_ref, v_ref = series[name]
        col = np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])
        present = ~np.isnan(col)
        np.testing.assert_allclose(t[present], t_ref, atol=1e-9)
        np.testing.assert_allclose(col[present], v_ref, rtol=1e-12, atol=0)


def test_replay_refusals(tmp_path: Path, recorded_run: Path, capsys) -> None:
    assert main(["replay", str(tmp_path / "nothing")]) == 2
    assert main(["replay", str(recorded_run), "--table", str(tmp_path / "x.txt")]) == 2
    assert not (tmp_path / "x.txt").exists()
    err = capsys.readouterr().err
    assert "RUN_DIR|RRD" in err and "--table" in err


def test_replay_web_serves_on_localhost(recorded_run: Path, monkeypatch, capsys) -> None:
    seen = {}

    def fake_call(cmd):
        seen["cmd"] = cmd
        return 0

    monkeypatch.setattr("concic.cli.child.run_owned", fake_call)
    assert main(["replay", str(recorded_run), "--web", "--port", "9123"]) == 0
    cmd = seen["cmd"]
    assert "--web-viewer" in cmd and cmd[cmd.index("--bind") + 1] == "127.0.0.1"
    assert cmd[-1].endswith("run.rrd")


def test_demo_runs_the_headline_scenario_and_says_how_to_replay(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    shipped = tomllib.loads((demo_cmd.scenarios_dir() / demo_cmd.DEMO_SCENARIO).read_text())
    assert shipped["plant"] == "mujoco" and shipped["vehicle"]["preset"] == "concic3"
    # the same file, shortened, so the test stays quick
    short = dict(shipped, simulation=dict(shipped["simulation"], duration_s=1.0))
    monkeypatch.setattr(demo_cmd, "scenarios_dir", lambda: tmp_path)
    write(tmp_path, short, demo_cmd.DEMO_SCENARIO)
    out = tmp_path / "runs"
    assert main(["demo", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    run_dir = one_run_dir(out)
    assert f"concic replay {run_dir}" in text
    assert (run_dir / "run.rrd").is_file() and (run_dir / "trajectory.png").is_file()
    plant = json.loads((run_dir / "summary.json").read_text())["plant"]
    assert plant == demo_cmd.best_plant("mujoco")
    assert (plant == "mujoco") == ("not available" not in text)


def test_demo_falls_back_to_the_best_analytical_plant(monkeypatch) -> None:
    monkeypatch.setattr("concic.run.runner.plant_available", lambda kind: kind != "mujoco")
    assert demo_cmd.best_plant("mujoco") == "nonlinear3"


def test_ctrl_c_mid_run_leaves_a_readable_recording_and_summary(tmp_path: Path) -> None:
    """A real SIGINT to ``concic run``: exit 130, summary marked interrupted with the time."""
    import signal
    import subprocess
    import sys
    import time

    path = write(
        tmp_path,
        # nonlinear4w simulates ~3 s per wall second: 600 s cannot end before the signal
        edited(
            plant="nonlinear4w",
            simulation__duration_s=600.0,
            path={"shape": "line", "length_m": 900.0},
        ),
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "concic.cli", "run", str(path), "--out", str(out), "--no-figures"]
    # A shell that starts the test run in the background makes its children ignore SIGINT, and
    # Python keeps an ignored SIGINT: restore the default so the child gets KeyboardInterrupt.
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60.0
        while not list(out.glob("*/*/run.rrd")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.05)
        time.sleep(1.0)  # well into the run
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    run_dir = one_run_dir(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert "interrupted by the user at t = " in summary["reason"]
    assert 0.0 < summary["end_time_s"] < 600.0
    t, offset = read_series(run_dir / "run.rrd")["errors/offset_m"]
    assert t[-1] == pytest.approx(summary["end_time_s"])
    assert abs(offset[0]) == pytest.approx(0.1)


def test_a_mujoco_gl_that_mujoco_refuses_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """mujoco raises on an unknown MUJOCO_GL when it is first imported (a fresh process:
    this one has imported it already); the command says so in one line, writes nothing."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "MUJOCO_GL": "no-such-backend"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "concic",
            "run",
            "circle",
            "--set",
            "simulation.duration_s=0.1",
            "--no-figures",
            "--out",
            str(tmp_path / "runs"),
        ],
        env=env,
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "MUJOCO_GL" in lines[0] and "no-such-backend" in lines[0]
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("*"))


def test_the_report_prints_a_metre_as_1000_mm_not_in_exponent_form():
    from concic.cli.commands import run as run_command

    fmt = run_command._fmt
    assert fmt(1.0, " mm", 1e3) == "1000 mm" and fmt(0.0132, " mm", 1e3) == "13.2 mm"
    assert fmt(2.7449) == "2.74" and fmt(7.91e-15) == "7.91e-15" and fmt(None) == "never"


def test_a_failed_runs_report_says_n_a_for_its_tracking_metrics():
    from concic.cli.commands.run import format_summary
    from concic.core.resources import scenarios_dir
    from concic.run.metrics import TRACKING_METRICS
    from concic.run.runner import run_scenario
    from concic.run.scenario import load_scenario

    overrides = ("plant=kinematic", "simulation.duration_s=0.5")
    summary = dict(run_scenario(load_scenario(scenarios_dir() / "circle.toml", overrides)).summary)
    # what summarize leaves of a failed run: its tracking metrics null
    summary.update(status="diverged", **dict.fromkeys(TRACKING_METRICS))
    text = format_summary(summary)
    assert "rms n/a" in text and "never" not in text.split("settling")[0]
