"""Paths through waypoints read from a CSV file, smoothed by a parametric spline.

File format: two numeric columns x_m, y_m (a header row naming them is
optional; extra columns are refused). If the last point equals the first, the
path is closed and the spline periodic. Refused with ``InputError``: a missing
or unreadable file, non-numeric or non-finite values, fewer than two distinct
points, and a point that repeats the one before it.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path as FilePath

import numpy as np
from scipy import interpolate

from concic.core.errors import InputError
from concic.paths.base import Path
from concic.paths.shapes import NODE_SPACING_M, from_parametric


def read_waypoints(file: str | FilePath, source: str | None = None) -> np.ndarray:
    """(n, 2) array of waypoints from a CSV file, validated."""
    source = source or str(file)
    try:
        with open(file, newline="") as fh:
            rows = [row for row in csv.reader(fh) if row and any(c.strip() for c in row)]
    except OSError as err:
        raise InputError(
            source, "waypoints", f"cannot read file {str(file)!r} ({err.strerror})"
        ) from None
    if rows and not _is_number(rows[0][0]):
        header = [c.strip() for c in rows[0]]
        if header[:2] != ["x_m", "y_m"] or len(header) != 2:
            raise InputError(source, "header", f"must be 'x_m,y_m', got {','.join(header)!r}")
        rows = rows[1:]
    points = []
    for line_no, row in enumerate(rows, start=1):
        if len(row) != 2:
            raise InputError(source, f"row {line_no}", f"needs two columns x_m,y_m, got {len(row)}")
        try:
            x, y = float(row[0]), float(row[1])
        except ValueError:
            raise InputError(source, f"row {line_no}", f"not a number: {','.join(row)!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(source, f"row {line_no}", f"values must be finite, got {x!r}, {y!r}")
        if points and (x, y) == points[-1]:
            raise InputError(source, f"row {line_no}", "duplicates the previous waypoint")
        points.append((x, y))
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(np.unique(pts, axis=0)) < 2:
        raise InputError(
            source,
            "waypoints",
            f"need at least two distinct points, got {len(np.unique(pts, axis=0))}",
        )
    return pts


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def spline_path(
    points: np.ndarray,
    smoothing_m: float = 0.0,
    name: str = "waypoints",
    spacing_m: float = NODE_SPACING_M,
) -> Path:
    """Cubic parametric spline through (or, with smoothing_m > 0, near) the points.

    ``smoothing_m`` is the RMS distance the spline may keep from the points
    (FITPACK's s = n * smoothing^2). Parameter: cumulative chord length.
    """
    closed = len(points) > 2 and bool(np.all(points[0] == points[-1]))
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    n_pts = len(points)
    degree = min(3, n_pts - 1 - (1 if closed else 0))
    if degree < 1:
        raise InputError(name, "waypoints", "a closed path needs at least three distinct points")
    tck, _ = interpolate.splprep(
        [points[:, 0], points[:, 1]],
        u=chord,
        k=degree,
        s=n_pts * smoothing_m**2,
        per=1 if closed else 0,
        quiet=2,
    )

    def curve(t):
        shape = np.shape(t)
        flat = np.ravel(t)
        x, y = interpolate.splev(flat, tck)
        dx, dy = interpolate.splev(flat, tck, der=1)
        if degree >= 2:
            ddx, ddy = interpolate.splev(flat, tck, der=2)
        else:
            ddx, ddy = np.zeros_like(flat), np.zeros_like(flat)
        return tuple(np.reshape(v, shape) for v in (x, y, dx, dy, ddx, ddy))

    try:
        return from_parametric(curve, float(chord[0]), float(chord[-1]), closed, name, spacing_m)
    except ValueError as err:
        raise InputError(name, "waypoints", str(err)) from None
