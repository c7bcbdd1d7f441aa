"""Rerun recordings of a run: one ``.rrd`` per run on the ``sim_time`` timeline.

Logging every physics step with ``rr.log`` costs 160-500 us a step
(tyre-forces-notes.md), so the runner keeps its arrays in numpy and hands the
recorder large blocks, which it sends with ``send_columns``. The file is
written as the run goes, so an interrupted or diverged run still leaves a
readable recording.

Where the cost of recording the 45 s demo (45k physics steps, 17 MB) goes
(bench/bench_recording.py, perf): about 25-35 ms of main-thread CPU (set-up
and blueprint ~7 ms; ``send_columns`` ~11 ms, mostly rerun generating a row id
per row; filling the blocks ~6 ms; 3D frames ~5 ms) and 45-60 ms in rerun's
file-writer thread, which LZ4-compresses and writes every byte (lz4_flex alone
~27 ms: float64 samples do not compress, but are compressed anyway). The
columns are therefore built straight as arrow arrays (``scalar_rows``,
``vector_rows``), equal to what rerun's ``Scalars.columns``/``Transform3D.columns``
build but without their per-call copies and Python offset arithmetic (which
cost as much as the send itself), and each entity holds every channel of its
group so the per-row overhead (row id, time, offset) is paid once per group.

Entity layout (also what ``read_series`` returns):

- ``series/<entity>``: a row of scalars per time at physics (or control) rate,
  named by a static ``SeriesLines``, e.g. ``series/errors`` (offset_m,
  heading_error_rad), ``series/errors/measured`` (control rate),
  ``series/tyres/wheel_load_n`` (one channel per wheel). ``read_series`` gives
  them back as ``{"errors/offset_m": (time_s, values), ...}``.
- ``world/path`` (static line), ``world/trace`` (one point per 3D frame),
  ``world/vehicle`` (pose), ``world/vehicle/body`` (roll) and
  ``world/vehicle/wheels/<wheel>`` (steer or caster swivel) with static
  geometry children.
- ``meta/scenario``, ``meta/vehicle``, ``meta/provenance``: static text.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TIMELINE = "sim_time"
SERIES_ROOT = "series"


def _quat_z(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations about Z."""
    half = 0.5 * np.asarray(angle, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def _quat_x(angle: np.ndarray) -> np.ndarray:
    half = 0.5 * np.asarray(angle, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([np.sin(half), zeros, zeros, np.cos(half)], axis=-1)


@dataclass(frozen=True)
class WheelPart:
    name: str
    x_m: float
    y_m: float
    radius_m: float
    width_m: float
    steer_signal: str | None  # "front_steer_rad" / "rear_steer_rad" or None
    caster: bool
    trail_m: float = 0.0


@dataclass(frozen=True)
class VehicleGeometry:
    """What the 3D view draws: a body box and the wheels, in the body frame.

    Built from the MuJoCo model's geoms when the plant offers them
    (``plant.geometry()``), otherwise from the ``Vehicle`` parameters.
    """

    body_size_m: tuple[float, float, float]
    body_center_m: tuple[float, float, float]
    roll_axis_height_m: float
    wheels: tuple[WheelPart, ...]

    @classmethod
    def from_vehicle(cls, vehicle) -> VehicleGeometry:
        clearance = 0.5 * vehicle.wheel_radius_m
        roll_axis_z = max(0.0, vehicle.cg_height_m - vehicle.roll_arm_m)
        centre_z = clearance + 0.5 * vehicle.body_height_m - roll_axis_z
        wheels = []
        for w in vehicle.wheels():
            signal = None
            if w.steered is not None:
                signal = f"{w.steered.value}_steer_rad"
            wheels.append(
                WheelPart(
                    name=w.name,
                    x_m=w.x_m,
                    y_m=w.y_m,
                    radius_m=w.radius_m,
                    width_m=0.4 * w.radius_m,
                    steer_signal=signal,
                    caster=w.caster,
                    trail_m=vehicle.caster_trail_m if w.caster else 0.0,
                )
            )
        return cls(
            body_size_m=(vehicle.body_length_m, vehicle.body_width_m, vehicle.body_height_m),
            body_center_m=(0.0, 0.0, centre_z),
            roll_axis_height_m=roll_axis_z,
            wheels=tuple(wheels),
        )


def geometry_from_mujoco(model, vehicle) -> VehicleGeometry | None:
    """The 3D geometry of a compiled MuJoCo vehicle: the shell box, each ``<wheel>_tyre``
    cylinder, steer or swivel axes and caster trails, at the model's reference pose.

    Returns None when the model does not follow the naming of ``models/`` (a
    ``base`` body, a ``shell`` box, a ``roll`` joint, ``<wheel>_tyre`` geoms).
    """
    import mujoco

    def ident(kind, name: str) -> int:
        return mujoco.mj_name2id(model, kind, name)

    geom, body, joint = (
        mujoco.mjtObj.mjOBJ_GEOM,
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_JOINT,
    )
    base, shell, roll = ident(body, "base"), ident(geom, "shell"), ident(joint, "roll")
    tyres = {w.name: ident(geom, f"{w.name}_tyre") for w in vehicle.wheels()}
    if min(base, shell, roll, *tyres.values()) < 0:
        return None
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # qpos0: upright, unrolled, wheels straight
    origin = data.xpos[base].copy()
    ground_z = min(
        data.geom_xpos[g][2] - model.geom_size[g][0] for g in tyres.values()
    )  # a tyre cylinder's size is (radius, half width)
    roll_z = data.xanchor[roll][2]
    wheels = []
    for w in vehicle.wheels():
        g = tyres[w.name]
        wheel_body = model.geom_bodyid[g]
        axis_body = model.body_parentid[wheel_body]  # the steering unit or caster fork
        axis = data.xpos[axis_body] - origin
        centre = data.geom_xpos[g] - origin
        wheels.append(
            WheelPart(
                name=w.name,
                x_m=float(axis[0]),
                y_m=float(axis[1]),
                radius_m=float(model.geom_size[g][0]),
                width_m=float(2.0 * model.geom_size[g][1]),
                steer_signal=None if w.steered is None else f"{w.steered.value}_steer_rad",
                caster=w.caster,
                trail_m=float(axis[0] - centre[0]) if w.caster else 0.0,
            )
        )
    centre = data.geom_xpos[shell] - origin
    return VehicleGeometry(
        body_size_m=tuple(float(2.0 * h) for h in model.geom_size[shell]),
        body_center_m=(
            float(centre[0]),
            float(centre[1]),
            float(data.geom_xpos[shell][2] - roll_z),
        ),
        roll_axis_height_m=float(roll_z - ground_z),
        wheels=tuple(wheels),
    )


def scalar_rows(descriptor, block: np.ndarray, offsets_cache: dict) -> _ListColumn:
    """A component column of one list of ``block.shape[1]`` scalars per row.

    Built straight as an arrow list array over the block's memory: rerun's
    ``Scalars.columns(...).partition(...)`` copies the values twice more and
    derives the same offsets from per-row lengths in Python on every call.
    ``offsets_cache`` keeps the offsets of each block shape across calls.
    """
    import pyarrow as pa

    rows, width = block.shape
    offsets = offsets_cache.get((rows, width))
    if offsets is None:
        offsets = pa.array(np.arange(0, (rows + 1) * width, width, dtype=np.int32))
        offsets_cache[(rows, width)] = offsets
    values = pa.array(block.reshape(-1))  # a view: C-contiguous float64, no copy
    return _ListColumn(descriptor, pa.ListArray.from_arrays(offsets, values))


def vector_rows(descriptor, values: np.ndarray) -> _ListColumn:
    """One fixed-size float32 vector per row (translations, quaternions, positions), the
    arrow type rerun's ``Transform3D.columns`` / ``Points3D.columns`` build, without their
    per-call conversions."""
    import pyarrow as pa

    rows, width = values.shape
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    item = pa.list_(pa.field("item", pa.float32(), nullable=False), width)
    vectors = pa.FixedSizeListArray.from_arrays(flat, type=item)
    offsets = pa.array(np.arange(rows + 1, dtype=np.int32))
    return _ListColumn(descriptor, pa.ListArray.from_arrays(offsets, vectors))


@dataclass(frozen=True)
class _ListColumn:
    """A ready arrow column for ``send_columns`` (rerun's ``ComponentBatchLike`` protocol)."""

    descriptor: object
    array: object

    def component_descriptor(self):
        return self.descriptor

    def as_arrow_array(self):
        return self.array


class RunRecorder:
    """Buffers a run's arrays and streams them to ``run.rrd`` with ``send_columns``."""

    def __init__(
        self,
        rrd_path: str | Path,
        *,
        recording_name: str,
        geometry: VehicleGeometry | None = None,
        record_3d_hz: float = 50.0,
        recording_id: str | None = None,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self.path = Path(rrd_path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("concic", recording_id=recording_id or recording_name)
        self.rec.save(str(self.path), default_blueprint=_blueprint(geometry))
        self.rec.send_recording_name(recording_name)
        self.geometry = geometry
        self.frame_period_s = 1.0 / record_3d_hz
        self._last_slot = -1.0
        self._channels: dict[str, tuple[str, ...]] = {}
        self._offset_cache: dict[tuple[int, int], object] = {}  # arrow offsets by shape
        self._closed = False
        if geometry is not None:
            self._log_geometry(geometry)

    # --- static -----------------------------------------------------------------
    def log_text(self, entity: str, text: str, markdown: bool = False) -> None:
        media = self._rr.MediaType.MARKDOWN if markdown else self._rr.MediaType.TEXT
        self.rec.log(entity, self._rr.TextDocument(text, media_type=media), static=True)

    def log_path(self, xy: np.ndarray) -> None:
        xyz = np.column_stack([xy, np.full(len(xy), 0.002)])
        self.rec.log(
            "world/path",
            self._rr.LineStrips3D([xyz], colors=[(90, 160, 255)], radii=0.01),
            static=True,
        )

    def _log_geometry(self, geo: VehicleGeometry) -> None:
        rr = self._rr
        self.rec.log(
            "world/vehicle/body/box",
            rr.Boxes3D(
                centers=[geo.body_center_m],
                half_sizes=[tuple(0.5 * s for s in geo.body_size_m)],
                colors=[(200, 200, 210, 120)],
                fill_mode="solid",
            ),
            static=True,
        )
        for w in geo.wheels:
            base = f"world/vehicle/wheels/{w.name}"
            self.rec.log(
                f"{base}/tyre",
                rr.Transform3D(
                    translation=(-w.trail_m, 0.0, 0.0),
                    rotation=rr.RotationAxisAngle(axis=(1.0, 0.0, 0.0), degrees=90.0),
                ),
                static=True,
            )
            self.rec.log(
                f"{base}/tyre",
                rr.Cylinders3D(
                    lengths=[w.width_m],
                    radii=[w.radius_m],
                    colors=[(40, 40, 40) if not w.caster else (120, 90, 60)],
                    fill_mode="solid",
                ),
                static=True,
            )

    # --- time series --------------------------------------------------------------
    def send_series(self, series: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Send one block of scalar series ``{"<entity>/<channel>": (time_s, values)}``.

        The channels of one entity (same parent path, same time base) go out as
        one ``send_columns`` call with a row of scalars per time: per-row
        overhead (row id, time) is paid once per entity, not once per channel,
        which halves the recording's CPU cost and size. Call it with large
        blocks (seconds of simulated time): each call has a fixed cost per entity.
        """
        rr = self._rr
        groups: dict[str, tuple[np.ndarray, list[str], list[np.ndarray]]] = {}
        for key, (times_s, values) in series.items():
            entity, _, channel = key.rpartition("/")
            if entity in groups:
                t_ref, channels, columns = groups[entity]
                if len(t_ref) != len(times_s):
                    raise ValueError(f"{key}: channels of {entity} must share one time base")
            else:
                channels, columns = [], []
                groups[entity] = (times_s, channels, columns)
            channels.append(channel)
            columns.append(np.asarray(values, dtype=float))
        descriptor = rr.Scalars.descriptor_scalars()
        time_columns: dict[int, object] = {}  # one arrow time column per time base
        for entity, (times_s, channels, columns) in groups.items():
            n = len(times_s)
            if n == 0:
                continue
            path = f"{SERIES_ROOT}/{entity}"
            known = self._channels.get(path)
            if known is None:
                self._channels[path] = tuple(channels)
                # the legend names, and what read_series splits the rows by
                self.rec.log(path, self._rr.SeriesLines(names=channels), static=True)
            elif known != tuple(channels):
                raise ValueError(f"{path}: channels changed from {known} to {tuple(channels)}")
            index = time_columns.get(id(times_s))
            if index is None:
                seconds = np.asarray(times_s, dtype=float)
                index = time_columns[id(times_s)] = rr.TimeColumn(TIMELINE, duration=seconds)
            block = np.empty((n, len(columns)))
            for j, column in enumerate(columns):
                block[:, j] = column
            self.rec.send_columns(
                path, indexes=[index], columns=[scalar_rows(descriptor, block, self._offset_cache)]
            )

    def send_frames(self, times_s: np.ndarray, signals: np.ndarray, names: Sequence[str]) -> None:
        """Send 3D frames, decimated to ``record_3d_hz``, from a block of plant signals."""
        if self.geometry is None or len(times_s) == 0:
            return
        times_s = np.asarray(times_s, dtype=float)
        slot = np.floor(times_s / self.frame_period_s + 1e-9)
        keep = np.concatenate([[slot[0] > self._last_slot], slot[1:] > slot[:-1]])
        if not np.any(keep):
            return
        self._last_slot = float(slot[-1])
        self._send_frames(times_s[keep], np.asarray(signals)[keep], list(names))

    def _send_frames(self, t: np.ndarray, rows: np.ndarray, names: list[str]) -> None:
        rr = self._rr
        col = {n: i for i, n in enumerate(names)}

        def sig(name: str) -> np.ndarray:
            return rows[:, col[name]] if name in col else np.zeros(len(rows))

        index = [rr.TimeColumn(TIMELINE, duration=t)]
        tf, points = rr.Transform3D, rr.Points3D

        def transform(entity: str, translation: np.ndarray, quaternion: np.ndarray) -> None:
            self.rec.send_columns(
                entity,
                indexes=index,
                columns=[
                    vector_rows(tf.descriptor_translation(), translation),
                    vector_rows(tf.descriptor_quaternion(), quaternion),
                ],
            )

        x, y, yaw = sig("x_m"), sig("y_m"), sig("yaw_rad")
        translation = np.column_stack([x, y, np.zeros_like(x)])
        transform("world/vehicle", translation, _quat_z(yaw))
        # a new array, not an edit: rerun may still be encoding what it was handed
        trace = translation + np.array([0.0, 0.0, 0.004])  # just above the path line
        self.rec.send_columns(
            "world/trace",
            indexes=index,
            columns=[vector_rows(points.descriptor_positions(), trace)],
        )
        geo = self.geometry
        assert geo is not None
        # phi > 0 leans the body toward +W (equations.md): a negative rotation about +U.
        roll_axis = np.broadcast_to([0.0, 0.0, geo.roll_axis_height_m], (len(t), 3))
        transform("world/vehicle/body", roll_axis, _quat_x(-sig("roll_rad")))
        u, w, omega = sig("forward_speed_mps"), sig("lateral_speed_mps"), sig("yaw_rate_radps")
        for wheel in geo.wheels:
            if wheel.steer_signal is not None:
                angle = sig(wheel.steer_signal)
            elif wheel.caster:
                # a trailing caster points along its contact's velocity
                moving = np.hypot(u - wheel.y_m * omega, w + wheel.x_m * omega) > 1e-3
                angle = np.where(
                    moving, np.arctan2(w + wheel.x_m * omega, u - wheel.y_m * omega), 0.0
                )
            else:
                angle = np.zeros(len(t))
            pos = np.broadcast_to([wheel.x_m, wheel.y_m, wheel.radius_m], (len(t), 3))
            transform(f"world/vehicle/wheels/{wheel.name}", pos, _quat_z(angle))

    def close(self) -> None:
        if self._closed:
            return
        self.rec.flush()
        self.rec.disconnect()
        self._closed = True


def _blueprint(geometry: VehicleGeometry | None):
    import rerun.blueprint as rrb

    upto_now = rrb.VisibleTimeRange(
        TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    s = SERIES_ROOT
    plots = rrb.Vertical(
        rrb.TimeSeriesView(name="path errors", origin=f"/{s}/errors"),
        rrb.TimeSeriesView(name="steering", origin=f"/{s}/steering"),
        rrb.Tabs(
            rrb.TimeSeriesView(name="tyre load", origin=f"/{s}/tyres/wheel_load_n"),
            rrb.TimeSeriesView(name="slip angle", origin=f"/{s}/tyres/slip_angle_rad"),
            rrb.TimeSeriesView(name="lateral force", origin=f"/{s}/tyres/lateral_force_n"),
            rrb.TimeSeriesView(name="speed", origin=f"/{s}/speed"),
            rrb.TimeSeriesView(name="roll", origin=f"/{s}/body/roll"),
            rrb.TimeSeriesView(name="yaw rate, lateral accel", origin=f"/{s}/body/motion"),
        ),
    )
    scene = rrb.Spatial3DView(name="vehicle", origin="/world", time_ranges=[upto_now])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                scene,
                rrb.TextDocumentView(name="scenario", origin="/meta/scenario"),
                row_shares=[3, 1],
            ),
            plots,
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


# --- reading back ------------------------------------------------------------------


def read_series(rrd_path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar series in a recording: ``{"<entity>/<channel>": (time_s, values)}``.

    Read through rerun's own chunk API (``rerun.chunk.RrdReader``): what the
    file holds, not what the writer meant to write. An entity's rows are split
    into channels by its static ``SeriesLines`` names.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    names: dict[str, list[str]] = {}
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    prefix = f"/{SERIES_ROOT}/"
    for chunk in RrdReader(str(rrd_path)).stream():
        entity = chunk.entity_path
        if not entity.startswith(prefix):
            continue
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        if chunk.is_static:
            if "SeriesLines:names" in cols:
                names[entity] = batch.column(cols.index("SeriesLines:names"))[0].as_py()
            continue
        if TIMELINE not in cols or "Scalars:scalars" not in cols:
            continue
        t_ns = batch.column(cols.index(TIMELINE)).cast(pa.int64()).to_numpy(zero_copy_only=False)
        scalars = batch.column(cols.index("Scalars:scalars"))
        width = len(scalars[0]) if len(scalars) else 0
        lengths = np.diff(scalars.offsets.to_numpy(zero_copy_only=False))
        if np.any(lengths != width):
            raise ValueError(f"{entity}: rows of different widths")
        values = scalars.flatten().to_numpy(zero_copy_only=False).reshape(len(t_ns), width)
        parts.setdefault(entity, []).append((t_ns, values))
    out = {}
    for entity, blocks in parts.items():
        t_ns = np.concatenate([b[0] for b in blocks])
        values = np.concatenate([b[1] for b in blocks])
        order = np.argsort(t_ns, kind="stable")
        channels = names.get(entity) or [str(i) for i in range(values.shape[1])]
        if len(channels) != values.shape[1]:
            raise ValueError(f"{entity}: {len(channels)} names for {values.shape[1]} scalars")
        base = entity[len(prefix) :]
        for j, channel in enumerate(channels):
            out[f"{base}/{channel}"] = (t_ns[order] * 1e-9, values[order, j])
    return out


def read_static_text(rrd_path: str | Path, entity: str) -> str | None:
    """The text of a static ``TextDocument`` (e.g. ``meta/scenario``), or None."""
    from rerun.chunk import RrdReader

    for chunk in RrdReader(str(rrd_path)).stream():
        if chunk.entity_path != f"/{entity.strip('/')}":
            continue
        batch = chunk.to_record_batch()
        if "TextDocument:text" in batch.schema.names:
            col = batch.column(batch.schema.names.index("TextDocument:text"))
            return col.flatten()[0].as_py()
    return None
