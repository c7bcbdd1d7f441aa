"""Logs in (concic.io.logs): every refusal through the CLI, resampling, MCAP round trip."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from concic.cli import main
from concic.core.errors import InputError
from concic.io.logs import load_log

FIT = "cornering_stiffness_front_n_per_rad"
N = 200
DT = 0.01


def signals(n: int = N, dt: float = DT) -> dict[str, np.ndarray]:
    t = dt * np.arange(n)
    return {
        "time_s": t,
        "steer_front_rad": 0.03 * np.sin(2 * math.pi * 0.5 * t),
        "steer_rear_rad": -0.02 * np.sin(2 * math.pi * 0.7 * t),
        "speed_mps": np.full(n, 1.0),
        "yaw_rate_radps": 0.1 * np.sin(2 * math.pi * 0.5 * t - 0.3),
        "lateral_accel_mps2": 0.1 * np.cos(2 * math.pi * 0.5 * t),
        "roll_rad": 0.001 * np.sin(2 * math.pi * 0.5 * t),
    }


def write_csv(path: Path, cols: dict[str, np.ndarray], rename: dict[str, str] | None = None):
    rename = rename or {}
    names = list(cols)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([rename.get(c, c) for c in names])
        for k in range(len(cols["time_s"])):
            w.writerow([repr(float(cols[c][k])) for c in names])
    return path


def refused(capsys, argv: list[str], out: Path) -> str:
    """Run the CLI expecting a refusal: exit 2, one line, nothing written."""
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("concic: error: ")
    assert not out.exists()
    return err


def identify_argv(data: Path, *extra: str) -> list[str]:
    return ["identify", str(data), "--vehicle", "concic3", "--fit", FIT, *extra]


def _edited(**changes):
    cols = signals()
    for name, fn in changes.items():
        cols = fn(cols) if name == "_all" else {**cols, name: fn(cols[name].copy())}
    return cols


def _nan(x):
    x[37] = np.nan
    return x


def _back(t):
    t[50] = t[48]
    return t


def _jitter(t):
    t[60:] += 0.004
    return t


def _degrees(x):
    return np.degrees(x) * 40  # 1.2 rad amplitude scaled to ~69 "rad": degrees by mistake


CSV_REFUSALS = {
    "missing_column": (
        lambda: {k: v for k, v in signals().items() if k != "yaw_rate_radps"},
        None,
        (),
        ("yaw_rate_radps", "missing column"),
    ),
    "unit_in_name": (signals, {"yaw_rate_radps": "yaw_rate_degps"}, (), ("yaw_rate_degps",)),
    "degrees_in_rad": (
        lambda: _edited(steer_front_rad=_degrees),
        None,
        (),
        ("steer_front_rad", "unit mismatch"),
    ),
    "nan": (lambda: _edited(lateral_accel_mps2=_nan), None, (), ("lateral_accel_mps2", "NaN")),
    "time_backwards": (lambda: _edited(time_s=_back), None, (), ("time_s", "not increasing")),
    "non_uniform": (lambda: _edited(time_s=_jitter), None, (), ("time_s", "resample_hz")),
    "gap": (
        lambda: _edited(time_s=lambda t: t + 0.5 * (t > 1.0)),
        None,
        ("--resample-hz", "100"),
        ("gap of 0.51", "max_gap_s"),
    ),
    "too_short": (lambda: signals(n=5), None, (), ("only 5 samples",)),
}


@pytest.mark.parametrize("case", CSV_REFUSALS)
def test_every_csv_refusal_is_one_line_naming_file_and_column(tmp_path, capsys, case):
    make, rename, extra, words = CSV_REFUSALS[case]
    data = write_csv(tmp_path / "log.csv", make(), rename)
    err = refused(capsys, identify_argv(data, *extra), tmp_path / "out")
    assert str(data) in err
    for word in words:
        assert word in err, err


def test_cell_that_is_not_a_number_names_row_and_column(tmp_path, capsys):
    data = write_csv(tmp_path / "log.csv", signals())
    lines = data.read_text().splitlines()
    cells = lines[10].split(",")
    cells[list(signals()).index("speed_mps")] = "fast"
    lines[10] = ",".join(cells)
    data.write_text("\n".join(lines) + "\n")
    err = refused(capsys, identify_argv(data), tmp_path / "out")
    assert "speed_mps" in err and "row 11" in err and "'fast'" in err


@pytest.mark.parametrize(
    "name, words",
    [
        ("missing.csv", ("no such file",)),
        ("log.txt", ("must be a .csv, .rrd, .mcap",)),
        ("log.mcap", ("topic_map", "TOML topic map")),
        ("folder", ("run folder must hold run.rrd",)),
        ("broken.rrd", ("not a readable recording",)),
    ],
)
def test_source_refusals(tmp_path, capsys, name, words):
    data = tmp_path / name
    if name == "folder":
        data.mkdir()
    elif name != "missing.csv":
        data.write_bytes(b"not really a log\n")
    err = refused(capsys, identify_argv(data), tmp_path / "out")
    for word in words:
        assert word in err, err


def test_resampling_flags_are_checked(tmp_path, capsys):
    data = write_csv(tmp_path / "log.csv", signals())
    err = refused(capsys, identify_argv(data, "--resample-hz", "-5"), tmp_path / "out")
    assert "--resample-hz" in err
    err = refused(capsys, identify_argv(data, "--max-gap", "0"), tmp_path / "out")
    assert "--max-gap" in err


def test_resampling_is_explicit_and_exact_for_a_straight_line(tmp_path):
    # a non-uniform log of linear signals: interpolation onto the 50 Hz grid is exact
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.015, N))
    cols = {c: np.full(N, 1.0) for c in ("speed_mps",)}
    cols = {"time_s": t, "steer_front_rad": 0.01 * t, "speed_mps": cols["speed_mps"]}
    cols |= {"yaw_rate_radps": 0.2 - 0.03 * t, "lateral_accel_mps2": 0.5 * t}
    data = write_csv(tmp_path / "log.csv", cols)
    with pytest.raises(InputError, match="not uniformly sampled"):
        load_log(data)
    log = load_log(data, resample_hz=50.0)
    assert log.resampled_hz == 50.0
    assert np.allclose(np.diff(log.time_s), 0.02)
    assert log.time_s[0] == pytest.approx(t[0]) and log.time_s[-1] <= t[-1]
    assert np.allclose(log["yaw_rate_radps"], 0.2 - 0.03 * log.time_s, atol=1e-12)
    assert np.allclose(log["steer_front_rad"], 0.01 * log.time_s, atol=1e-12)
    assert np.all(log["steer_rear_rad"] == 0.0)  # optional column absent: no rear steer


def test_csv_round_trip(tmp_path):
    cols = signals()
    log = load_log(write_csv(tmp_path / "a.csv", cols))
    again = load_log(log.to_csv(tmp_path / "b.csv"))
    for c in cols:
        assert np.array_equal(again[c], cols[c]), c


# --- MCAP with ROS 2 messages ---------------------------------------------------------------

SEP = "=" * 80 + "\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
VEC3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
IMU = (
    "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance\n"
) + SEP.join(["", HEADER, TIME, QUAT, VEC3])
ODOM = (
    "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
) + SEP.join(
    [
        "",
        HEADER,
        TIME,
        "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n",
        "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n"
        "geometry_msgs/Quaternion orientation\n",
        POINT,
        QUAT,
        "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\n"
        "float64[36] covariance\n",
        "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
        VEC3,
    ]
)
ACKERMANN = "std_msgs/Header header\nackermann_msgs/AckermannDrive drive\n" + SEP.join(
    [
        "",
        HEADER,
        TIME,
        "MSG: ackermann_msgs/AckermannDrive\nfloat32 steering_angle\n"
        "float32 steering_angle_velocity\nfloat32 speed\nfloat32 acceleration\nfloat32 jerk\n",
    ]
)
FLOAT64 = "float64 data\n"

TOPIC_MAP = """
rate_hz = 50.0
[columns]
yaw_rate_radps = { topic = "/imu", field = "angular_velocity.z" }
lateral_accel_mps2 = { topic = "/imu", field = "linear_acceleration.y" }
speed_mps = { topic = "/odom", field = "twist.twist.linear.x" }
steer_front_rad = { topic = "/ackermann", field = "drive.steering_angle" }
steer_rear_rad = { topic = "/rear_steer", field = "data" }
"""


def _stamp(t: float) -> dict:
    sec = math.floor(t)
    return {"stamp": {"sec": sec, "nanosec": round((t - sec) * 1e9)}, "frame_id": "base"}


def write_mcap(path: Path, t0: float = 100.0) -> None:
    """Linear-in-time signals on four topics at different rates (exact under interpolation)."""
    from mcap_ros2.writer import Writer

    def vec(x=0.0, y=0.0, z=0.0):
        return {"x": x, "y": y, "z": z}

    with path.open("wb") as fh:
        w = Writer(fh)
        imu = w.register_msgdef("sensor_msgs/Imu", IMU)
        odom = w.register_msgdef("nav_msgs/Odometry", ODOM)
        ack = w.register_msgdef("ackermann_msgs/AckermannDriveStamped", ACKERMANN)
        f64 = w.register_msgdef("std_msgs/Float64", FLOAT64)
        quat = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        for k in range(400):  # IMU at 200 Hz
            t = t0 + 0.005 * k
            s = t - t0
            msg = {
                "header": _stamp(t),
                "orientation": quat,
                "orientation_covariance": [0.0] * 9,
                "angular_velocity": vec(z=0.1 + 0.02 * s),
                "angular_velocity_covariance": [0.0] * 9,
                "linear_acceleration": vec(y=-0.3 + 0.1 * s),
                "linear_acceleration_covariance": [0.0] * 9,
            }
            w.write_message("/imu", imu, msg, log_time=round(t * 1e9))
        for k in range(101):  # odometry at 50 Hz, 1.0 m/s rising slowly
            t = t0 + 0.02 * k
            s = t - t0
            msg = {
                "header": _stamp(t),
                "child_frame_id": "base",
                "pose": {
                    "pose": {"position": vec(x=s), "orientation": quat},
                    "covariance": [0.0] * 36,
                },
                "twist": {
                    "twist": {"linear": vec(x=1.0 + 0.05 * s), "angular": vec()},
                    "covariance": [0.0] * 36,
                },
            }
            w.write_message("/odom", odom, msg, log_time=round(t * 1e9))
        for k in range(81):  # steering at 40 Hz; float32 angle: a value float32 holds exactly
            t = t0 + 0.025 * k
            msg = {
                "header": _stamp(t),
                "drive": {
                    "steering_angle": 0.0625 * (t - t0),
                    "steering_angle_velocity": 0.0,
                    "speed": 1.0,
                    "acceleration": 0.0,
                    "jerk": 0.0,
                },
            }
            w.write_message("/ackermann", ack, msg, log_time=round(t * 1e9))
        for k in range(201):  # rear steer as a bare Float64 (no header: the log time counts)
            t = t0 + 0.01 * k
            w.write_message("/rear_steer", f64, {"data": -0.01 * (t - t0)}, log_time=round(t * 1e9))
        w.finish()


def test_mcap_written_with_the_mcap_writer_round_trips(tmp_path):
    data = tmp_path / "drive.mcap"
    write_mcap(data)
    topic_map = tmp_path / "topics.toml"
    topic_map.write_text(TOPIC_MAP)
    log = load_log(data, topic_map=topic_map)
    t0 = 100.0
    s = log.time_s - t0
    assert log.resampled_hz == 50.0
    # the overlap of the topics is [0, 1.995] s (the IMU ends first): the last 50 Hz instant
    assert s[0] == pytest.approx(0.0, abs=1e-9) and s[-1] == pytest.approx(1.98, abs=1e-9)
    assert np.allclose(np.diff(log.time_s), 0.02)
    assert np.allclose(log["yaw_rate_radps"], 0.1 + 0.02 * s, atol=1e-9)
    assert np.allclose(log["lateral_accel_mps2"], -0.3 + 0.1 * s, atol=1e-9)
    assert np.allclose(log["speed_mps"], 1.0 + 0.05 * s, atol=1e-9)
    assert np.allclose(log["steer_front_rad"], 0.0625 * s, atol=1e-6)
    assert np.allclose(log["steer_rear_rad"], -0.01 * s, atol=1e-9)
    assert not log.has("roll_rad")


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (lambda m: m.replace('field = "data"', 'field = "value"'), "steer_rear_rad", ("no field",)),
        (lambda m: m.replace('"/odom"', '"/odometry"'), "speed_mps", ("no messages",)),
        (lambda m: m.replace("rate_hz = 50.0", ""), "rate_hz", ("must be a number > 0",)),
        (lambda m: m.replace("speed_mps =", "speed_kmh ="), "speed_kmh", ("unit mismatch",)),
        (lambda m: m.replace("[columns]", "[columnz]"), "columnz", ("unknown key",)),
        (
            lambda m: m.replace('field = "angular_velocity.z"', 'field = "angular_velocity"'),
            "yaw_rate_radps",
            ("not a number",),
        ),
        (lambda m: m + "[[", "toml", ("not valid TOML",)),
    ],
)
def test_mcap_topic_map_refusals(tmp_path, capsys, edit, field, words):
    data = tmp_path / "drive.mcap"
    write_mcap(data)
    topic_map = tmp_path / "topics.toml"
    topic_map.write_text(edit(TOPIC_MAP))
    err = refused(capsys, identify_argv(data, "--topic-map", str(topic_map)), tmp_path / "out")
    assert field in err
    for word in words:
        assert word in err, err


def test_truncated_mcap_is_refused(tmp_path, capsys):
    data = tmp_path / "drive.mcap"
    write_mcap(data)
    data.write_bytes(data.read_bytes()[:300])
    topic_map = tmp_path / "topics.toml"
    topic_map.write_text(TOPIC_MAP)
    err = refused(capsys, identify_argv(data, "--topic-map", str(topic_map)), tmp_path / "out")
    assert str(data) in err


def test_csv_file_refusals(tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert "empty file" in refused(capsys, identify_argv(empty), tmp_path / "out")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81time_s\n")
    assert "cannot be read" in refused(capsys, identify_argv(binary), tmp_path / "out")
    no_time = write_csv(tmp_path / "no_time.csv", signals(), {"time_s": "t"})
    err = refused(capsys, identify_argv(no_time), tmp_path / "out")
    assert "time_s: missing column" in err
    cols = signals()
    cols["yaw_rate_radps"][12] = np.inf
    err = refused(capsys, identify_argv(write_csv(tmp_path / "inf.csv", cols)), tmp_path / "out")
    assert "yaw_rate_radps: not finite at sample 12" in err


def test_recording_with_series_on_two_time_bases_needs_resampling(tmp_path, capsys):
    from concic.io.recording import RunRecorder

    cols = signals()
    t = cols["time_s"]
    rec = RunRecorder(tmp_path / "run.rrd", recording_name="two rates")
    rec.send_series(
        {
            "body/motion/yaw_rate_radps": (t, cols["yaw_rate_radps"]),
            "body/motion/lateral_accel_mps2": (t, cols["lateral_accel_mps2"]),
            "speed/forward_mps": (t, cols["speed_mps"]),
            "steering/front_rad": (t[::2], cols["steer_front_rad"][::2]),
        }
    )
    rec.close()
    err = refused(capsys, identify_argv(tmp_path / "run.rrd"), tmp_path / "out")
    assert "steer_front_rad" in err and "another time base" in err and "resample_hz" in err
    log = load_log(tmp_path / "run.rrd", resample_hz=100.0)
    half = (t[::2], cols["steer_front_rad"][::2])  # what the 50 Hz series holds
    assert np.allclose(log["steer_front_rad"], np.interp(log.time_s, *half), atol=1e-12)


@pytest.mark.parametrize(
    "text, field, words",
    [
        ('rate_hz = 50.0\ncolumns = "imu"\n', "columns", ("must be a table",)),
        (
            'rate_hz = 50.0\n[columns]\nyaw_rate = { topic = "/imu", field = "x" }\n',
            "columns.yaw_rate",
            ("unknown column",),
        ),
        (
            'rate_hz = 50.0\n[columns]\nyaw_rate_radps = { topic = "/imu" }\n',
            "columns.yaw_rate_radps",
            ("topic =",),
        ),
        (
            'rate_hz = 50.0\n[columns]\nyaw_rate_radps = { topic = "", field = "x" }\n',
            "columns.yaw_rate_radps",
            ("non-empty",),
        ),
    ],
)
def test_topic_map_shape_refusals(tmp_path, capsys, text, field, words):
    data = tmp_path / "drive.mcap"
    write_mcap(data)
    topic_map = tmp_path / "topics.toml"
    topic_map.write_text(text)
    err = refused(capsys, identify_argv(data, "--topic-map", str(topic_map)), tmp_path / "out")
    assert str(topic_map) in err and field in err
    for word in words:
        assert word in err, err


def test_missing_topic_map_and_missing_ros_extra(tmp_path, capsys, monkeypatch):
    import sys

    data = tmp_path / "drive.mcap"
    write_mcap(data)
    argv = identify_argv(data, "--topic-map", str(tmp_path / "nope.toml"))
    assert "no such file" in refused(capsys, argv, tmp_path / "out")
    topic_map = tmp_path / "topics.toml"
    topic_map.write_text(TOPIC_MAP)
    monkeypatch.setitem(sys.modules, "mcap_ros2.decoder", None)  # as if not installed
    err = refused(capsys, identify_argv(data, "--topic-map", str(topic_map)), tmp_path / "out")
    assert "concic[ros]" in err


def test_a_spreadsheets_csv_forms_read_as_the_plain_one(tmp_path):
    """A byte-order mark ("CSV UTF-8"), '#' comment lines and blank lines (one at the end
    too) give the same log as the plain file; a bad cell is still named by its file row."""
    plain = write_csv(tmp_path / "plain.csv", signals())
    lines = plain.read_text().splitlines()
    odd = tmp_path / "odd.csv"
    text = "\n".join(["# logged by hand", lines[0], *lines[1:50], "", *lines[50:]]) + "\n\n"
    odd.write_bytes(b"\xef\xbb\xbf" + text.encode())
    want, got = load_log(plain), load_log(odd)
    assert np.array_equal(want.time_s, got.time_s)
    for name in want.columns:
        assert np.array_equal(want[name], got[name]), name
    # the 11th data row sits on file row 13 here (a comment and the header above it)
    bad = text.splitlines()
    cells = bad[12].split(",")
    cells[list(signals()).index("speed_mps")] = "fast"
    bad[12] = ",".join(cells)
    odd.write_text("\n".join(bad) + "\n")
    with pytest.raises(InputError, match="row 13: not a number"):
        load_log(odd)
