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
from pathlib import Path as FilePath
from typing import Any

from concic.core.errors import InputError
from concic.paths import shapes
from concic.paths.base import Path
from concic.paths.waypoints import read_waypoints, spline_path

_POS = ("number", 0.0, None, False)  # kind, low, high, low inclusive
_NONNEG = ("number", 0.0, None, True)
_ANY = ("number", None, None, True)
_REQUIRED = object()

# shape -> field -> (check, default)
_SCHEMA: dict[str, dict[str, tuple[tuple, Any]]] = {
    "line": {"length_m": (_POS, _REQUIRED)},
    "circle": {"radius_m": (_POS, _REQUIRED), "direction": (("choice", "left", "right"), "left")},
    "arc": {
        "radius_m": (_POS, _REQUIRED),
        "turn_deg": (("number", -360.0, 360.0, True), _REQUIRED),
    },
    "composite": {"segments": (("segments",), _REQUIRED), "closed": (("bool",), False)},
    "lane_change": {
        "width_m": (_ANY, _REQUIRED),
        "change_length_m": (_POS, _REQUIRED),
        "lead_in_m": (_NONNEG, 5.0),
        "lead_out_m": (_NONNEG, 5.0),
    },
    "double_lane_change": {
        "width_m": (_ANY, _REQUIRED),
        "change_length_m": (_POS, _REQUIRED),
        "hold_m": (_NONNEG, 5.0),
        "lead_in_m": (_NONNEG, 5.0),
        "lead_out_m": (_NONNEG, 5.0),
    },
    "sine": {
        "amplitude_m": (_POS, _REQUIRED),
        "wavelength_m": (_POS, _REQUIRED),
        "cycles": (_POS, 1.0),
    },
    "figure_eight": {"radius_m": (_POS, _REQUIRED), "transition_m": (_NONNEG, None)},
    "spiral": {
        "start_radius_m": (_POS, _REQUIRED),
        "end_radius_m": (_POS, _REQUIRED),
        "turns": (_POS, _REQUIRED),
    },
    "waypoints": {"file": (("string",), _REQUIRED), "smoothing_m": (_NONNEG, 0.0)},
}

_SEGMENTS: dict[str, dict[str, tuple[tuple, Any]]] = {
    "line": {"length_m": (_POS, _REQUIRED)},
    "arc": {
        "radius_m": (_POS, _REQUIRED),
        "turn_deg": (("number", -360.0, 360.0, True), _REQUIRED),
    },
    "clothoid": {"length_m": (_POS, _REQUIRED), "end_curvature_per_m": (_ANY, _REQUIRED)},
}

SHAPES = tuple(_SCHEMA)


def _check(source: str, name: str, check: tuple, value: Any) -> Any:
    kind = check[0]
    if kind == "number":
        _, low, high, low_inc = check
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        if ok and low is not None:
            ok = value >= low if low_inc else value > low
        if ok and high is not None:
            ok = value <= high
        if not ok:
            parts = []
            if low is not None:
                parts.append(f"{'>=' if low_inc else '>'} {low:g}")
            if high is not None:
                parts.append(f"<= {high:g}")
            allowed = "a finite number" + (" " + " and ".join(parts) if parts else "")
            raise InputError(source, name, f"must be {allowed}, got {value!r}")
        return float(value)
    if kind == "choice":
        if value not in check[1:]:
            raise InputError(source, name, f"must be one of {', '.join(check[1:])}, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(source, name, f"must be true or false, got {value!r}")
        return value
    if kind == "string":
        if not isinstance(value, str) or not value:
            raise InputError(source, name, f"must be a non-empty string, got {value!r}")
        return value
    if kind == "segments":
        if not isinstance(value, list | tuple) or not value:
            raise InputError(source, name, "must be a non-empty list of segment tables")
        return value
    raise AssertionError(kind)


def _fields(source: str, prefix: str, schema: dict, data: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(data) - set(schema))
    if unknown:
        raise InputError(
            source, f"{prefix}{unknown[0]}", f"unknown field; allowed: {', '.join(schema)}"
        )
    out = {}
    for name, (check, default) in schema.items():
        if name not in data:
            if default is _REQUIRED:
                raise InputError(source, f"{prefix}{name}", "missing field")
            out[name] = default
        else:
            out[name] = _check(source, f"{prefix}{name}", check, data[name])
    return out


def _composite(source: str, segments: list, closed: bool) -> Path:
    pieces = []
    k_end = 0.0
    for i, seg in enumerate(segments):
        prefix = f"segments[{i}]."
        if not isinstance(seg, Mapping) or seg.get("type") not in _SEGMENTS:
            got = seg.get("type") if isinstance(seg, Mapping) else seg
            raise InputError(
                source, f"{prefix}type", f"must be one of {', '.join(_SEGMENTS)}, got {got!r}"
            )
        kind = seg["type"]
        f = _fields(source, prefix, _SEGMENTS[kind], {k: v for k, v in seg.items() if k != "type"})
        if kind == "line":
            piece = shapes.line_piece(f["length_m"])
        elif kind == "arc":
            if f["turn_deg"] == 0.0:
                raise InputError(source, f"{prefix}turn_deg", "must be non-zero")
            piece = shapes.arc_piece(f["radius_m"], math.radians(f["turn_deg"]))
        else:
            piece = shapes.clothoid_piece(f["length_m"], k_end, f["end_curvature_per_m"])
        pieces.append(piece)
        k_end = piece.k_end_per_m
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


def make_path(spec: Mapping[str, Any], source: str, base_dir: str | FilePath | None = None) -> Path:
    """A path from a plain dict; see the module docstring for shapes and fields."""
    if not isinstance(spec, Mapping):
        raise InputError(source, "path", f"must be a table with a 'shape' field, got {spec!r}")
    shape = spec.get("shape")
    if shape not in _SCHEMA:
        raise InputError(source, "shape", f"must be one of {', '.join(SHAPES)}, got {shape!r}")
    f = _fields(source, "", _SCHEMA[shape], {k: v for k, v in spec.items() if k != "shape"})
    match shape:
        case "line":
            return shapes.straight(f["length_m"])
        case "circle":
            return shapes.circle(f["radius_m"], left=f["direction"] == "left")
        case "arc":
            if f["turn_deg"] == 0.0:
                raise InputError(source, "turn_deg", "must be non-zero")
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
            return spline_path(points, f["smoothing_m"], name=file.stem)
    raise AssertionError(shape)
