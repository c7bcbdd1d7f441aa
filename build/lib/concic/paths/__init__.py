"""Paths for the vehicle to track: one interface (``Path``), many shapes, a dict builder.

See ``concic.paths.base`` for the interface and sign conventions,
``concic.paths.shapes`` for the shapes and ``concic.paths.spec.make_path`` for
building one from a scenario's table.
"""

from concic.paths.base import DEFAULT_WINDOW_M, Path, PathTracker, wrap_angle
from concic.paths.spec import SHAPES, make_path
from concic.paths.waypoints import read_waypoints, spline_path

__all__ = [
    "DEFAULT_WINDOW_M",
    "SHAPES",
    "Path",
    "PathTracker",
    "make_path",
    "read_waypoints",
    "spline_path",
    "wrap_angle",
]
