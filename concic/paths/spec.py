"""Build a path from a plain dict (a scenario file's ``[path]`` table).

``make_path({"shape": "circle", "radius_m": 3.0}, source="scenario.toml")``.
Unknown shapes, unknown or missing fields and out-of-range values are refused
with an ``InputError`` naming the source, the field and what is allowed.
Shapes and fields (defaults in brackets):

- ``line``: length_m
- ``circle``: radius_m, direction ["left"] (or "right")
- ``arc``: radius_m, turn_deg (> 0 turns left)
- ``composite``: segments (list of tables, each ``type`` = line {length_m} |
  arc {radius_m, turn_deg} | clothoid {length_m, end_curvature_per_m}; a
  clothoid starts at the previous segment's end curvature), closed [false]
- ``lane_change``: width_m (> 0 to the left), change_length_m, lead_in_m [5], lead_out_m [5]
- ``double_lane_change``: width_m, change_length_m, hold_m [5], lead_in_m [5], lead_out_m [5]
- ``sine``: amplitude_m, wavelength_m, cycles [1]
- ``figure_eight``: radius_m (smallest turn radius), transition_m [radius_m] (clothoids)
- ``spiral``: start_radius_m, end_radius_m, turns
- ``waypoints``: file (CSV x_m,y_m; relative to ``base_dir``), smoothing_m [0]
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import cache
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from concic.core.errors import InputError
from concic.core.schema import REQUIRED, FieldSpec, model_for, validate
from concic.paths import shapes
from concic.paths.base import Path
from concic.paths.waypoints import read_waypoints, spline_path

MAX_PATH_LENGTH_M = 10_000.0
"""Longest path: nodes every 0.02 m make 10 km half a million nodes (tens of MB, a few
seconds to build); a 40 m/s car covers it in 250 s. Longer tracks are split into runs."""

MAX_SIZE_M = 10_000.0
"""Largest length or radius of one field (no piece is longer than the whole path)."""

MIN_SIZE_M = 0.001
"""Shortest length or radius: below 1 mm the node spacing and curvature terms divide by ~0."""

MAX_LATERAL_M = 1_000.0
"""Largest lateral shift or amplitude (a lane change of 1 km is no longer a lane change)."""

MAX_SEGMENTS = 1_000
"""Most segments in a composite path (each one is tabulated and checked separately)."""


def _size(doc: str, default: Any = REQUIRED) -> FieldSpec:
    return FieldSpec("number", default, MIN_SIZE_M, MAX_SIZE_M, low_inclusive=False, doc=doc)


def _non_negative(doc: str, default: Any) -> FieldSpec:
    return FieldSpec("number", default, 0.0, MAX_SIZE_M, doc=doc)


_TURN = FieldSpec("number", REQUIRED, -360.0, 360.0, doc="turn angle, > 0 turns left, non-zero")
_LATERAL = FieldSpec(
    "number", REQUIRED, -MAX_LATERAL_M, MAX_LATERAL_M, doc="lateral shift, > 0 to the left"
)

# shape -> field -> declaration (one per field: default, range, meaning; unit from the name)
_SCHEMA: dict[str, dict[str, FieldSpec]] = {
    "line": {"length_m": _size("length")},
    "circle": {
        "radius_m": _size("radius"),
        "direction": FieldSpec("choice", "left", choices=("left", "right"), doc="turn direction"),
    },
    "arc": {"radius_m": _size("radius"), "turn_deg": _TURN},
    "composite": {
        "segments": FieldSpec(
            "list",
            doc="segment tables, each type = line {length_m} | arc {radius_m, turn_deg} | "
            "clothoid {length_m, end_curvature_per_m}",
        ),
        "closed": FieldSpec("bool", False, doc="the segments close into a loop"),
    },
    "lane_change": {
        "width_m": _LATERAL,
        "change_length_m": _size("length of the shift"),
        "lead_in_m": _non_negative("straight before the shift", 5.0),
        "lead_out_m": _non_negative("straight after the shift", 5.0),
    },
    "double_lane_change": {
        "width_m": _LATERAL,
        "change_length_m": _size("length of each shift"),
        "hold_m": _non_negative("straight between the shifts", 5.0),
        "lead_in_m": _non_negative("straight before the first shift", 5.0),
        "lead_out_m": _non_negative("straight after the second shift", 5.0),
    },
    "sine": {
        "amplitude_m": FieldSpec(
            "number", REQUIRED, 0.0, MAX_LATERAL_M, low_inclusive=False, doc="amplitude A"
        ),
        "wavelength_m": _size("wavelength"),
        "cycles": FieldSpec("number", 1.0, 0.01, 10_000.0, doc="number of cycles"),
    },
    "figure_eight": {
        "radius_m": _size("smallest turn radius"),
        "transition_m": FieldSpec(
            "number",
            None,
            0.0,
            MAX_SIZE_M,
            optional=True,
            doc="clothoid length into and out of each arc (default radius_m), < 1.5 pi radius_m",
        ),
    },
    "spiral": {
        "start_radius_m": _size("radius at the start"),
        "end_radius_m": _size("radius at the end, != start_radius_m"),
        # below 0.01 turns the radius rate (end - start) / (2 pi turns) overflows
        "turns": FieldSpec("number", REQUIRED, 0.01, 1_000.0, doc="turns"),
    },
    "waypoints": {
        "file": FieldSpec("string", REQUIRED, doc="CSV file x_m,y_m, relative to the scenario"),
        "smoothing_m": _non_negative("RMS distance the spline may keep from the points", 0.0),
    },
}

_SEGMENTS: dict[str, dict[str, FieldSpec]] = {
    "line": {"length_m": _size("length")},
    "arc": {"radius_m": _size("radius"), "turn_deg": _TURN},
    "clothoid": {
        "length_m": _size("length"),
        "end_curvature_per_m": FieldSpec(
            "number",
            REQUIRED,
            -1.0 / MIN_SIZE_M,
            1.0 / MIN_SIZE_M,
            doc="curvature at the end (the start is the previous segment's end), > 0 left",
        ),
    },
}

SHAPES = tuple(_SCHEMA)


def shape_fields() -> dict[str, dict[str, FieldSpec]]:
    """Shape -> its fields' declarations (the reference docs and the JSON Schema use it)."""
    return {shape: dict(fields) for shape, fields in _SCHEMA.items()}


def segment_fields() -> dict[str, dict[str, FieldSpec]]:
    return {kind: dict(fields) for kind, fields in _SEGMENTS.items()}


@cache
def shape_model(shape: str, segment: bool = False) -> Any:
    """The strict pydantic model of one shape's (or composite segment's) table."""
    table = _SEGMENTS if segment else _SCHEMA
    name = ("Segment_" if segment else "Path_") + shape
    return model_for(name, table[shape])


def _fields(source: str, prefix: str, shape: str, data: Mapping[str, Any], segment=False):
    specs = (_SEGMENTS if segment else _SCHEMA)[shape]
    checked = validate(shape_model(shape, segment), data, source, prefix, specs=specs)
    out = {name: checked.get(name, fs.default) for name, fs in specs.items()}
    if not segment and shape == "composite":
        segs = out["segments"]
        if not segs:
            raise InputError(source, f"{prefix}segments", "must be a non-empty list of tables")
        if len(segs) > MAX_SEGMENTS:
            raise InputError(
                source,
                f"{prefix}segments",
                f"has {len(segs)} segments; allowed: at most {MAX_SEGMENTS}",
            )
    return out


def _check_length(source: str, field: str, length_m: float) -> None:
    """Refuse a path longer than MAX_PATH_LENGTH_M before tabulating it (memory and time)."""
    if not length_m <= MAX_PATH_LENGTH_M:
        raise InputError(
            source,
            field,
            f"makes a path of about {length_m:.3g} m; allowed: a total length <= "
            f"{MAX_PATH_LENGTH_M:g} m",
        )


def _check_arc(source: str, field: str, radius_m: float, turn_deg: float) -> None:
    if turn_deg == 0.0:
        raise InputError(source, field, "must be non-zero")
    if radius_m * math.radians(abs(turn_deg)) < MIN_SIZE_M:
        raise InputError(
            source, field, f"gives an arc shorter than {MIN_SIZE_M:g} m, got {turn_deg!r}"
        )


def _composite(source: str, segments: list, closed: bool) -> Path:
    pieces = []
    k_end = 0.0
    for i, seg in enumerate(segments):
        prefix = f"segments[{i}]."
        kind = seg.get("type") if isinstance(seg, Mapping) else None
        if not isinstance(kind, str) or kind not in _SEGMENTS:
            got = seg.get("type") if isinstance(seg, Mapping) else seg
            raise InputError(
                source, f"{prefix}type", f"must be one of {', '.join(_SEGMENTS)}, got {got!r}"
            )
        kind = seg["type"]
        f = _fields(source, prefix, kind, {k: v for k, v in seg.items() if k != "type"}, True)
        if kind == "line":
            piece = shapes.line_piece(f["length_m"])
        elif kind == "arc":
            _check_arc(source, f"{prefix}turn_deg", f["radius_m"], f["turn_deg"])
            piece = shapes.arc_piece(f["radius_m"], math.radians(f["turn_deg"]))
        else:
            piece = shapes.clothoid_piece(f["length_m"], k_end, f["end_curvature_per_m"])
        pieces.append(piece)
        k_end = piece.k_end_per_m
    _check_length(source, "segments", sum(p.length_m for p in pieces))
    path = shapes.from_pieces(pieces, closed=closed, name="composite")
    if closed:
        # from_pieces snaps a closed path's end node onto its start; measure the gap unsnapped
        raw_end = shapes.from_pieces(pieces, closed=False)
        gap = math.hypot(raw_end.x_m[-1], raw_end.y_m[-1])
        turn = raw_end.heading_rad[-1] - raw_end.heading_rad[0]
        if gap > 1e-3 or abs(math.remainder(turn, 2 * math.pi)) > 1e-3:
            raise InputError(
                source,
                "closed",
                f"the segments do not close: end is {gap:.4g} m and "
                f"{math.degrees(math.remainder(turn, 2 * math.pi)):.3g} deg from the start",
            )
    return path


_LENGTH_FIELD = {
    "line": "length_m",
    "circle": "radius_m",
    "arc": "radius_m",
    "lane_change": "change_length_m",
    "double_lane_change": "change_length_m",
    "sine": "cycles",
    "figure_eight": "radius_m",
    "spiral": "turns",
}


def _length_estimate(shape: str, f: Mapping[str, Any]) -> float | None:
    """An upper bound of the path's length from its fields, before anything is tabulated."""
    match shape:
        case "line":
            return f["length_m"]
        case "circle":
            return 2.0 * math.pi * f["radius_m"]
        case "arc":
            return f["radius_m"] * math.radians(abs(f["turn_deg"]))
        case "lane_change":
            # a graph y(x) whose y is monotone: arc length <= x extent + |y extent|
            return f["lead_in_m"] + f["change_length_m"] + f["lead_out_m"] + abs(f["width_m"])
        case "double_lane_change":
            x_extent = f["lead_in_m"] + 2 * f["change_length_m"] + f["hold_m"] + f["lead_out_m"]
            return x_extent + 2 * abs(f["width_m"])
        case "sine":
            # two monotone stretches of 2 A per cycle
            return f["cycles"] * (f["wavelength_m"] + 4.0 * f["amplitude_m"])
        case "figure_eight":
            r = f["radius_m"]
            lc = r if f["transition_m"] is None else f["transition_m"]
            # two lobes of 2 clothoids and a 270 deg arc, four straights each under r + lc
            return 2.0 * (2.0 * lc + 1.5 * math.pi * r) + 8.0 * (r + lc)
        case "spiral":
            return 2.0 * math.pi * f["turns"] * max(f["start_radius_m"], f["end_radius_m"])
    return None


def make_path(spec: Mapping[str, Any], source: str, base_dir: str | FilePath | None = None) -> Path:
    """A path from a plain dict; see the module docstring for shapes and fields."""
    try:
        path = _make_path(spec, source, base_dir)
    except (ValueError, ArithmeticError) as err:  # a shape the numbers cannot tabulate
        raise InputError(source, "shape", f"cannot be tabulated ({err})") from None
    table = (path.x_m, path.y_m, path.heading_rad, path.curvature_per_m)
    if not all(np.all(np.isfinite(a)) for a in table):
        raise InputError(source, "shape", "its fields give a path with non-finite points")
    return path


def _make_path(spec: Mapping[str, Any], source: str, base_dir: str | FilePath | None) -> Path:
    if not isinstance(spec, Mapping):
        raise InputError(source, "path", f"must be a table with a 'shape' field, got {spec!r}")
    shape = spec.get("shape")
    if not isinstance(shape, str) or shape not in _SCHEMA:
        raise InputError(source, "shape", f"must be one of {', '.join(SHAPES)}, got {shape!r}")
    f = _fields(source, "", shape, {k: v for k, v in spec.items() if k != "shape"})
    estimate = _length_estimate(shape, f)
    if estimate is not None:
        _check_length(source, _LENGTH_FIELD[shape], estimate)
    match shape:
        case "line":
            return shapes.straight(f["length_m"])
        case "circle":
            return shapes.circle(f["radius_m"], left=f["direction"] == "left")
        case "arc":
            _check_arc(source, "turn_deg", f["radius_m"], f["turn_deg"])
            return shapes.arc(f["radius_m"], math.radians(f["turn_deg"]))
        case "composite":
            return _composite(source, list(f["segments"]), f["closed"])
        case "lane_change":
            return shapes.lane_change(
                f["width_m"], f["change_length_m"], f["lead_in_m"], f["lead_out_m"]
            )
        case "double_lane_change":
            return shapes.double_lane_change(
                f["width_m"], f["change_length_m"], f["hold_m"], f["lead_in_m"], f["lead_out_m"]
            )
        case "sine":
            return shapes.sine(f["amplitude_m"], f["wavelength_m"], f["cycles"])
        case "figure_eight":
            lc = f["radius_m"] if f["transition_m"] is None else f["transition_m"]
            if not 0.0 < lc < 1.5 * math.pi * f["radius_m"]:
                raise InputError(
                    source, "transition_m", f"must be > 0 and < 1.5 pi radius_m, got {lc!r}"
                )
            return shapes.figure_eight(f["radius_m"], lc)
        case "spiral":
            if f["start_radius_m"] == f["end_radius_m"]:
                raise InputError(
                    source, "end_radius_m", "must differ from start_radius_m (use circle)"
                )
            return shapes.spiral(f["start_radius_m"], f["end_radius_m"], f["turns"])
        case "waypoints":
            file = FilePath(f["file"])
            if base_dir is not None and not file.is_absolute():
                file = FilePath(base_dir) / file
            points = read_waypoints(file, source=f"{source}: file {str(file)!r}")
            chords = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
            _check_length(source, "file", chords)
            return spline_path(points, f["smoothing_m"], name=file.stem)
    raise AssertionError(shape)
