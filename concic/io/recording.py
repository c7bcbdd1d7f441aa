"""Rerun recordings of a run: one ``.rrd`` per run on the ``sim_time`` timeline.

Logging every physics step with ``rr.log`` costs 160-500 us a step
(tyre-forces-notes.md), so the runner keeps its arrays in numpy and hands the
recorder large blocks, which it sends with ``send_columns``. The file is
written as the run goes, so an interrupted or diverged run still leaves a
readable recording.

Where the cost of recording the 45 s demo (45k physics steps, 19 MB) goes
(bench/bench_recording.py, perf): rerun generating a row id per row and
chunking in ``send_columns`` (~16 ms), building the arrow columns and the 3D
frames' arrays (~15 ms), the set-up and default layout (~10 ms), and 50-100 ms
in rerun's file-writer thread, which LZ4-compresses and writes every byte
(lz4_flex alone ~30 ms: float64 samples do not compress, but are compressed
anyway; rerun 0.41 has no setting for it). The columns are built straight as
arrow arrays (``scalar_rows``, ``vector_rows``), equal to what rerun's
``Scalars.columns``/``Transform3D.columns`` build but without their per-call
copies and Python offset arithmetic, and each entity holds every channel of its
group so the per-row overhead (row id, time, offset) is paid once per group.

All of rerun's work runs on one worker thread (``concic.io.background``), in
the order it was asked for: the caller's thread only checks what it is given
and copies it (the worker runs after the caller has moved on and reused its
arrays), so on a machine with a free core the sends overlap the simulation
(``send_columns`` and the big copies inside it release the GIL). ``sync`` and
``close`` wait for the worker; a failure in it is raised there, in the
caller's thread.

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

from concic.io.background import BackgroundCalls
from concic.io.rrd_file import open_reader, readable_rrd

TIMELINE = "sim_time"
SERIES_ROOT = "series"
# display-only series, outside SERIES_ROOT so read_series returns the run's arrays only
STEER_LIMIT_ENTITY = "plots/steering/limits"


def _quat_z(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations about Z."""
    half = 0.5 * np.asarray(angle, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def _quat_y(angle: np.ndarray) -> np.ndarray:
    half = 0.5 * np.asarray(angle, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, np.sin(half), zeros, np.cos(half)], axis=-1)


# tyre force arrows: newtons per metre of arrow (CONCIC III on a 3 m loop at 1 m/s: ~25 N a unit)
FORCE_SCALE_N_PER_M = 30.0
OFFSET_FULL_RED_M = 0.1  # the trace is red from this |offset| on
LEGEND = """\
**3D view**

- blue line: the reference path; the driven trace is green on the path, red at
  |offset| >= 0.1 m; white dot: the projection point; magenta: the preview /
  look-ahead points the controller was given
- arrows: each tyre's lateral force at its contact, 1 m = {scale:g} N; arrow colour:
  the wheel's normal load, blue (unloaded) -> grey (the mean load) -> red (twice it)
- wheels spin (white bar), steering units steer, casters swivel (estimated from the
  contact's velocity)
"""


def _offset_colors(offset: np.ndarray) -> np.ndarray:
    """RGB rows from green (on the path) to red (|offset| >= OFFSET_FULL_RED_M)."""
    f = np.clip(np.abs(np.nan_to_num(offset)) / OFFSET_FULL_RED_M, 0.0, 1.0)
    return np.column_stack([40 + 215 * f, 200 * (1 - f) + 30, 40 + 0 * f]).astype(np.uint8)


def _load_colors(share: np.ndarray) -> np.ndarray:
    """RGB rows for a load relative to the mean: blue at 0, grey at 1, red at >= 2."""
    f = np.clip(np.nan_to_num(share), 0.0, 2.0) - 1.0  # -1 .. 1
    lo, hi = np.clip(-f, 0, 1), np.clip(f, 0, 1)
    grey = 170.0
    r = grey + (255 - grey) * hi - grey * lo * 0.8
    g = grey * (1 - 0.8 * np.maximum(lo, hi))
    b = grey + (255 - grey) * lo - grey * hi * 0.8
    return np.column_stack([r, g, b]).astype(np.uint8)


def _color_rows(descriptor, rgb: np.ndarray) -> _ListColumn:
    """One packed 0xRRGGBBAA colour per row (rerun's Color component)."""
    import pyarrow as pa

    rgb = np.asarray(rgb, dtype=np.uint32)
    packed = (rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | np.uint32(255)
    offsets = pa.array(np.arange(len(rgb) + 1, dtype=np.int32))
    return _ListColumn(descriptor, pa.ListArray.from_arrays(offsets, pa.array(packed)))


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
    visuals: tuple = ()  # the MJCF's visual geoms (concic.io.scene3d.VisualGeom), if any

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
    shell_body = model.geom_bodyid[shell]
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
        centre = data.geom_xpos[g] - origin
        # a fixed wheel hangs on the base or the body: its "axis" is its own centre
        axis = centre if axis_body in (base, shell_body) else (data.xpos[axis_body] - origin)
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
    from concic.io.scene3d import visual_geoms

    ground = np.array([origin[0], origin[1], ground_z])
    origins = {"vehicle": ground, "body": np.array([origin[0], origin[1], roll_z])}
    for part in wheels:
        carrier = ground + np.array([part.x_m, part.y_m, part.radius_m])
        origins[f"carrier/{part.name}"] = carrier
        origins[f"spin/{part.name}"] = carrier + np.array([-part.trail_m, 0.0, 0.0])
    visuals = visual_geoms(model, data, origins, tyres)
    return VehicleGeometry(
        body_size_m=tuple(float(2.0 * h) for h in model.geom_size[shell]),
        body_center_m=(
            float(centre[0]),
            float(centre[1]),
            float(data.geom_xpos[shell][2] - roll_z),
        ),
        roll_axis_height_m=float(roll_z - ground_z),
        wheels=tuple(wheels),
        visuals=visuals,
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
    """Buffers a run's arrays and streams them to ``run.rrd`` with ``send_columns``; with
    ``live_url``, to a running rerun viewer as well (``concic run --live``)."""

    def __init__(
        self,
        rrd_path: str | Path,
        *,
        recording_name: str,
        geometry: VehicleGeometry | None = None,
        record_3d_hz: float = 50.0,
        recording_id: str | None = None,
        live_url: str | None = None,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self.path = Path(rrd_path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.touch()  # a folder that cannot take the file refuses here, not later
        self.rec = rr.RecordingStream("concic", recording_id=recording_id or recording_name)
        self.geometry = geometry
        self.frame_period_s = 1.0 / record_3d_hz
        self._last_slot = -1.0
        self._last_mark = -1.0
        n_wheels = len(geometry.wheels) if geometry is not None else 0
        self._spin_angle = np.zeros(n_wheels)
        self._spin_rate = np.zeros(n_wheels)
        self._spin_t: float | None = None
        self._trace: list[int] = []  # points in each logged piece of the trace
        self._marks_styled = False
        self._channels: dict[str, tuple[str, ...]] = {}
        self._offset_cache: dict[tuple[int, int], object] = {}  # arrow offsets by shape
        # rerun's logging and sends (static data, the time series, frames and marks), in
        # the order they were asked for
        self._calls = BackgroundCalls("concic-recorder")
        self._closed = False
        # the first call: nothing is logged before the sinks are open
        self._calls.submit(self._open, geometry, recording_name, live_url)

    def _open(
        self, geometry: VehicleGeometry | None, recording_name: str, live_url: str | None
    ) -> None:
        """The sinks, the default layout (building it costs ~9 ms), the name, the geometry."""
        rr = self._rr
        if live_url is None:
            self.rec.save(str(self.path), default_blueprint=_blueprint(geometry))
        else:  # the file and a running viewer (rerun+http://HOST:PORT/proxy), same data
            self.rec.set_sinks(
                rr.FileSink(str(self.path)),
                rr.GrpcSink(live_url),
                default_blueprint=_blueprint(geometry),
            )
        self.rec.send_recording_name(recording_name)
        if geometry is not None:
            self._log_geometry(geometry)

    # --- static -----------------------------------------------------------------
    def log_text(self, entity: str, text: str, markdown: bool = False) -> None:
        self._calls.submit(self._log_text_now, entity, text, markdown)

    def _log_text_now(self, entity: str, text: str, markdown: bool) -> None:
        media = self._rr.MediaType.MARKDOWN if markdown else self._rr.MediaType.TEXT
        self.rec.log(entity, self._rr.TextDocument(text, media_type=media), static=True)

    def log_path(self, xy: np.ndarray) -> None:
        xyz = np.column_stack([xy, np.full(len(xy), 0.002)])  # a copy
        self._calls.submit(self._log_path_now, xyz)

    def _log_path_now(self, xyz: np.ndarray) -> None:
        self.rec.log(
            "world/path",
            self._rr.LineStrips3D([xyz], colors=[(90, 160, 255)], radii=0.01),
            static=True,
        )

    def _log_geometry(self, geo: VehicleGeometry) -> None:
        rr = self._rr
        from concic.io.scene3d import log_visual_geom

        wheel_of = {f"carrier/{w.name}": w.name for w in geo.wheels}
        spin_of = {f"spin/{w.name}": w.name for w in geo.wheels}
        for g in geo.visuals:
            if g.frame == "body":
                entity = f"world/vehicle/body/{g.name}"
            elif g.frame in wheel_of:
                entity = f"world/vehicle/wheels/{wheel_of[g.frame]}/{g.name}"
            elif g.frame in spin_of:
                entity = f"world/vehicle/wheels/{spin_of[g.frame]}/hub/spin/{g.name}"
            else:
                entity = f"world/vehicle/{g.name}"
            log_visual_geom(self.rec, rr, entity, g)
        if not geo.visuals:  # no MJCF (analytical plants): a wireframe body box and tyres
            self.rec.log(
                "world/vehicle/body/box",
                rr.Boxes3D(
                    centers=[geo.body_center_m],
                    half_sizes=[tuple(0.5 * s for s in geo.body_size_m)],
                    colors=[(217, 140, 25)],
                ),
                static=True,
            )
        for w in geo.wheels:
            base = f"world/vehicle/wheels/{w.name}"
            self.rec.log(
                f"{base}/hub", rr.Transform3D(translation=(-w.trail_m, 0.0, 0.0)), static=True
            )
            if not geo.visuals:
                self.rec.log(
                    f"{base}/hub/spin/tyre",
                    rr.Transform3D(rotation=rr.RotationAxisAngle(axis=(1, 0, 0), degrees=90.0)),
                    static=True,
                )
                self.rec.log(
                    f"{base}/hub/spin/tyre",
                    rr.Cylinders3D(
                        lengths=[w.width_m],
                        radii=[w.radius_m],
                        colors=[(40, 40, 40) if not w.caster else (120, 90, 60)],
                        fill_mode="solid",
                    ),
                    static=True,
                )
            # a light bar across the tyre's face: the cylinder alone does not show it spin
            self.rec.log(
                f"{base}/hub/spin/spoke",
                rr.Boxes3D(
                    half_sizes=[(0.85 * w.radius_m, 0.5 * w.width_m + 0.002, 0.12 * w.radius_m)],
                    colors=[(235, 235, 235)],
                    fill_mode="solid",
                ),
                static=True,
            )
            # the tyre's lateral force acts at the contact, under the wheel centre
            # (radii only: a static component would hide the per-frame vectors)
            self.rec.log(f"{base}/force", rr.Arrows3D.from_fields(radii=[0.015]), static=True)
        self._log_text_now("meta/legend", LEGEND.format(scale=FORCE_SCALE_N_PER_M), markdown=True)

    # --- time series --------------------------------------------------------------
    def send_series(self, series: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Send one block of scalar series ``{"<entity>/<channel>": (time_s, values)}``.

        The channels of one entity (same parent path, same time base) go out as
        one ``send_columns`` call with a row of scalars per time: per-row
        overhead (row id, time) is paid once per entity, not once per channel,
        which halves the recording's CPU cost and size. Call it with large
        blocks (seconds of simulated time): each call has a fixed cost per entity.
        """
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
        blocks = {}
        for entity, (times_s, channels, columns) in groups.items():
            block = np.empty((len(times_s), len(columns)))
            for j, column in enumerate(columns):
                block[:, j] = column
            blocks[entity] = (times_s, block, tuple(channels))
        self._send_blocks(blocks, copy=False)  # the blocks were just built

    def send_blocks(
        self, blocks: Mapping[str, tuple[np.ndarray, np.ndarray, Sequence[str]]]
    ) -> None:
        """Send scalar series by entity: ``{entity: (time_s (n,), values (n, k), channel
        names (k))}`` (``concic.run.series.series_blocks``), what ``send_series`` sends
        without gathering the channels one by one (a column of a row-major run array is
        strided: copying an entity's channels column by column read the whole array once
        per channel).

        The values are copied (one pass, into rerun's row layout): rerun encodes and
        writes after this returns, and the caller may reuse its arrays.
        """
        self._send_blocks(blocks, copy=True)

    def _send_blocks(self, blocks, *, copy: bool) -> None:
        # here, in the caller's thread: the checks (a refusal is raised where it was asked
        # for) and the copies (the worker runs after the caller has moved on)
        seconds_of: dict[int, np.ndarray] = {}  # one copy per time base
        items = []
        for entity, (times_s, values, channels) in blocks.items():
            n = len(times_s)
            if n == 0:
                continue
            block = np.array(values, dtype=float, order="C", copy=copy or None)
            channels = tuple(channels)
            if block.shape != (n, len(channels)):
                raise ValueError(
                    f"{entity}: {block.shape} values for {n} times and {len(channels)} channels"
                )
            path = f"{SERIES_ROOT}/{entity}"
            known = self._channels.get(path)
            if known is None:
                self._channels[path] = channels
            elif known != channels:
                raise ValueError(f"{path}: channels changed from {known} to {channels}")
            seconds = seconds_of.get(id(times_s))
            if seconds is None:
                seconds = seconds_of[id(times_s)] = np.array(times_s, dtype=float)
            items.append((path, seconds, block, channels, known is None))
        if items:
            self._calls.submit(self._send_blocks_now, items)

    def _send_blocks_now(self, items) -> None:
        """The worker's part of ``send_blocks``: arrow columns and rerun's send."""
        rr = self._rr
        descriptor = rr.Scalars.descriptor_scalars()
        time_columns: dict[int, object] = {}  # one arrow time column per time base
        for path, seconds, block, channels, first in items:
            if first:  # the legend names, and what read_series splits the rows by
                self.rec.log(path, rr.SeriesLines(names=list(channels)), static=True)
            index = time_columns.get(id(seconds))
            if index is None:
                index = time_columns[id(seconds)] = rr.TimeColumn(TIMELINE, duration=seconds)
            self.rec.send_columns(
                path, indexes=[index], columns=[scalar_rows(descriptor, block, self._offset_cache)]
            )

    def log_steer_limits(self, max_steer_rad: float, duration_s: float) -> None:
        """The steering limits as two lines over the run (drawn in the steering plot)."""
        self._calls.submit(self._log_steer_limits_now, float(max_steer_rad), float(duration_s))

    def _log_steer_limits_now(self, max_steer_rad: float, duration_s: float) -> None:
        rr = self._rr
        t = np.array([0.0, float(duration_s)])
        self.rec.log(
            STEER_LIMIT_ENTITY,
            rr.SeriesLines(
                names=["+max_steer_rad", "-max_steer_rad"], colors=[(150, 150, 150)] * 2
            ),
            static=True,
        )
        block = np.array([[max_steer_rad, -max_steer_rad]] * 2, dtype=float)
        self.rec.send_columns(
            STEER_LIMIT_ENTITY,
            indexes=[rr.TimeColumn(TIMELINE, duration=t)],
            columns=[scalar_rows(rr.Scalars.descriptor_scalars(), block, self._offset_cache)],
        )

    def send_frames(
        self,
        times_s: np.ndarray,
        signals: np.ndarray,
        names: Sequence[str],
        *,
        errors: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Send 3D frames, decimated to ``record_3d_hz``, from a block of plant signals.

        ``errors`` (offset_m, heading_error_rad at the same rows) colour the driven trace
        and place the projection point on the path.
        """
        if self.geometry is None or len(times_s) == 0:
            return
        times_s = np.asarray(times_s, dtype=float)
        signals = np.asarray(signals)
        col = {n: i for i, n in enumerate(names)}
        # wheel spin angles: the integral of the spin rates over every physics row
        spin = np.zeros((len(times_s), len(self.geometry.wheels)))
        for j, wheel in enumerate(self.geometry.wheels):
            name = f"wheel_speed_radps/{wheel.name}"
            if name not in col:
                continue
            rate = signals[:, col[name]]
            dt = np.diff(times_s, prepend=self._spin_t if self._spin_t is not None else times_s[0])
            prev = np.concatenate([[self._spin_rate[j]], rate[:-1]])
            spin[:, j] = self._spin_angle[j] + np.cumsum(0.5 * (rate + prev) * dt)
            self._spin_angle[j] = spin[-1, j]
            self._spin_rate[j] = rate[-1]
        self._spin_t = times_s[-1]
        slot = np.floor(times_s / self.frame_period_s + 1e-9)
        keep = np.concatenate([[slot[0] > self._last_slot], slot[1:] > slot[:-1]])
        if not np.any(keep):
            return
        self._last_slot = float(slot[-1])
        kept_errors = None if errors is None else tuple(np.asarray(e)[keep] for e in errors)
        # the kept rows are copies (boolean indexing): the worker may run after the caller
        # has reused its arrays
        self._calls.submit(
            self._send_frames, times_s[keep], signals[keep], list(names), spin[keep], kept_errors
        )

    def _log_trace(self, x: np.ndarray, y: np.ndarray, offset: np.ndarray) -> None:
        """The driven trace, as static points coloured by their offset: the whole trace
        stays in view whatever the time cursor. Each block is its own entity (static data
        replaces, and each point is converted once)."""
        xyz = np.column_stack([x, y, np.full(len(x), 0.004)])
        self.rec.log(
            f"world/trace/{len(self._trace):04d}",
            self._rr.Points3D(xyz, colors=_offset_colors(offset), radii=0.012),
            static=True,
        )
        self._trace.append(len(x))

    def send_marks(self, times_s: np.ndarray, points: Sequence[np.ndarray] | np.ndarray) -> None:
        """The look-ahead / preview points a controller was given, one (n, 2) array of path
        points per control instant (or one (instants, n, 2) array), decimated to
        ``record_3d_hz``."""
        if self.geometry is None or len(times_s) == 0:
            return
        times_s = np.asarray(times_s, dtype=float)
        slot = np.floor(times_s / self.frame_period_s + 1e-9)
        keep = np.concatenate([[slot[0] > self._last_mark], slot[1:] > slot[:-1]])
        self._last_mark = float(slot[-1])
        if not np.any(keep):
            return
        if isinstance(points, np.ndarray) and points.ndim == 3:
            kept = points[keep]  # a copy (boolean indexing)
            xy = kept.reshape(-1, 2)
            lengths = np.full(len(kept), kept.shape[1])
        else:
            ahead = [np.asarray(points[i], dtype=float).reshape(-1, 2) for i in keep.nonzero()[0]]
            lengths = np.array([len(p) for p in ahead])
            xy = np.concatenate(ahead) if lengths.sum() else np.zeros((0, 2))
        self._calls.submit(self._send_marks_now, times_s[keep], xy, lengths)

    def _send_marks_now(self, times_s: np.ndarray, xy: np.ndarray, lengths: np.ndarray) -> None:
        import pyarrow as pa

        rr = self._rr
        if not self._marks_styled:
            self.rec.log(
                "world/preview",
                rr.Points3D.from_fields(colors=[(255, 0, 255)], radii=[0.035]),
                static=True,
            )
            self._marks_styled = True
        xyz = np.column_stack([xy, np.full(len(xy), 0.01)])
        # a variable number of points per row: the positions column built as vector_rows
        # does, with offsets from the lengths
        flat = vector_rows(rr.Points3D.descriptor_positions(), xyz).as_arrow_array().flatten()
        offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
        column = _ListColumn(
            rr.Points3D.descriptor_positions(), pa.ListArray.from_arrays(offsets, flat)
        )
        self.rec.send_columns(
            "world/preview",
            indexes=[rr.TimeColumn(TIMELINE, duration=times_s)],
            columns=[column],
        )

    def _send_frames(
        self,
        t: np.ndarray,
        rows: np.ndarray,
        names: list[str],
        spin: np.ndarray,
        errors: tuple[np.ndarray, np.ndarray] | None,
    ) -> None:
        rr = self._rr
        col = {n: i for i, n in enumerate(names)}

        def sig(name: str) -> np.ndarray:
            return rows[:, col[name]] if name in col else np.zeros(len(rows))

        index = [rr.TimeColumn(TIMELINE, duration=t)]
        tf, points = rr.Transform3D, rr.Points3D

        def transform(entity: str, translation: np.ndarray | None, quaternion: np.ndarray) -> None:
            columns = [vector_rows(tf.descriptor_quaternion(), quaternion)]
            if translation is not None:
                columns.insert(0, vector_rows(tf.descriptor_translation(), translation))
            self.rec.send_columns(entity, indexes=index, columns=columns)

        n = len(t)
        x, y, yaw = sig("x_m"), sig("y_m"), sig("yaw_rad")
        translation = np.column_stack([x, y, np.zeros_like(x)])
        transform("world/vehicle", translation, _quat_z(yaw))
        if errors is not None:
            offset, heading = errors
            self._log_trace(x, y, offset)
            # the projection: back along the path's normal by the offset (offset > 0 left)
            path_heading = yaw - heading
            foot = np.column_stack(
                [x + offset * np.sin(path_heading), y - offset * np.cos(path_heading)]
            )
            self.rec.send_columns(
                "world/projection",
                indexes=index,
                columns=[
                    vector_rows(
                        points.descriptor_positions(),
                        np.column_stack([foot, np.full(n, 0.008)]),
                    )
                ],
            )
        geo = self.geometry
        assert geo is not None
        # phi > 0 leans the body toward +W (equations.md): a negative rotation about +U.
        roll_axis = np.broadcast_to([0.0, 0.0, geo.roll_axis_height_m], (n, 3))
        transform("world/vehicle/body", roll_axis, _quat_x(-sig("roll_rad")))
        u, w, omega = sig("forward_speed_mps"), sig("lateral_speed_mps"), sig("yaw_rate_radps")
        loads = np.column_stack([sig(f"wheel_load_n/{wh.name}") for wh in geo.wheels])
        nominal = max(float(np.mean(loads)), 1e-9)
        for j, wheel in enumerate(geo.wheels):
            if wheel.steer_signal is not None:
                angle = sig(wheel.steer_signal)
            elif wheel.caster:
                # a trailing caster points along its contact's velocity
                moving = np.hypot(u - wheel.y_m * omega, w + wheel.x_m * omega) > 1e-3
                angle = np.where(
                    moving, np.arctan2(w + wheel.x_m * omega, u - wheel.y_m * omega), 0.0
                )
            else:
                angle = np.zeros(n)
            pos = np.broadcast_to([wheel.x_m, wheel.y_m, wheel.radius_m], (n, 3))
            base = f"world/vehicle/wheels/{wheel.name}"
            transform(base, pos, _quat_z(angle))
            transform(f"{base}/hub/spin", None, _quat_y(spin[:, j]))
            force = sig(f"lateral_force_n/{wheel.name}") / FORCE_SCALE_N_PER_M
            vectors = np.column_stack([np.zeros(n), force, np.zeros(n)])
            self.rec.send_columns(
                f"{base}/force",
                indexes=index,
                columns=[
                    vector_rows(rr.Arrows3D.descriptor_vectors(), vectors),
                    vector_rows(
                        rr.Arrows3D.descriptor_origins(),
                        # at the contact, under the (trailing) wheel centre
                        np.broadcast_to([-wheel.trail_m, 0.0, 0.01 - wheel.radius_m], (n, 3)),
                    ),
                    _color_rows(
                        rr.Arrows3D.descriptor_colors(), _load_colors(loads[:, j] / nominal)
                    ),
                ],
            )

    def sync(self) -> None:
        """Wait until everything sent so far is in the file (the recorder's worker hands it
        to rerun, which encodes and writes in its own threads), so a killed process leaves
        it readable."""
        if not self._closed:
            self._calls.drain()
            self.rec.flush(timeout_sec=10.0)

    def close(self) -> None:
        """Send everything still queued, write it and close the file. A failure of the
        worker is raised after the file is closed with what reached it."""
        if self._closed:
            return
        failure = None
        try:
            self._calls.drain()
        except Exception as err:
            failure = err
        finally:  # a second Ctrl-C while waiting still writes what reached rerun
            self.rec.flush()
            self.rec.disconnect()
            self._closed = True
        if failure is not None:
            raise failure


def _blueprint(geometry: VehicleGeometry | None):
    import rerun as rr
    import rerun.blueprint as rrb

    s = SERIES_ROOT
    # one unit per plot: the errors entity holds offset (m) and heading error (rad) in one
    # row, so the offset plot hides the second line; the heading is plotted in degrees
    offset_only = rr.SeriesLines.from_fields(visible_series=[True, False]).visualizer()
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="path errors: offset (m)",
            origin=f"/{s}/errors",
            contents=[f"/{s}/errors", f"/{s}/errors/measured"],
            overrides={f"/{s}/errors": offset_only, f"/{s}/errors/measured": offset_only},
        ),
        rrb.TimeSeriesView(name="heading error (deg)", origin=f"/{s}/errors/heading"),
        rrb.TimeSeriesView(
            name="steering (rad), limits",
            origin=f"/{s}/steering",
            contents=[f"/{s}/steering/**", f"/{STEER_LIMIT_ENTITY}"],
        ),
        rrb.Tabs(
            rrb.TimeSeriesView(name="tyre load (N)", origin=f"/{s}/tyres/wheel_load_n"),
            rrb.TimeSeriesView(name="slip angle (rad)", origin=f"/{s}/tyres/slip_angle_rad"),
            rrb.TimeSeriesView(name="lateral force (N)", origin=f"/{s}/tyres/lateral_force_n"),
            rrb.TimeSeriesView(name="speed (m/s)", origin=f"/{s}/speed"),
            rrb.TimeSeriesView(name="roll (rad, rad/s)", origin=f"/{s}/body/roll"),
            rrb.TimeSeriesView(
                name="yaw rate (rad/s), lateral accel (m/s^2)", origin=f"/{s}/body/motion"
            ),
        ),
    )
    # the camera follows the vehicle: the view's frame is the vehicle's own (its origin),
    # the path and trace drawn around it; the eye sits behind it and to its right
    eye = rrb.EyeControls3D(
        position=(-2.6, -2.2, 2.0), look_target=(0.0, 0.0, 0.2), eye_up=(0.0, 0.0, 1.0)
    )
    scene = rrb.Spatial3DView(
        name="vehicle", origin="/world/vehicle", contents=["/world/**"], eye_controls=eye
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                scene,
                rrb.Tabs(
                    rrb.TextDocumentView(name="legend", origin="/meta/legend"),
                    rrb.TextDocumentView(name="scenario", origin="/meta/scenario"),
                ),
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
    into channels by its static ``SeriesLines`` names. A recording cut short
    (killed writer, full disk) reads back up to its last whole message
    (``concic.io.rrd_file``).
    """
    with readable_rrd(rrd_path) as path:
        return _read_series(path)


def _read_series(rrd_path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    import pyarrow as pa

    names: dict[str, list[str]] = {}
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    prefix = f"/{SERIES_ROOT}/"
    for chunk in open_reader(rrd_path).stream():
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
    with readable_rrd(rrd_path) as path:
        return _read_static_text(path, entity)


def _read_static_text(rrd_path: Path, entity: str) -> str | None:
    for chunk in open_reader(rrd_path).stream():
        if chunk.entity_path != f"/{entity.strip('/')}":
            continue
        batch = chunk.to_record_batch()
        if "TextDocument:text" in batch.schema.names:
            col = batch.column(batch.schema.names.index("TextDocument:text"))
            return col.flatten()[0].as_py()
    return None
