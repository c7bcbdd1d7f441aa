"""The one path interface: a planar curve parameterised by arc length s.

Every shape is stored as a dense table of nodes (s, x, y, heading, curvature)
whose positions, headings and curvatures are exact (closed form or
high-order quadrature); between nodes the position is a cubic Hermite curve
whose end tangents are the exact unit tangents, the heading a cubic Hermite
in s whose end slopes are the exact curvatures, and the curvature is linear.
With nodes a couple of centimetres apart the interpolation error is far below
a millimetre for the curvatures a vehicle can follow.

Signs (``equations.md``, chapter 7): curvature kappa > 0 turning left; the
offset e_d of a point is positive when it lies left of the path; the heading
error is e_theta = wrap(psi - psi_p) in (-pi, pi].

Projection is local: it searches a window of arc length around a hint (the
last s), so a vehicle near a figure-eight's crossing or between the turns of
a spiral stays on its own branch. Without a hint it searches the whole path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from concic.core import jit
from concic.core.types import (
    PathErrors,
    Pose2D,
    PreviewPoint,
    make_path_errors,
    make_preview_point,
)
from concic.paths import kernels

DEFAULT_WINDOW_M = 1.5
"""Half-width of the warm-started projection search (m): far more than a
vehicle moves in one control step, far less than a branch-to-branch arc."""


def wrap_angle(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def wrap_angles(angles_rad: np.ndarray) -> np.ndarray:
    """``wrap_angle`` of every element, bit for bit: fmod is exact, and moving its result by
    2 pi when it lies past +-pi is exact too (Sterbenz), which is IEEE remainder's answer; a
    result of exactly +-pi is a tie whose rounding only remainder knows, so those few go
    through ``wrap_angle`` itself."""
    two_pi = 2.0 * math.pi
    a = np.asarray(angles_rad, dtype=float)
    r = np.fmod(a, two_pi)
    r = np.where(r > math.pi, r - two_pi, np.where(r < -math.pi, r + two_pi, r))
    for i in np.flatnonzero(np.abs(r) == math.pi).tolist():
        r.flat[i] = wrap_angle(float(a.flat[i]))
    return r


@dataclass(frozen=True, eq=False)
class Path:
    """A planar path through tabulated nodes; see the module docstring.

    ``heading_rad`` is unwrapped (continuous along s). For a closed path the
    last node coincides with the first and arc length wraps modulo
    ``length_m``; an open path is extended straight along its end tangents
    when asked for s outside [0, length].
    """

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_per_m: np.ndarray
    closed: bool = False
    name: str = "path"

    def __post_init__(self) -> None:
        n = len(self.s_m)
        arrays = (self.x_m, self.y_m, self.heading_rad, self.curvature_per_m)
        if n < 2 or any(len(a) != n for a in arrays):
            raise ValueError("a path needs at least two nodes and equal-length arrays")
        if not np.all(np.diff(self.s_m) > 0.0) or self.s_m[0] != 0.0:
            raise ValueError("arc length must start at 0 and strictly increase")
        for a in (self.s_m, *arrays):
            a.setflags(write=False)
        object.__setattr__(self, "_max_spacing", float(np.max(np.diff(self.s_m))))
        # one contiguous node table for the compiled kernels (concic.paths.kernels)
        tangents = (np.cos(self.heading_rad), np.sin(self.heading_rad))
        table = np.ascontiguousarray(np.vstack((self.s_m, *arrays, *tangents)), dtype=float)
        table.setflags(write=False)
        object.__setattr__(self, "_table", table)
        self._bind_kernels()

    def _bind_kernels(self) -> None:
        """The per-step kernels (projection, evaluation), their one array argument, the node
        table, checked once (``jit.trusted``): every other argument is a float or a bool,
        made so where they are called."""
        table, closed = self._table, self.closed
        state_at = jit.trusted(kernels.state_at, table, closed, 0.0)
        errors = jit.trusted(
            kernels.tracking_errors, table, closed, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0
        )
        object.__setattr__(self, "_state_at", state_at)
        object.__setattr__(self, "_tracking_errors", errors)

    # the bound kernels may be prebuilt functions, which do not pickle: bound again on load
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_state_at", None)
        state.pop("_tracking_errors", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_kernels()

    # --- evaluation ------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    @property
    def node_table(self) -> np.ndarray:
        """The read-only (7, n) node table the kernels take (``concic.paths.kernels``)."""
        return self._table

    @property
    def max_spacing_m(self) -> float:
        """The largest node spacing (the projection's search reach depends on it)."""
        return self._max_spacing

    def _normalise(self, s: float) -> float:
        if self.closed:
            return s % self.length_m
        return s

    def _segment(self, s: float) -> tuple[int, float, float]:
        """Index i, local coordinate u in [0, 1] and node spacing h for s inside the table."""
        i = int(np.searchsorted(self.s_m, s, side="right")) - 1
        i = min(max(i, 0), len(self.s_m) - 2)
        h = float(self.s_m[i + 1] - self.s_m[i])
        return i, (s - float(self.s_m[i])) / h, h

    def _state(self, s: float) -> tuple[float, float, float, float]:
        """x, y, unwrapped heading and curvature at arc length s (``kernels.state_at``)."""
        return self._state_at(self._table, self.closed, float(s))

    def states(self, s: np.ndarray) -> np.ndarray:
        """(len(s), 4): x, y, unwrapped heading and curvature at each arc length."""
        s = np.ascontiguousarray(s, dtype=float)
        out = np.empty((s.shape[0], 4))
        kernels.states_at(self._table, self.closed, s, out)
        return out

    def weighted_curvature(
        self, s_m: float, step_m: float, nodes: np.ndarray, weights: np.ndarray
    ) -> float:
        """sum_j weights_j kappa(s_m - step_m nodes_j), summed in order."""
        return kernels.weighted_curvature(
            self._table, self.closed, float(s_m), float(step_m), nodes, weights
        )

    def pose(self, s: float) -> Pose2D:
        """Position and heading (wrapped) of the path at arc length s."""
        x, y, th, _ = self._state(s)
        return Pose2D(x, y, wrap_angle(th))

    def curvature(self, s: float) -> float:
        """kappa(s), positive turning left; zero beyond an open path's ends."""
        return self._state(s)[3]

    # --- projection -----------------------------------------------------------
    def project(
        self,
        x_m: float,
        y_m: float,
        s_hint: float | None = None,
        window_m: float = DEFAULT_WINDOW_M,
    ) -> float:
        """Arc length of the path point nearest to (x, y).

        With ``s_hint`` only the arc [s_hint - window, s_hint + window] is searched
        (wrapping on closed paths), which keeps the answer on the hint's branch.
        Open paths clamp the result to [0, length].
        """
        has_hint = s_hint is not None
        hint = float(s_hint) if has_hint else 0.0
        return kernels.project(
            self._table,
            self.closed,
            self._max_spacing,
            float(x_m),
            float(y_m),
            has_hint,
            hint,
            float(window_m),
        )

    def errors(
        self, pose: Pose2D, s_hint: float | None = None, window_m: float = DEFAULT_WINDOW_M
    ) -> PathErrors:
        """Offset, heading error and curvature of ``pose`` against its nearest path point.

        Beyond an open path's end the nearest point is the end itself and the
        offset is measured from the end tangent line.
        """
        return self.errors_xy(pose.x_m, pose.y_m, pose.yaw_rad, s_hint, window_m)

    def errors_xy(
        self,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        s_hint: float | None = None,
        window_m: float = DEFAULT_WINDOW_M,
    ) -> PathErrors:
        """``errors`` of the pose (x_m, y_m, yaw_rad), without building a ``Pose2D``."""
        has_hint = s_hint is not None
        s, offset, heading_error, kappa, heading = self._tracking_errors(
            self._table,
            self.closed,
            self._max_spacing,
            float(x_m),
            float(y_m),
            float(yaw_rad),
            has_hint,
            float(s_hint) if has_hint else 0.0,
            float(window_m),
        )
        return make_path_errors(s, offset, heading_error, kappa, heading)

    def project_rows(
        self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, s_hint: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, e_d, e_theta in [-pi, pi), kappa) of many poses (contiguous float arrays),
        up to five Newton steps from each row's hint (``concic.paths.projection.project_rows``)."""
        out = np.empty((4, x.shape[0]))
        kernels.project_rows(self._table, self.closed, x, y, yaw, s_hint, out)
        return out[0], out[1], out[2], out[3]

    def preview(self, s: float, distances_m: Sequence[float]) -> tuple[PreviewPoint, ...]:
        """The path at s + d for each preview distance d (wrapping on closed paths)."""
        d = np.array(distances_m, dtype=float)
        rows = self.states(float(s) + d).tolist()
        return tuple(
            make_preview_point(dj, x, y, wrap_angle(th), kappa)
            for dj, (x, y, th, kappa) in zip(d.tolist(), rows, strict=True)
        )

    def lazy_preview(self, s: float, distances_m: tuple[float, ...]) -> LazyPreview:
        """``preview`` computed on first use: most controllers never look ahead, and the
        closed loop builds an observation every control step."""
        return LazyPreview(self, s, distances_m)

    def offset_pose(
        self, s: float, offset_m: float = 0.0, heading_error_rad: float = 0.0
    ) -> Pose2D:
        """A pose offset_m left of the path point at s, with the given heading error."""
        x, y, th, _ = self._state(s)
        return Pose2D(
            x - offset_m * math.sin(th),
            y + offset_m * math.cos(th),
            wrap_angle(th + heading_error_rad),
        )

    def sample(self, spacing_m: float = 0.05) -> np.ndarray:
        """(n, 4) array of s, x, y, heading for plotting and export."""
        n = max(math.ceil(self.length_m / spacing_m), 1)
        s = np.linspace(0.0, self.length_m, n + 1)
        xy_th = self.states(s)  # the kernel's loop over ``state_at``: no Python per point
        return np.column_stack((s, xy_th[:, 0], xy_th[:, 1], wrap_angles(xy_th[:, 2])))


class LazyPreview(Sequence):
    """The path ahead of an observation (``Path.preview``), evaluated on first access.

    Behaves as the tuple of ``PreviewPoint`` it stands for (indexing, length,
    iteration, equality with that tuple, hashing).
    """

    __slots__ = ("_distances", "_path", "_points", "_s")

    def __init__(self, path: Path, s: float, distances_m: tuple[float, ...]) -> None:
        self._path, self._s, self._distances = path, s, distances_m
        self._points: tuple[PreviewPoint, ...] | None = None

    def points(self) -> tuple[PreviewPoint, ...]:
        if self._points is None:
            self._points = self._path.preview(self._s, self._distances)
        return self._points

    def positions(self) -> list[tuple[float, float]]:
        """(x, y) of each point, without building the points when nobody has looked yet
        (a recording draws them every control step)."""
        if self._points is not None:
            return [(p.x_m, p.y_m) for p in self._points]
        ahead = self._path.states(float(self._s) + np.asarray(self._distances, dtype=float))
        return [(x, y) for x, y in ahead[:, :2].tolist()]

    def __getitem__(self, index):
        return self.points()[index]

    def __len__(self) -> int:
        return len(self._distances)

    def __iter__(self):
        return iter(self.points())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, LazyPreview):
            other = other.points()
        return isinstance(other, tuple) and self.points() == other

    def __hash__(self) -> int:
        return hash(self.points())

    def __repr__(self) -> str:
        return repr(self.points())


class PathTracker:
    """Warm-started projection: remembers the last arc length so it never jumps branch.

    One tracker per simulation run (it is the only mutable piece of the path
    machinery, and it belongs to the run, not to the path).
    """

    def __init__(
        self, path: Path, s_start_m: float | None = 0.0, window_m: float = DEFAULT_WINDOW_M
    ):
        self.path = path
        self.window_m = window_m
        self.s_m = s_start_m
        self.laps = 0  # completed laps of a closed path
        self._travel_m = 0.0

    def errors(self, pose: Pose2D) -> PathErrors:
        return self.errors_xy(pose.x_m, pose.y_m, pose.yaw_rad)

    def errors_xy(self, x_m: float, y_m: float, yaw_rad: float) -> PathErrors:
        err = self.path.errors_xy(x_m, y_m, yaw_rad, self.s_m, self.window_m)
        self.moved_to(err.s_m)
        return err

    def moved_to(self, s_m: float) -> None:
        """Take s_m as the last projection (one made elsewhere from this tracker's hint, as
        the compiled closed loop does): the laps and the distance travelled follow."""
        previous = self.s_m
        if previous is not None:
            ds = s_m - previous
            if self.path.closed:
                ds = math.remainder(ds, self.path.length_m)
                if s_m < previous and ds > 0.0:
                    self.laps += 1
            self._travel_m += ds
        self.s_m = s_m

    @property
    def travelled_m(self) -> float:
        """Signed arc length progressed since the tracker started (counts laps)."""
        return self._travel_m


def from_nodes(
    s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    curvature: np.ndarray,
    closed: bool,
    name: str,
) -> Path:
    return Path(
        np.asarray(s, float) - float(s[0]),
        np.asarray(x, float),
        np.asarray(y, float),
        np.unwrap(np.asarray(heading, float)),
        np.asarray(curvature, float),
        closed,
        name,
    )
