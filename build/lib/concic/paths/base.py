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

from concic.core.types import PathErrors, Pose2D, PreviewPoint

DEFAULT_WINDOW_M = 1.5
"""Half-width of the warm-started projection search (m): far more than a
vehicle moves in one control step, far less than a branch-to-branch arc."""


def wrap_angle(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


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

    # --- evaluation ------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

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
        """x, y, unwrapped heading and curvature at arc length s."""
        s = self._normalise(s)
        if not self.closed and (s < 0.0 or s > self.length_m):
            end = 0 if s < 0.0 else -1
            ds = s - float(self.s_m[end])
            th = float(self.heading_rad[end])
            x = float(self.x_m[end]) + ds * math.cos(th)
            y = float(self.y_m[end]) + ds * math.sin(th)
            return x, y, th, 0.0
        i, u, h = self._segment(s)
        th0, th1 = float(self.heading_rad[i]), float(self.heading_rad[i + 1])
        k0, k1 = float(self.curvature_per_m[i]), float(self.curvature_per_m[i + 1])
        # Cubic Hermite basis
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
        x = (
            h00 * self.x_m[i]
            + h10 * h * math.cos(th0)
            + h01 * self.x_m[i + 1]
            + h11 * h * math.cos(th1)
        )
        y = (
            h00 * self.y_m[i]
            + h10 * h * math.sin(th0)
            + h01 * self.y_m[i + 1]
            + h11 * h * math.sin(th1)
        )
        th = h00 * th0 + h10 * h * k0 + h01 * th1 + h11 * h * k1
        return float(x), float(y), th, (1.0 - u) * k0 + u * k1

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
        if s_hint is None:
            idx = np.arange(len(self.s_m))
        else:
            hint = self._normalise(float(s_hint))
            ahead = self.s_m - hint
            if self.closed:
                ahead = (
                    np.remainder(ahead + 0.5 * self.length_m, self.length_m) - 0.5 * self.length_m
                )
            idx = np.flatnonzero(np.abs(ahead) <= max(window_m, 2.0 * self._max_spacing))
        d2 = (self.x_m[idx] - x_m) ** 2 + (self.y_m[idx] - y_m) ** 2
        s = float(self.s_m[idx[int(np.argmin(d2))]])
        if s_hint is not None and self.closed:
            # keep s continuous with the hint so Newton steps stay on this branch
            s = hint + math.remainder(s - hint, self.length_m)
        # Newton on the foot-point condition (p - r(s)) . t(s) = 0; its derivative is
        # -(1 - kappa e_d), which stays near -1 for points closer than the curvature radius.
        for _ in range(4):
            px, py, th, kappa = self._state(s)
            c, sn = math.cos(th), math.sin(th)
            dx, dy = x_m - px, y_m - py
            along = dx * c + dy * sn
            offset = -dx * sn + dy * c
            denom = 1.0 - kappa * offset
            step = along / denom if denom > 0.2 else along
            step = max(-0.5, min(0.5, step))
            s += step
            if not self.closed:
                s = min(max(s, 0.0), self.length_m)
            if abs(step) < 1e-10:
                break
        return self._normalise(s)

    def errors(
        self, pose: Pose2D, s_hint: float | None = None, window_m: float = DEFAULT_WINDOW_M
    ) -> PathErrors:
        """Offset, heading error and curvature of ``pose`` against its nearest path point.

        Beyond an open path's end the nearest point is the end itself and the
        offset is measured from the end tangent line.
        """
        s = self.project(pose.x_m, pose.y_m, s_hint, window_m)
        px, py, th, kappa = self._state(s)
        offset = -(pose.x_m - px) * math.sin(th) + (pose.y_m - py) * math.cos(th)
        return PathErrors(
            s_m=s,
            offset_m=offset,
            heading_error_rad=wrap_angle(pose.yaw_rad - th),
            curvature_per_m=kappa,
            path_heading_rad=wrap_angle(th),
        )

    def preview(self, s: float, distances_m: Sequence[float]) -> tuple[PreviewPoint, ...]:
        """The path at s + d for each preview distance d (wrapping on closed paths)."""
        out = []
        for d in distances_m:
            x, y, th, kappa = self._state(s + float(d))
            out.append(PreviewPoint(float(d), x, y, wrap_angle(th), kappa))
        return tuple(out)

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
        rows = []
        for s in np.linspace(0.0, self.length_m, n + 1):
            x, y, th, _ = self._state(float(s))
            rows.append((float(s), x, y, wrap_angle(th)))
        return np.asarray(rows)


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
        previous = self.s_m
        err = self.path.errors(pose, previous, self.window_m)
        if previous is not None:
            ds = err.s_m - previous
            if self.path.closed:
                ds = math.remainder(ds, self.path.length_m)
                if err.s_m < previous and ds > 0.0:
                    self.laps += 1
            self._travel_m += ds
        self.s_m = err.s_m
        return err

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
