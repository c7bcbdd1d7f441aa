"""Measured vehicle logs in: a CSV, a concic run folder or ``.rrd``, or an MCAP file of ROS 2
messages; checked, and resampled only when asked.

Every source becomes a ``VehicleLog``: one uniform time grid and the columns of
``COLUMNS`` (units in the names). Required: ``time_s``, ``steer_front_rad``,
``speed_mps``, ``yaw_rate_radps``, ``lateral_accel_mps2``; optional:
``steer_rear_rad`` (0 when absent), ``roll_rad``, ``x_m``, ``y_m``, ``yaw_rad``.

Refused in one line naming the file and the column (``InputError``): a missing
required column, a column given in other units (``yaw_rate_degps`` where
``yaw_rate_radps`` is expected, or a ``_rad`` column whose values exceed pi/2,
degrees by the look of them), a value that is not a number, NaN or infinite,
time that does not increase, too few samples, and a non-uniform grid unless
``resample_hz`` is given. Resampling (linear interpolation onto a grid at
``resample_hz`` over the logged span) is explicit and still refuses a gap
longer than ``max_gap_s``: interpolation would invent the motion inside it.

The MCAP map (TOML) names, per column, the topic and the message field (dotted,
e.g. ``angular_velocity.z``) that carries it, and the resampling rate (topics
arrive at their own rates, so an MCAP log is always resampled)::

    rate_hz = 100.0
    [columns]
    yaw_rate_radps = { topic = "/imu", field = "angular_velocity.z" }
    lateral_accel_mps2 = { topic = "/imu", field = "linear_acceleration.y" }
    speed_mps = { topic = "/odom", field = "twist.twist.linear.x" }
    steer_front_rad = { topic = "/cmd_ackermann", field = "drive.steering_angle" }
    steer_rear_rad = { topic = "/rear_steer", field = "data" }  # std_msgs/Float64

Each message's time is its ``header.stamp`` when it has one, else the MCAP log time.
"""

from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError

REQUIRED = ("steer_front_rad", "speed_mps", "yaw_rate_radps", "lateral_accel_mps2")
OPTIONAL = ("steer_rear_rad", "roll_rad", "x_m", "y_m", "yaw_rad")
COLUMNS = ("time_s", *REQUIRED, *OPTIONAL)
# Angles a vehicle's steering or body cannot exceed: larger numbers are degrees.
ANGLE_LIMIT_RAD = {"steer_front_rad": math.pi / 2, "steer_rear_rad": math.pi / 2}
ANGLE_LIMIT_RAD["roll_rad"] = math.pi / 2
MIN_SAMPLES = 20
UNIFORM_TOLERANCE = 0.01  # relative spread of the sample interval still called uniform
DEFAULT_MAX_GAP_S = 0.1

# recording series (concic.run.series layout) -> log column
RUN_SERIES = {
    "steering/front_rad": "steer_front_rad",
    "steering/rear_rad": "steer_rear_rad",
    "speed/forward_mps": "speed_mps",
    "body/motion/yaw_rate_radps": "yaw_rate_radps",
    "body/motion/lateral_accel_mps2": "lateral_accel_mps2",
    "body/roll/roll_rad": "roll_rad",
    "body/pose/x_m": "x_m",
    "body/pose/y_m": "y_m",
    "body/pose/yaw_rad": "yaw_rad",
}
# a column's quantity -> unit suffixes in other units (recognised, refused with the right name)
_OTHER_UNITS = {
    "time": ("ms", "us", "ns", "min"),
    "steer_front": ("deg", "mrad"),
    "steer_rear": ("deg", "mrad"),
    "speed": ("kmh", "kph", "mph", "kn"),
    "yaw_rate": ("degps", "dps", "rpm"),
    "lateral_accel": ("g", "gs"),
    "roll": ("deg", "mrad"),
    "x": ("mm", "cm", "km"),
    "y": ("mm", "cm", "km"),
    "yaw": ("deg",),
}


@dataclass(frozen=True)
class VehicleLog:
    """A checked log on a uniform grid: ``columns`` maps ``COLUMNS`` names to arrays."""

    source: str
    time_s: np.ndarray
    columns: dict[str, np.ndarray]
    resampled_hz: float | None = None

    def has(self, name: str) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time_s":
            return self.time_s
        if name == "steer_rear_rad" and name not in self.columns:
            return np.zeros_like(self.time_s)
        return self.columns[name]

    @property
    def dt_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    def to_csv(self, path: str | Path) -> Path:
        """The log in the documented CSV layout (what ``load_log`` reads back)."""
        path = Path(path)
        names = ["time_s", *(c for c in COLUMNS[1:] if c in self.columns)]
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for k in range(len(self.time_s)):
                w.writerow([repr(float(self[c][k])) for c in names])
        return path


def load_log(
    path: str | Path,
    *,
    topic_map: str | Path | None = None,
    resample_hz: float | None = None,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> VehicleLog:
    """Read and check a log: CSV, concic run folder or ``.rrd``, or MCAP (with ``topic_map``)."""
    path = Path(path)
    source = str(path)
    if resample_hz is not None and not (math.isfinite(resample_hz) and resample_hz > 0):
        raise InputError(source, "resample_hz", f"must be a finite number > 0, got {resample_hz!r}")
    if not (math.isfinite(max_gap_s) and max_gap_s > 0):
        raise InputError(source, "max_gap_s", f"must be a finite number > 0, got {max_gap_s!r}")
    if not path.exists():
        raise InputError(source, "file", "no such file or folder")
    if path.is_dir():
        rrd = path / "run.rrd"
        if not rrd.is_file():
            raise InputError(source, "file", "a run folder must hold run.rrd")
        raw = read_rrd(rrd)
        source = str(rrd)
    elif path.suffix == ".rrd":
        raw = read_rrd(path)
    elif path.suffix == ".mcap":
        if topic_map is None:
            raise InputError(source, "topic_map", "an MCAP log needs a TOML topic map")
        raw, map_rate_hz = read_mcap(path, topic_map)
        # topics arrive at their own rates: an MCAP log is always resampled
        resample_hz = map_rate_hz if resample_hz is None else resample_hz
    elif path.suffix == ".csv":
        raw = read_csv(path)
    else:
        raise InputError(source, "file", "must be a .csv, .rrd, .mcap file or a run folder")
    return check_log(source, raw, resample_hz=resample_hz, max_gap_s=max_gap_s)


# --- readers: name -> (time_s, values) ---------------------------------------------------


Raw = dict[str, tuple[np.ndarray, np.ndarray]]


def read_csv(path: Path) -> Raw:
    """The documented CSV layout: a header, one row per sample; other columns are ignored."""
    source = str(path)
    try:
        # utf-8-sig: a spreadsheet's "CSV UTF-8" starts with a byte-order mark, which would
        # otherwise become part of the first column's name
        with path.open(newline="", encoding="utf-8-sig") as fh:
            lines = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(source, "file", f"cannot be read ({err})") from None
    # blank lines (a trailing newline too many) and '#' comment lines carry no sample; the
    # row numbers in refusals stay the file's
    numbered = [
        (k + 1, row)
        for k, row in enumerate(lines)
        if any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#")
    ]
    line_of = [k for k, _ in numbered]
    rows = [row for _, row in numbered]
    if not rows:
        raise InputError(source, "header", "empty file: the first row must name the columns")
    header = [h.strip() for h in rows[0]]
    check_units(source, header)
    if "time_s" not in header:
        raise InputError(
            source, "time_s", "missing column; required: time_s, " + ", ".join(REQUIRED)
        )
    wanted = [c for c in COLUMNS if c in header]
    index = {c: header.index(c) for c in wanted}
    data = {c: np.empty(len(rows) - 1) for c in wanted}
    for k, row in enumerate(rows[1:]):
        for c in wanted:
            cell = row[index[c]].strip() if index[c] < len(row) else ""
            try:
                data[c][k] = float(cell)
            except ValueError:
                line = line_of[k + 1]
                raise InputError(source, c, f"row {line}: not a number ({cell!r})") from None
    t = data.pop("time_s")
    return {c: (t, v) for c, v in data.items()}


def read_rrd(path: Path) -> Raw:
    """The body series of a concic recording (``concic run`` or ``concic excite``)."""
    from concic.io.recording import read_series

    try:
        series = read_series(path)
    except (OSError, ValueError, RuntimeError) as err:
        raise InputError(str(path), "file", f"not a readable recording ({err})") from None
    return {col: series[key] for key, col in RUN_SERIES.items() if key in series}


def read_mcap(path: Path, topic_map: str | Path) -> tuple[Raw, float]:
    """Columns from ROS 2 messages (CDR) in an MCAP file, as the topic map names them, and
    the map's resampling rate."""
    spec, rate_hz = read_topic_map(Path(topic_map))
    try:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        raise InputError(
            str(path), "file", "reading MCAP needs the ros extra: pip install 'concic[ros]'"
        ) from None
    topics = {topic for topic, _ in spec.values()}
    samples: dict[str, tuple[list[float], list[float]]] = {c: ([], []) for c in spec}
    source = str(path)
    try:
        with path.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, ros in reader.iter_decoded_messages(topics=topics):
                stamp = _stamp(ros, message.log_time)
                for col, (topic, field) in spec.items():
                    if topic != channel.topic:
                        continue
                    samples[col][0].append(stamp)
                    samples[col][1].append(_field(ros, field, source, col, topic))
    except InputError:
        raise
    except Exception as err:  # the mcap reader's own errors: a truncated or foreign file
        raise InputError(source, "file", f"not a readable MCAP file ({err})") from None
    out: Raw = {}
    for col, (ts, vs) in samples.items():
        if not ts:
            raise InputError(source, col, f"no messages on topic {spec[col][0]!r}")
        order = np.argsort(np.asarray(ts), kind="stable")
        out[col] = (np.asarray(ts)[order], np.asarray(vs, dtype=float)[order])
    return out, rate_hz


def read_topic_map(path: Path) -> tuple[dict[str, tuple[str, str]], float]:
    """``{column: (topic, field)}`` and the resampling rate from the TOML topic map."""
    source = str(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(source, "file", "no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise InputError(source, "toml", f"not valid TOML ({err})") from None
    unknown = sorted(set(data) - {"rate_hz", "columns"})
    if unknown:
        raise InputError(source, unknown[0], "unknown key; allowed: rate_hz, columns")
    rate = data.get("rate_hz")
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
        raise InputError(source, "rate_hz", f"must be a number > 0 (Hz), got {rate!r}")
    columns = data.get("columns")
    if not isinstance(columns, dict):
        raise InputError(source, "columns", "must be a table of column = {topic, field}")
    check_units(source, list(columns))
    spec = {}
    for col, entry in columns.items():
        if col not in COLUMNS[1:]:
            raise InputError(
                source, f"columns.{col}", "unknown column; allowed: " + ", ".join(COLUMNS[1:])
            )
        if not isinstance(entry, dict) or set(entry) != {"topic", "field"}:
            raise InputError(source, f"columns.{col}", 'must be {topic = "...", field = "..."}')
        if not all(isinstance(entry[k], str) and entry[k] for k in ("topic", "field")):
            raise InputError(source, f"columns.{col}", "topic and field must be non-empty strings")
        spec[col] = (entry["topic"], entry["field"])
    return spec, float(rate)


def _stamp(ros: Any, log_time_ns: int) -> float:
    header = getattr(ros, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is not None:
        return float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return 1e-9 * float(log_time_ns)


def _field(ros: Any, dotted: str, source: str, col: str, topic: str) -> float:
    value = ros
    for part in dotted.split("."):
        if not hasattr(value, part):
            raise InputError(source, col, f"topic {topic!r} has no field {dotted!r}")
        value = getattr(value, part)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(source, col, f"field {dotted!r} of {topic!r} is not a number")
    return float(value)


# --- checks --------------------------------------------------------------------------------


def check_units(source: str, names: list[str]) -> None:
    """Refuse a column given in other units than the documented one."""
    for name in names:
        quantity, _, unit = name.rpartition("_")
        if unit in _OTHER_UNITS.get(quantity, ()):
            expected = next(c for c in COLUMNS if c.rpartition("_")[0] == quantity)
            raise InputError(
                source, name, f"unit mismatch: give the column as {expected} (SI units)"
            )


def check_log(
    source: str,
    raw: Raw,
    *,
    resample_hz: float | None = None,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> VehicleLog:
    """One grid for every column, each checked; see the module docstring for the refusals."""
    missing = [c for c in REQUIRED if c not in raw]
    if missing:
        raise InputError(source, missing[0], "missing column; required: " + ", ".join(REQUIRED))
    for col, (t, v) in raw.items():
        for label, arr in (("time_s", t), (col, v)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                what = "NaN" if np.isnan(arr[bad[0]]) else "not finite"
                raise InputError(source, label, f"{what} at sample {bad[0]} (of {arr.size})")
        if t.size < MIN_SAMPLES:
            raise InputError(source, col, f"only {t.size} samples; need at least {MIN_SAMPLES}")
        step = np.diff(t)
        back = np.flatnonzero(step <= 0)
        if back.size:
            k = int(back[0]) + 1
            raise InputError(
                source,
                "time_s",
                f"not increasing at sample {k} ({float(t[k - 1])!r} then {float(t[k])!r} s)",
            )
        limit = ANGLE_LIMIT_RAD.get(col)
        if limit is not None and np.max(np.abs(v)) > limit:
            raise InputError(
                source,
                col,
                f"unit mismatch: |value| reaches {np.max(np.abs(v)):.4g}, beyond pi/2 rad "
                "(degrees in a _rad column?)",
            )
    t_ref = raw["yaw_rate_radps"][0]
    grid = t_ref
    if resample_hz is None:
        for col, (t, _) in raw.items():
            if t.shape != t_ref.shape or not np.array_equal(t, t_ref):
                raise InputError(
                    source, col, "on another time base than yaw_rate_radps; give resample_hz"
                )
        step = np.diff(t_ref)
        med = float(np.median(step))
        worst = int(np.argmax(np.abs(step - med)))
        if abs(step[worst] - med) > UNIFORM_TOLERANCE * med:
            raise InputError(
                source,
                "time_s",
                f"not uniformly sampled (interval {step[worst]:.6g} s at t = {t_ref[worst]:.6g} s,"
                f" median {med:.6g} s); give resample_hz to resample explicitly",
            )
        columns = {c: v.copy() for c, (_, v) in raw.items()}
    else:
        for col, (t, _) in raw.items():
            gaps = np.diff(t)
            k = int(np.argmax(gaps))
            if gaps[k] > max_gap_s:
                raise InputError(
                    source,
                    col,
                    f"gap of {gaps[k]:.6g} s at t = {t[k]:.6g} s, longer than max_gap_s = "
                    f"{max_gap_s:g} s: not resampled across",
                )
        start = max(float(t[0]) for t, _ in raw.values())
        end = min(float(t[-1]) for t, _ in raw.values())
        n = math.floor((end - start) * resample_hz + 1e-9) + 1
        if n < MIN_SAMPLES:
            raise InputError(source, "time_s", f"the columns overlap for {end - start:.4g} s only")
        grid = start + np.arange(n) / resample_hz
        columns = {c: np.interp(grid, t, v) for c, (t, v) in raw.items()}
    return VehicleLog(source, np.asarray(grid, dtype=float), columns, resample_hz)
